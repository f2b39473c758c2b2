#pragma once
// The worker's log of one attempt (issue: `wetbed bundle` gets the log of a
// failing attempt). AttemptLog tees a stream (the worker's std::cerr) into
// memory: everything written to it still goes where it went, and the end
// of what was written since begin() is kept, at most `keep` bytes, for
// FailJob / ReleaseJob to send (their log_tail). Safe for several threads
// writing at once (the service loop and the heartbeat thread): each write
// goes through one lock, unbuffered.
#include <cstddef>
#include <cstdint>
#include <mutex>
#include <ostream>
#include <streambuf>
#include <string>

namespace wetbed::worker {

// As much of an attempt's log as a worker sends: the server keeps at most
// this much (server/store.hpp, kMaxLogTailBytes).
inline constexpr size_t kLogTailBytes = 64 * 1024;

class AttemptLog {
 public:
  // Tees `stream` from now until destruction, which puts its buffer back.
  explicit AttemptLog(std::ostream& stream, size_t keep = kLogTailBytes);
  ~AttemptLog();
  AttemptLog(const AttemptLog&) = delete;
  AttemptLog& operator=(const AttemptLog&) = delete;

  // A new attempt: what was kept so far is forgotten.
  void begin();
  // What was written since begin(): all of it when it is at most `keep`
  // bytes; else its end, from the start of a line when one begins near the
  // cut, after a first line saying how many bytes were cut. At most `keep`
  // bytes in all.
  std::string tail() const;

 private:
  class Tee : public std::streambuf {
   public:
    Tee(std::streambuf* to, AttemptLog& log) : to_(to), log_(log) {}
    std::streambuf* target() const { return to_; }

   protected:
    int_type overflow(int_type c) override;
    std::streamsize xsputn(const char* s, std::streamsize n) override;
    int sync() override;

   private:
    std::streambuf* to_;
    AttemptLog& log_;
  };
  void keep(const char* s, size_t n);  // under mu_

  std::ostream& stream_;
  size_t keep_;
  mutable std::mutex mu_;
  std::string kept_;    // the end of the attempt's log (up to twice keep_ between trims)
  uint64_t total_ = 0;  // bytes written since begin()
  Tee tee_;
};

}  // namespace wetbed::worker
