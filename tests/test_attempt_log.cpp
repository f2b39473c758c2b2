// The worker's log of an attempt (worker/attempt_log.hpp): what goes to the
// stream still goes where it went, the tail holds what came since begin(),
// at most its limit with a first line saying how much was cut, and writers
// on two threads lose nothing and split no line.
#include <gtest/gtest.h>

#include <set>
#include <sstream>
#include <string>
#include <thread>

#include "attempt_log.hpp"

using wetbed::worker::AttemptLog;

TEST(AttemptLog, TeesTheStreamAndKeepsWhatCameSinceBegin) {
  std::ostringstream out;
  {
    AttemptLog log(out, 4096);
    out << "before the lease\n";
    log.begin();
    out << "running sweeps/1/jobs/0 (attempt " << 1 << ")\n" << 'x' << std::flush;
    EXPECT_EQ(log.tail(), "running sweeps/1/jobs/0 (attempt 1)\nx");
  }
  out << "after\n";  // the stream's own buffer again
  EXPECT_EQ(out.str(), "before the lease\nrunning sweeps/1/jobs/0 (attempt 1)\nxafter\n");
}

TEST(AttemptLog, ALongLogKeepsItsEndFromALineAndSaysWhatWasCut) {
  std::ostringstream out;
  AttemptLog log(out, 4096);
  std::string all;
  for (int i = 0; i < 2000; ++i) {
    const std::string line = "step " + std::to_string(i) + "\n";
    out << line;
    all += line;
  }
  EXPECT_EQ(out.str(), all);
  const std::string tail = log.tail();
  EXPECT_LE(tail.size(), 4096u);
  const size_t nl = tail.find('\n');
  const std::string rest = tail.substr(nl + 1);
  EXPECT_EQ(tail.substr(0, nl), "[wetbed-worker: the first " + std::to_string(all.size() - rest.size()) + " of " +
                                    std::to_string(all.size()) + " bytes of this attempt's log were cut; the last " +
                                    std::to_string(rest.size()) + " follow]");
  EXPECT_EQ(all.substr(all.size() - rest.size()), rest);
  EXPECT_EQ(rest.rfind("step ", 0), 0u);
  EXPECT_GT(rest.size(), 3000u);
}

TEST(AttemptLog, TwoWritingThreadsLoseNothingAndSplitNoLine) {
  std::ostringstream out;
  AttemptLog log(out, 1 << 20);
  const auto write = [&](char who) {
    for (int i = 0; i < 2000; ++i) out << std::string(1, who) + " line " + std::to_string(i) + "\n";
  };
  std::thread a(write, 'a'), b(write, 'b');
  a.join();
  b.join();
  EXPECT_EQ(log.tail(), out.str());
  std::set<std::string> lines;
  std::istringstream in(out.str());
  for (std::string l; std::getline(in, l);) lines.insert(l);
  EXPECT_EQ(lines.size(), 4000u);
  EXPECT_TRUE(lines.count("a line 1999") && lines.count("b line 0"));
}
