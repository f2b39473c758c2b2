// The server's job store (server/store.hpp): submission and idempotency,
// lease order, heartbeats, completion with the current lease only, expiry and
// max_attempts, failure, give-back, cancellation, retry, pagination, and
// durability across a reopen, a killed process and a second connection.
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <set>
#include <thread>

#include "store.hpp"
#include "submission.hpp"
#include "sweep.hpp"
#include "wetbed/run/branch.hpp"
#include "wetbed/scene/presets.hpp"
#include "wetbed/scene/scene.hpp"

using namespace wetbed;
namespace fs = std::filesystem;

namespace {

// A cheap sweep: binary-collision scenes validate in microseconds.
std::string sweep_toml(const std::string& speeds = "[0.1, 0.2, 0.3]", int64_t priority = 0, int64_t max_attempts = 3,
                       const std::string& name = "t") {
  return "name = \"" + name + "\"\npriority = " + std::to_string(priority) +
         "\nmax_attempts = " + std::to_string(max_attempts) +
         "\n[scene]\npreset = \"binary-collision\"\n[sweep]\nnormal_speed = " + speeds + "\n";
}

const WorkerInfo kWorkerA{"worker-a", "host-a", "4242", 7, std::nullopt};
const WorkerInfo kWorkerB{"worker-b", "host-b", "", std::nullopt, std::nullopt};
constexpr int64_t kT0 = 1'700'000'000'000;  // ms since the epoch
constexpr int64_t kLeaseMs = 30'000;

class StoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::path(::testing::TempDir()) /
           ("wetbed-store-" + std::string(info->name()) + "-" + std::to_string(::getpid()));
    fs::remove_all(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  Store open() { return Store::open(dir_); }

  // Submits a sweep without a request id; its id.
  static int64_t submit(Store& s, const std::string& toml, int64_t now = kT0) {
    return submit_sweep_file(s, "", toml, "s.toml", 10000, now).sweep_id;
  }

  static std::vector<JobRecord> all_jobs(Store& s, int64_t sweep_id) {
    return s.list_jobs(sweep_id, std::nullopt, kMaxPageSize, "").items;
  }

  fs::path dir_;
};

template <class F>
std::string stale_message(F&& f) {
  try {
    f();
  } catch (const StaleLease& e) {
    return e.what();
  }
  return "";
}

}  // namespace

// ---- submission ------------------------------------------------------------------

TEST_F(StoreTest, SubmitStoresTheSweepAndOneQueuedJobPerPoint) {
  Store s = open();
  const SubmitResult r = submit_sweep_file(s, "req-1", sweep_toml("[0.1, 0.2, 0.3]", 4, 2, "speeds"), "speeds.toml", 100, kT0);
  EXPECT_FALSE(r.existing);
  EXPECT_EQ(r.job_count, 3);

  const SweepRecord sw = s.get_sweep(r.sweep_id);
  EXPECT_EQ(sw.name, "speeds");
  EXPECT_EQ(sw.request_id, "req-1");
  EXPECT_EQ(sw.source_name, "speeds.toml");
  EXPECT_EQ(sw.preset, "binary-collision");
  EXPECT_EQ(sw.priority, 4);
  EXPECT_EQ(sw.max_attempts, 2);
  EXPECT_EQ(sw.job_count, 3);
  EXPECT_EQ(sw.created_at_ms, kT0);
  EXPECT_FALSE(sw.cancelled);
  EXPECT_EQ(sw.sweep_toml, sweep_toml("[0.1, 0.2, 0.3]", 4, 2, "speeds"));
  EXPECT_EQ(sw.counts, (StateCounts{3, 0, 0, 0, 0}));
  EXPECT_EQ(s.count_jobs(r.sweep_id).queued, 3);

  // The jobs are what expand_sweep makes of the file, in index order.
  const auto expected = expand_sweep(parse_sweep(sw.sweep_toml));
  const auto jobs = all_jobs(s, r.sweep_id);
  ASSERT_EQ(jobs.size(), 3u);
  const char* points[] = {R"({"normal_speed":0.1})", R"({"normal_speed":0.2})", R"({"normal_speed":0.3})"};
  for (size_t i = 0; i < jobs.size(); ++i) {
    const JobRecord& j = jobs[i];
    EXPECT_EQ(j.sweep_id, r.sweep_id);
    EXPECT_EQ(j.index, static_cast<int64_t>(i));
    EXPECT_EQ(j.state, JobState::Queued);
    EXPECT_EQ(j.attempts, 0);
    EXPECT_EQ(j.max_attempts, 2);
    EXPECT_EQ(j.priority, 4);
    EXPECT_EQ(j.point_json, points[i]);
    EXPECT_EQ(j.replicate, 0);
    EXPECT_EQ(j.scene_toml, expected[i].scene_toml);
    EXPECT_EQ(j.scene_hash, expected[i].scene_hash);
    EXPECT_TRUE(j.lease_id.empty());
    EXPECT_FALSE(j.progress.has_value());
    EXPECT_EQ(j.created_at_ms, kT0);
    EXPECT_EQ(s.get_job(j.id).scene_hash, j.scene_hash);
  }
  EXPECT_THROW(s.get_sweep(r.sweep_id + 1), NotFound);
  EXPECT_THROW(s.get_job(jobs.back().id + 1), NotFound);
  EXPECT_THROW(s.list_jobs(r.sweep_id + 1, std::nullopt, 0, ""), NotFound);
}

TEST_F(StoreTest, ARepeatedRequestIdReturnsTheFirstAnswerAndCreatesNothing) {
  Store s = open();
  const SubmitResult first = submit_sweep_file(s, "req-1", sweep_toml(), "s.toml", 100, kT0);
  const SubmitResult again = submit_sweep_file(s, "req-1", sweep_toml(), "s.toml", 100, kT0 + 5);
  EXPECT_TRUE(again.existing);
  EXPECT_EQ(again.sweep_id, first.sweep_id);
  EXPECT_EQ(again.job_count, 3);
  // The same id with another file is a client bug, not a retry.
  EXPECT_THROW(submit_sweep_file(s, "req-1", sweep_toml("[0.5]"), "s.toml", 100, kT0), InvalidArgument);
  EXPECT_EQ(s.list_sweeps(0, "").items.size(), 1u);
  EXPECT_EQ(all_jobs(s, first.sweep_id).size(), 3u);
  // Another id, or none, is a new sweep.
  EXPECT_NE(submit_sweep_file(s, "req-2", sweep_toml(), "s.toml", 100, kT0).sweep_id, first.sweep_id);
  EXPECT_FALSE(submit_sweep_file(s, "", sweep_toml(), "s.toml", 100, kT0).existing);
  EXPECT_FALSE(submit_sweep_file(s, "", sweep_toml(), "s.toml", 100, kT0).existing);
  EXPECT_EQ(s.list_sweeps(0, "").items.size(), 4u);
}

TEST_F(StoreTest, AnInvalidSweepStoresNothing) {
  Store s = open();
  EXPECT_THROW(submit_sweep_file(s, "req-1", "name = \n", "bad.toml", 100, kT0), SweepError);
  EXPECT_THROW(submit_sweep_file(s, "req-1", sweep_toml("[0.1, -1e9]"), "bad.toml", 100, kT0), SweepError);
  EXPECT_THROW(submit_sweep_file(s, "req-1", sweep_toml("[0.1, 0.2, 0.3]"), "big.toml", 2, kT0), SweepTooLarge);
  try {
    submit_sweep_file(s, "req-1", "name = \"x\"\n[scene]\npreset = \"binary-collision\"\nphi = 0.1\n", "bad.toml", 100, kT0);
    ADD_FAILURE() << "expected a SweepError";
  } catch (const SweepError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.toml"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(s.list_sweeps(0, "").items.empty());
  EXPECT_FALSE(s.lease_job(kWorkerA, kT0, kLeaseMs).has_value());
  // The refused request id was not used up.
  EXPECT_FALSE(submit_sweep_file(s, "req-1", sweep_toml(), "s.toml", 100, kT0).existing);
}

// ---- leasing ---------------------------------------------------------------------

TEST_F(StoreTest, LeasesGoByPriorityThenSweepThenIndex) {
  Store s = open();
  // Other scenes in each sweep: a twin of a running job would wait (see the reuse tests).
  const int64_t low1 = submit(s, sweep_toml("[0.11, 0.12]", 0));
  const int64_t high = submit(s, sweep_toml("[0.1, 0.2, 0.3]", 5));
  const int64_t low2 = submit(s, sweep_toml("[0.13]", 0));
  const int64_t negative = submit(s, sweep_toml("[0.14]", -3));
  std::vector<std::pair<int64_t, int64_t>> order;  // (sweep, index)
  for (int i = 0; i < 7; ++i) {
    const auto l = s.lease_job(kWorkerA, kT0 + i, kLeaseMs);
    ASSERT_TRUE(l.has_value()) << i;
    order.emplace_back(l->job.sweep_id, l->job.index);
  }
  const std::vector<std::pair<int64_t, int64_t>> expected = {
      {high, 0}, {high, 1}, {high, 2}, {low1, 0}, {low1, 1}, {low2, 0}, {negative, 0}};
  EXPECT_EQ(order, expected);
  EXPECT_FALSE(s.lease_job(kWorkerA, kT0 + 10, kLeaseMs).has_value());
}

TEST_F(StoreTest, LeaseHeartbeatCompleteRecordsEverything) {
  Store s = open();
  const int64_t sweep = submit(s, sweep_toml());
  const auto lease = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(lease.has_value());
  EXPECT_EQ(lease->lease_id.size(), 32u);
  EXPECT_EQ(lease->lease_id.find_first_not_of("0123456789abcdef"), std::string::npos);
  EXPECT_EQ(lease->expires_at_ms, kT0 + kLeaseMs);
  EXPECT_EQ(lease->attempt_number, 1);
  EXPECT_EQ(lease->job.state, JobState::Leased);
  EXPECT_EQ(lease->job.attempts, 1);
  EXPECT_EQ(lease->job.lease_id, lease->lease_id);
  EXPECT_EQ(lease->job.worker, "worker-a");
  EXPECT_EQ(lease->job.index, 0);
  EXPECT_EQ(s.count_jobs(sweep), (StateCounts{2, 1, 0, 0, 0}));

  // Heartbeats carry progress and push the expiry out: still valid past the first expiry.
  const Progress p1{0.5, 2.0, 0.25, 0.31, 0.02};
  HeartbeatReply hb = s.heartbeat(lease->lease_id, p1, kT0 + 20'000, kLeaseMs);
  EXPECT_FALSE(hb.cancelled);
  EXPECT_EQ(hb.expires_at_ms, kT0 + 20'000 + kLeaseMs);
  const Progress p2{1.0, 2.0, 0.5, std::nullopt, std::nullopt};
  hb = s.heartbeat(lease->lease_id, p2, kT0 + 40'000, kLeaseMs);
  EXPECT_EQ(hb.expires_at_ms, kT0 + 40'000 + kLeaseMs);
  EXPECT_EQ(s.expire_leases(kT0 + 45'000), 0);
  JobRecord j = s.get_job(lease->job.id);
  ASSERT_TRUE(j.progress.has_value());
  EXPECT_EQ(j.progress->sim_time, 1.0);
  EXPECT_EQ(j.progress->t_end, 2.0);
  EXPECT_EQ(j.progress->fraction, 0.5);
  EXPECT_FALSE(j.progress->slip.has_value());
  EXPECT_EQ(j.progress_at_ms, kT0 + 40'000);
  EXPECT_EQ(j.lease_expires_at_ms, kT0 + 40'000 + kLeaseMs);

  j = s.complete_job(lease->lease_id, "results/1.h5", 12345, std::string(64, 'a'), R"({"restitution":0.9})",
                     kT0 + 50'000);
  EXPECT_EQ(j.state, JobState::Succeeded);
  EXPECT_EQ(j.result_path, "results/1.h5");
  EXPECT_EQ(j.result_size, 12345);
  EXPECT_EQ(j.result_sha256, std::string(64, 'a'));
  EXPECT_EQ(j.summary_json, R"({"restitution":0.9})");
  EXPECT_EQ(j.finished_at_ms, kT0 + 50'000);
  EXPECT_TRUE(j.lease_id.empty());
  EXPECT_EQ(s.get_job(j.id).result_sha256, std::string(64, 'a'));
  EXPECT_EQ(s.count_jobs(sweep), (StateCounts{2, 0, 1, 0, 0}));

  const auto attempts = s.list_attempts(j.id);
  ASSERT_EQ(attempts.size(), 1u);
  const AttemptRecord& a = attempts[0];
  EXPECT_EQ(a.number, 1);
  EXPECT_EQ(a.worker.worker, "worker-a");
  EXPECT_EQ(a.worker.host, "host-a");
  EXPECT_EQ(a.worker.slurm_job_id, "4242");
  EXPECT_EQ(a.worker.slurm_array_task_id, 7);
  EXPECT_EQ(a.lease_id, lease->lease_id);
  EXPECT_EQ(a.started_at_ms, kT0);
  EXPECT_EQ(a.ended_at_ms, kT0 + 50'000);
  EXPECT_EQ(a.outcome, "succeeded");
  EXPECT_EQ(a.sim_time_covered, 1.0);
}

TEST_F(StoreTest, ACompletionTwiceIsRefusedAndTheFirstResultStays) {
  Store s = open();
  submit(s, sweep_toml("[0.1]"));
  const auto lease = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(lease.has_value());
  s.complete_job(lease->lease_id, "first.h5", 1, "aa", "{}", kT0 + 1);
  const std::string msg = stale_message([&] { s.complete_job(lease->lease_id, "second.h5", 2, "bb", "{}", kT0 + 2); });
  EXPECT_NE(msg.find("no longer current: succeeded"), std::string::npos) << msg;
  EXPECT_THROW(s.heartbeat(lease->lease_id, {}, kT0 + 3, kLeaseMs), StaleLease);
  EXPECT_THROW(s.fail_job(lease->lease_id, "x", true, kT0 + 3), StaleLease);
  EXPECT_THROW(s.release_job(lease->lease_id, kT0 + 3), StaleLease);
  const JobRecord j = s.get_job(lease->job.id);
  EXPECT_EQ(j.state, JobState::Succeeded);
  EXPECT_EQ(j.result_path, "first.h5");
  EXPECT_EQ(j.result_sha256, "aa");
  EXPECT_EQ(s.list_attempts(j.id).size(), 1u);
  EXPECT_EQ(stale_message([&] { s.heartbeat("0123", {}, kT0, kLeaseMs); }), "unknown lease '0123'");
}

TEST_F(StoreTest, AStaleLeaseIsRefusedAndOnlyTheNewLeaseCompletes) {
  Store s = open();
  submit(s, sweep_toml("[0.1]"));
  const auto old_lease = s.lease_job(kWorkerA, kT0, 1000);
  ASSERT_TRUE(old_lease.has_value());
  // Past its expiry the lease is stale even before the reaper ran.
  EXPECT_NE(stale_message([&] { s.heartbeat(old_lease->lease_id, {}, kT0 + 1000, 1000); }).find("expired"),
            std::string::npos);
  EXPECT_EQ(s.get_job(old_lease->job.id).state, JobState::Leased);
  EXPECT_EQ(s.expire_leases(kT0 + 1000), 1);
  EXPECT_EQ(s.get_job(old_lease->job.id).state, JobState::Queued);
  EXPECT_EQ(s.get_job(old_lease->job.id).failure_reason, "lease expired");

  const auto new_lease = s.lease_job(kWorkerB, kT0 + 2000, kLeaseMs);
  ASSERT_TRUE(new_lease.has_value());
  EXPECT_EQ(new_lease->job.id, old_lease->job.id);
  EXPECT_NE(new_lease->lease_id, old_lease->lease_id);
  EXPECT_EQ(new_lease->attempt_number, 2);
  EXPECT_EQ(new_lease->job.attempts, 2);

  // The old worker comes back: refused, the job untouched.
  EXPECT_THROW(s.heartbeat(old_lease->lease_id, {9, 9, 1, 0, 0}, kT0 + 2500, kLeaseMs), StaleLease);
  EXPECT_THROW(s.complete_job(old_lease->lease_id, "old.h5", 1, "old", "{}", kT0 + 2500), StaleLease);
  EXPECT_THROW(s.fail_job(old_lease->lease_id, "old", false, kT0 + 2500), StaleLease);
  JobRecord j = s.get_job(new_lease->job.id);
  EXPECT_EQ(j.state, JobState::Leased);
  EXPECT_EQ(j.lease_id, new_lease->lease_id);
  EXPECT_EQ(j.worker, "worker-b");
  EXPECT_FALSE(j.progress.has_value());

  EXPECT_FALSE(s.heartbeat(new_lease->lease_id, {}, kT0 + 3000, kLeaseMs).cancelled);
  j = s.complete_job(new_lease->lease_id, "new.h5", 2, "new", "{}", kT0 + 4000);
  EXPECT_EQ(j.state, JobState::Succeeded);
  EXPECT_EQ(j.result_path, "new.h5");
  EXPECT_THROW(s.complete_job(old_lease->lease_id, "old.h5", 1, "old", "{}", kT0 + 5000), StaleLease);
  EXPECT_EQ(s.get_job(j.id).result_sha256, "new");

  const auto attempts = s.list_attempts(j.id);
  ASSERT_EQ(attempts.size(), 2u);
  EXPECT_EQ(attempts[0].outcome, "lease expired");
  EXPECT_EQ(attempts[0].worker.worker, "worker-a");
  EXPECT_EQ(attempts[0].ended_at_ms, kT0 + 1000);
  EXPECT_EQ(attempts[1].outcome, "succeeded");
  EXPECT_EQ(attempts[1].worker.worker, "worker-b");
  EXPECT_FALSE(attempts[1].worker.slurm_array_task_id.has_value());
}

TEST_F(StoreTest, ExpiringUntilMaxAttemptsFailsTheJobWithTheReason) {
  Store s = open();
  const int64_t sweep = submit(s, sweep_toml("[0.1]", 0, 3));
  int64_t now = kT0;
  for (int attempt = 1; attempt <= 3; ++attempt) {
    const auto l = s.lease_job(kWorkerA, now, 1000);
    ASSERT_TRUE(l.has_value()) << attempt;
    EXPECT_EQ(l->job.attempts, attempt);
    EXPECT_EQ(s.expire_leases(now + 999), 0);  // not yet
    now += 1000;
    EXPECT_EQ(s.expire_leases(now), 1);
    EXPECT_EQ(s.expire_leases(now), 0);  // once
  }
  const JobRecord j = all_jobs(s, sweep).at(0);
  EXPECT_EQ(j.state, JobState::Failed);
  EXPECT_EQ(j.failure_reason, "lease expired 3 times (max_attempts 3)");
  EXPECT_EQ(j.finished_at_ms, now);
  EXPECT_FALSE(s.lease_job(kWorkerA, now, 1000).has_value());
  EXPECT_EQ(s.count_jobs(sweep), (StateCounts{0, 0, 0, 1, 0}));
  const auto attempts = s.list_attempts(j.id);
  ASSERT_EQ(attempts.size(), 3u);
  for (const auto& a : attempts) EXPECT_EQ(a.outcome, "lease expired");
}

TEST_F(StoreTest, RetryableFailuresRequeueUntilMaxAttemptsOthersFailAtOnce) {
  Store s = open();
  const int64_t sweep = submit(s, sweep_toml("[0.1, 0.2]", 0, 2));
  // Job 0: retryable, twice.
  auto l = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  const int64_t job0 = l->job.id;
  JobRecord j = s.fail_job(l->lease_id, "node lost", true, kT0 + 1);
  EXPECT_EQ(j.state, JobState::Queued);
  EXPECT_EQ(j.attempts, 1);
  EXPECT_EQ(j.failure_reason, "node lost");
  EXPECT_TRUE(j.lease_id.empty());
  l = s.lease_job(kWorkerA, kT0 + 2, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(l->job.id, job0);  // back in its place: first again
  j = s.fail_job(l->lease_id, "node lost", true, kT0 + 3);
  EXPECT_EQ(j.state, JobState::Failed);
  EXPECT_EQ(j.failure_reason, "node lost (attempt 2 of max_attempts 2)");
  // Job 1: a solver error is not retried.
  l = s.lease_job(kWorkerA, kT0 + 4, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(l->job.index, 1);
  j = s.fail_job(l->lease_id, "NaN in velocity of particle 3 at step 17", false, kT0 + 5);
  EXPECT_EQ(j.state, JobState::Failed);
  EXPECT_EQ(j.attempts, 1);
  EXPECT_EQ(j.failure_reason, "NaN in velocity of particle 3 at step 17");
  EXPECT_EQ(s.list_attempts(j.id).at(0).message, "NaN in velocity of particle 3 at step 17");
  EXPECT_EQ(s.list_attempts(j.id).at(0).outcome, "failed");
  EXPECT_EQ(s.count_jobs(sweep), (StateCounts{0, 0, 0, 2, 0}));
  EXPECT_FALSE(s.lease_job(kWorkerA, kT0 + 6, kLeaseMs).has_value());
}

TEST_F(StoreTest, AGiveBackDoesNotCountAgainstMaxAttempts) {
  Store s = open();
  submit(s, sweep_toml("[0.1]", 0, 1));
  int64_t job = 0;
  for (int i = 1; i <= 3; ++i) {
    const auto l = s.lease_job(kWorkerA, kT0 + i, kLeaseMs);
    ASSERT_TRUE(l.has_value()) << i;
    EXPECT_EQ(l->attempt_number, i);
    EXPECT_EQ(l->job.attempts, 1);
    const JobRecord j = s.release_job(l->lease_id, kT0 + i);
    EXPECT_EQ(j.state, JobState::Queued);
    EXPECT_EQ(j.attempts, 0);
    job = j.id;
  }
  // The one counted attempt is still there: its expiry fails the job.
  const auto l = s.lease_job(kWorkerA, kT0 + 10, 100);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(s.expire_leases(kT0 + 110), 1);
  const JobRecord j = s.get_job(job);
  EXPECT_EQ(j.state, JobState::Failed);
  EXPECT_EQ(j.failure_reason, "lease expired 1 time (max_attempts 1)");
  const auto attempts = s.list_attempts(job);
  ASSERT_EQ(attempts.size(), 4u);
  EXPECT_EQ(attempts[0].outcome, "released");
  EXPECT_EQ(attempts[2].outcome, "released");
  EXPECT_EQ(attempts[3].outcome, "lease expired");
}

// ---- checkpoints (issue 7) ------------------------------------------------------------

TEST_F(StoreTest, TheLatestCheckpointGoesWithTheNextLeaseAndItsAttemptResumes) {
  Store s = open();
  submit(s, sweep_toml("[0.1]"));
  const auto first = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(first.has_value());
  EXPECT_FALSE(first->job.checkpoint.has_value());
  EXPECT_EQ(s.record_checkpoint(first->lease_id, {"checkpoints/1/0-a.h5", 100, "aa", 0.25, 0}, kT0 + 1), "");
  // The next one replaces it; the caller is told which file to delete.
  EXPECT_EQ(s.record_checkpoint(first->lease_id, {"checkpoints/1/0-b.h5", 120, "bb", 0.5, 0}, kT0 + 2),
            "checkpoints/1/0-a.h5");
  s.release_job(first->lease_id, kT0 + 4, "walltime warning (SIGUSR1)");

  const auto second = s.lease_job(kWorkerB, kT0 + 5, kLeaseMs);
  ASSERT_TRUE(second.has_value());
  ASSERT_TRUE(second->job.checkpoint.has_value());
  EXPECT_EQ(second->job.checkpoint->path, "checkpoints/1/0-b.h5");
  EXPECT_EQ(second->job.checkpoint->size, 120);
  EXPECT_EQ(second->job.checkpoint->sha256, "bb");
  EXPECT_DOUBLE_EQ(second->job.checkpoint->sim_time, 0.5);
  EXPECT_EQ(second->job.checkpoint->at_ms, kT0 + 2);
  EXPECT_EQ(second->job.resumed_attempts, 1);
  const auto attempts = s.list_attempts(second->job.id);
  ASSERT_EQ(attempts.size(), 2u);
  EXPECT_FALSE(attempts[0].resumed);
  EXPECT_DOUBLE_EQ(attempts[0].start_sim_time, 0.0);
  EXPECT_DOUBLE_EQ(attempts[0].sim_time_covered, 0.5);  // covered up to its checkpoint
  EXPECT_EQ(attempts[0].checkpoints, 2);
  EXPECT_EQ(attempts[0].outcome, "released");
  EXPECT_EQ(attempts[0].message, "walltime warning (SIGUSR1)");
  EXPECT_TRUE(attempts[1].resumed);
  EXPECT_DOUBLE_EQ(attempts[1].start_sim_time, 0.5);
  EXPECT_DOUBLE_EQ(attempts[1].sim_time_covered, 0.5);

  // Success keeps the checkpoint (issue 24: a branch may start from it).
  const JobRecord done = s.complete_job(second->lease_id, "results/1/0.h5", 10, "ff", "{}", kT0 + 6);
  EXPECT_EQ(done.state, JobState::Succeeded);
  ASSERT_TRUE(done.checkpoint.has_value());
  EXPECT_EQ(done.checkpoint->path, "checkpoints/1/0-b.h5");
  EXPECT_DOUBLE_EQ(done.checkpoint->sim_time, 0.5);
  EXPECT_EQ(s.get_job(done.id).checkpoint->sha256, "bb");
  EXPECT_EQ(done.resumed_attempts, 1);
}

// A worker that cannot use the stored checkpoint (damaged, another solver
// version) starts from t = 0; its earlier checkpoints replace the unusable
// one, which would otherwise go with every later lease.
TEST_F(StoreTest, AnEarlierCheckpointOfTheCurrentLeaseReplacesTheStoredOne) {
  Store s = open();
  submit(s, sweep_toml("[0.1]"));
  const auto first = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(first.has_value());
  s.record_checkpoint(first->lease_id, {"checkpoints/1/0-a.h5", 100, "aa", 0.5, 0}, kT0 + 1);
  s.release_job(first->lease_id, kT0 + 2, "walltime warning (SIGUSR1)");
  const auto second = s.lease_job(kWorkerB, kT0 + 3, kLeaseMs);
  ASSERT_TRUE(second.has_value());
  EXPECT_EQ(s.record_checkpoint(second->lease_id, {"checkpoints/1/0-b.h5", 90, "bb", 0.1, 0}, kT0 + 4),
            "checkpoints/1/0-a.h5");
  s.release_job(second->lease_id, kT0 + 5, "walltime warning (SIGUSR1)");
  const auto third = s.lease_job(kWorkerA, kT0 + 6, kLeaseMs);
  ASSERT_TRUE(third.has_value());
  ASSERT_TRUE(third->job.checkpoint.has_value());
  EXPECT_EQ(third->job.checkpoint->path, "checkpoints/1/0-b.h5");
  EXPECT_DOUBLE_EQ(third->job.checkpoint->sim_time, 0.1);
}

// Workers run on while the server is down; at its start every lease gets at
// least a lease's time from then, so their next heartbeat is in time.
TEST_F(StoreTest, LeasesAreExtendedToOutlastAServerRestart) {
  Store s = open();
  const int64_t sweep = submit(s, sweep_toml("[0.1, 0.2]"));
  const auto l = s.lease_job(kWorkerA, kT0, 1000);
  ASSERT_TRUE(l.has_value());
  const int64_t restart = kT0 + 50'000;  // the server was down for 50 s
  EXPECT_EQ(s.extend_leases(restart + 1000), 1);
  EXPECT_EQ(s.expire_leases(restart + 999), 0);
  EXPECT_EQ(s.heartbeat(l->lease_id, Progress{}, restart + 500, 1000).cancelled, false);
  EXPECT_EQ(s.expire_leases(restart + 1499), 0);  // the heartbeat renewed it
  EXPECT_EQ(s.expire_leases(restart + 1500), 1);
  EXPECT_EQ(s.count_jobs(sweep).queued, 2);
  EXPECT_EQ(s.extend_leases(restart + 1000), 0);  // none leased now
}

TEST_F(StoreTest, OnlyTheCurrentLeaseMayStoreACheckpoint) {
  Store s = open();
  submit(s, sweep_toml("[0.1]"));
  const auto lost = s.lease_job(kWorkerA, kT0, 100);
  ASSERT_TRUE(lost.has_value());
  s.record_checkpoint(lost->lease_id, {"checkpoints/1/0-a.h5", 100, "aa", 0.1, 0}, kT0 + 1);
  EXPECT_EQ(s.expire_leases(kT0 + 200), 1);
  const auto next = s.lease_job(kWorkerB, kT0 + 300, kLeaseMs);
  ASSERT_TRUE(next.has_value());
  ASSERT_TRUE(next->job.checkpoint.has_value());  // survives the expiry
  EXPECT_DOUBLE_EQ(next->job.checkpoint->sim_time, 0.1);
  // The lost worker comes back with a later checkpoint: refused, and the
  // stored one stays the one its successor resumed from.
  EXPECT_THROW(s.record_checkpoint(lost->lease_id, {"checkpoints/1/0-z.h5", 100, "zz", 0.9, 0}, kT0 + 301),
               StaleLease);
  EXPECT_EQ(s.get_job(next->job.id).checkpoint->path, "checkpoints/1/0-a.h5");
  EXPECT_THROW(s.record_checkpoint(next->lease_id, {"", 1, "x", 0.2, 0}, kT0 + 302), InvalidArgument);
}

TEST_F(StoreTest, ARetriedJobKeepsItsCheckpointAndTheSweepItsInterval) {
  Store s = open();
  const int64_t sweep =
      submit_sweep_file(s, "", "name = \"c\"\ncheckpoint_every = 2.5\n[scene]\npreset = \"binary-collision\"\n", "c.toml",
                     10, kT0)
          .sweep_id;
  EXPECT_DOUBLE_EQ(s.get_sweep(sweep).checkpoint_every_s, 150.0);
  const auto l = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_DOUBLE_EQ(l->job.checkpoint_every_s, 150.0);
  s.record_checkpoint(l->lease_id, {"checkpoints/1/0-a.h5", 5, "aa", 0.3, 0}, kT0 + 1);
  s.fail_job(l->lease_id, "disk full", false, kT0 + 2);
  const JobRecord retried = s.retry_job(l->job.id, kT0 + 3);
  ASSERT_TRUE(retried.checkpoint.has_value());
  EXPECT_DOUBLE_EQ(retried.checkpoint->sim_time, 0.3);
  // A sweep without the key gets the default.
  const int64_t plain = submit(s, sweep_toml("[0.1]"));
  EXPECT_DOUBLE_EQ(s.get_sweep(plain).checkpoint_every_s, kCheckpointEveryDefaultMin * 60.0);
}

// ---- workers' logs ----------------------------------------------------------------

// A failure and a give-back keep the end of the worker's log with their
// attempt, bytes as sent (a NUL, invalid UTF-8); a completion and an
// expiry keep none. The logs are read only when asked for.
TEST_F(StoreTest, AFailureOrAGiveBackKeepsTheWorkersLogWithItsAttempt) {
  Store s = open();
  submit(s, sweep_toml("[0.1]"));
  const std::string log1 = std::string("wetbed-worker: running sweeps/1/jobs/0\n\0\xff i/o error\n", 48);
  const std::string log2 = "wetbed-worker: giving back sweeps/1/jobs/0\n";
  const auto a = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(a.has_value());
  s.fail_job(a->lease_id, "i/o error: disk full", true, kT0 + 1, log1);
  const auto b = s.lease_job(kWorkerB, kT0 + 2, kLeaseMs);
  ASSERT_TRUE(b.has_value());
  s.release_job(b->lease_id, kT0 + 3, "SIGTERM", log2);
  const auto c = s.lease_job(kWorkerA, kT0 + 4, 100);
  ASSERT_TRUE(c.has_value());
  EXPECT_EQ(s.expire_leases(kT0 + 200), 1);
  const auto d = s.lease_job(kWorkerB, kT0 + 300, kLeaseMs);
  ASSERT_TRUE(d.has_value());
  s.complete_job(d->lease_id, "results/1/0.h5", 10, std::string(64, 'f'), "{}", kT0 + 301);

  const auto with = s.list_attempts(a->job.id, /*with_logs=*/true);
  ASSERT_EQ(with.size(), 4u);
  EXPECT_EQ(with[0].outcome, "failed");
  EXPECT_EQ(with[0].log_tail, log1);
  EXPECT_EQ(with[0].log_tail_bytes, static_cast<int64_t>(log1.size()));
  EXPECT_EQ(with[1].outcome, "released");
  EXPECT_EQ(with[1].log_tail, log2);
  EXPECT_EQ(with[2].outcome, "lease expired");
  EXPECT_EQ(with[2].log_tail, "");
  EXPECT_EQ(with[2].log_tail_bytes, 0);
  EXPECT_EQ(with[3].outcome, "succeeded");
  EXPECT_EQ(with[3].log_tail_bytes, 0);
  const auto without = s.list_attempts(a->job.id);
  ASSERT_EQ(without.size(), 4u);
  EXPECT_EQ(without[0].log_tail, "");
  EXPECT_EQ(without[0].log_tail_bytes, static_cast<int64_t>(log1.size()));
  EXPECT_EQ(without[1].log_tail_bytes, static_cast<int64_t>(log2.size()));
}

// A log above kMaxLogTailBytes keeps its end, from the start of a line,
// after a line that says how much was cut and the limit; a cancelled job's
// failure keeps its log too.
TEST_F(StoreTest, ALogAboveTheLimitKeepsItsEndAndSaysWhatWasCut) {
  std::string log;
  for (int i = 0; log.size() < 3 * kMaxLogTailBytes; ++i) log += "line " + std::to_string(i) + " of the worker\n";
  EXPECT_EQ(cut_log_tail("short\n"), "short\n");
  const std::string exact(kMaxLogTailBytes, 'x');
  EXPECT_EQ(cut_log_tail(exact), exact);
  const std::string cut = cut_log_tail(log);
  EXPECT_LE(cut.size(), kMaxLogTailBytes);
  EXPECT_GT(cut.size(), kMaxLogTailBytes - 1200);
  const size_t first_line = cut.find('\n');
  ASSERT_NE(first_line, std::string::npos);
  const std::string note = cut.substr(0, first_line);
  const std::string rest = cut.substr(first_line + 1);
  EXPECT_EQ(note, "[the first " + std::to_string(log.size() - rest.size()) + " of " + std::to_string(log.size()) +
                      " bytes of this log were cut: an attempt keeps at most 65536]");
  EXPECT_EQ(log.substr(log.size() - rest.size()), rest);  // the end, as it was
  EXPECT_EQ(rest.rfind("line ", 0), 0u);                  // from the start of a line
  EXPECT_EQ(log[log.size() - rest.size() - 1], '\n');

  Store s = open();
  const int64_t sweep = submit(s, sweep_toml("[0.1]"));
  const auto l = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  s.cancel_sweep(sweep, kT0 + 1);
  EXPECT_EQ(s.fail_job(l->lease_id, "stopped", true, kT0 + 2, log).state, JobState::Cancelled);
  const auto attempts = s.list_attempts(l->job.id, true);
  ASSERT_EQ(attempts.size(), 1u);
  EXPECT_EQ(attempts[0].outcome, "cancelled");
  EXPECT_EQ(attempts[0].log_tail, cut);
  EXPECT_EQ(attempts[0].log_tail_bytes, static_cast<int64_t>(cut.size()));
}

// A version-5 database (before logs) is migrated in place: its attempts
// stay, without logs, and new ones keep theirs.
TEST_F(StoreTest, AVersionFiveDatabaseGetsLogsKeepingItsAttempts) {
  int64_t job_id = 0;
  {
    Store s = open();
    submit(s, sweep_toml("[0.1]"));
    const auto l = s.lease_job(kWorkerA, kT0, kLeaseMs);
    ASSERT_TRUE(l.has_value());
    job_id = l->job.id;
    s.fail_job(l->lease_id, "disk full", true, kT0 + 1);
  }
  const std::string path = (dir_ / "wetbed.sqlite").string();
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  for (const char* sql : {"ALTER TABLE attempts DROP COLUMN log_tail", "PRAGMA user_version = 5"})
    ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, nullptr), SQLITE_OK) << sql << ": " << sqlite3_errmsg(db);
  sqlite3_close(db);
  Store s = open();
  EXPECT_EQ(s.schema_version(), 6);
  auto attempts = s.list_attempts(job_id, true);
  ASSERT_EQ(attempts.size(), 1u);
  EXPECT_EQ(attempts[0].message, "disk full");
  EXPECT_EQ(attempts[0].log_tail_bytes, 0);
  const auto l = s.lease_job(kWorkerB, kT0 + 2, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  s.release_job(l->lease_id, kT0 + 3, "SIGTERM", "log of attempt 2\n");
  attempts = s.list_attempts(job_id, true);
  ASSERT_EQ(attempts.size(), 2u);
  EXPECT_EQ(attempts[1].log_tail, "log of attempt 2\n");
}

// ---- cancel and retry -------------------------------------------------------------

TEST_F(StoreTest, CancellingAQueuedJobIsImmediateALeasedOneReachesItsWorker) {
  Store s = open();
  const int64_t sweep = submit(s, sweep_toml("[0.1, 0.2, 0.3]"));
  const auto jobs = all_jobs(s, sweep);
  // Queued: cancelled at once, never leased.
  EXPECT_EQ(s.cancel_job(jobs[0].id, kT0 + 1).cancelled, 1);
  EXPECT_EQ(s.get_job(jobs[0].id).state, JobState::Cancelled);
  auto l = s.lease_job(kWorkerA, kT0 + 2, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(l->job.id, jobs[1].id);
  // Leased: flagged; the heartbeat says so; the worker's report ends it.
  const CancelResult c = s.cancel_job(jobs[1].id, kT0 + 3);
  EXPECT_EQ(c.cancelled, 0);
  EXPECT_EQ(c.requested, 1);
  EXPECT_EQ(s.get_job(jobs[1].id).state, JobState::Leased);
  EXPECT_TRUE(s.get_job(jobs[1].id).cancel_requested);
  EXPECT_TRUE(s.heartbeat(l->lease_id, {}, kT0 + 4, kLeaseMs).cancelled);
  JobRecord j = s.fail_job(l->lease_id, "cancelled by the server", true, kT0 + 5);
  EXPECT_EQ(j.state, JobState::Cancelled);
  EXPECT_EQ(s.list_attempts(j.id).at(0).outcome, "cancelled");
  // Terminal jobs are left alone.
  EXPECT_EQ(s.cancel_job(jobs[1].id, kT0 + 6).cancelled + s.cancel_job(jobs[1].id, kT0 + 6).requested, 0);
  EXPECT_THROW(s.cancel_job(jobs.back().id + 100, kT0), NotFound);
  // The third job is still queued and leasable.
  l = s.lease_job(kWorkerA, kT0 + 7, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(l->job.id, jobs[2].id);
  EXPECT_EQ(s.count_jobs(sweep), (StateCounts{0, 1, 0, 0, 2}));
}

TEST_F(StoreTest, CancellingASweepCancelsQueuedJobsAndTellsLeasedOnes) {
  Store s = open();
  const int64_t sweep = submit(s, sweep_toml("[0.1, 0.2, 0.3, 0.4]"));
  const int64_t other = submit(s, sweep_toml("[0.1]"));
  const auto a = s.lease_job(kWorkerA, kT0, kLeaseMs);
  const auto b = s.lease_job(kWorkerB, kT0, 1000);
  ASSERT_TRUE(a && b);
  const CancelResult c = s.cancel_sweep(sweep, kT0 + 10);
  EXPECT_EQ(c.cancelled, 2);
  EXPECT_EQ(c.requested, 2);
  EXPECT_TRUE(s.get_sweep(sweep).cancelled);
  EXPECT_EQ(s.count_jobs(sweep), (StateCounts{0, 2, 0, 0, 2}));
  EXPECT_TRUE(s.heartbeat(a->lease_id, {}, kT0 + 20, kLeaseMs).cancelled);
  EXPECT_EQ(s.release_job(a->lease_id, kT0 + 30).state, JobState::Cancelled);
  // A cancelled job whose worker vanished: its expiry cancels it, no requeue.
  EXPECT_EQ(s.expire_leases(kT0 + 1000), 1);
  EXPECT_EQ(s.get_job(b->job.id).state, JobState::Cancelled);
  EXPECT_EQ(s.count_jobs(sweep), (StateCounts{0, 0, 0, 0, 4}));
  // Only the other sweep is left to lease.
  const auto next = s.lease_job(kWorkerA, kT0 + 2000, kLeaseMs);
  ASSERT_TRUE(next.has_value());
  EXPECT_EQ(next->job.sweep_id, other);
  EXPECT_FALSE(s.lease_job(kWorkerA, kT0 + 2000, kLeaseMs).has_value());
  const CancelResult again = s.cancel_sweep(sweep, kT0 + 3000);
  EXPECT_EQ(again.cancelled + again.requested, 0);
  EXPECT_THROW(s.cancel_sweep(other + 1, kT0), NotFound);
}

// A requeued job's last failure is not its cancel reason.
TEST_F(StoreTest, CancellingASweepClearsTheLastFailureOfTheJobsItCancels) {
  Store s = open();
  const int64_t sweep = submit(s, sweep_toml("[0.1]", 0, 3));
  const auto l = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(s.fail_job(l->lease_id, "disk full on node", true, kT0 + 1).failure_reason, "disk full on node");
  s.cancel_sweep(sweep, kT0 + 2);
  const JobRecord j = s.get_job(l->job.id);
  EXPECT_EQ(j.state, JobState::Cancelled);
  EXPECT_TRUE(j.failure_reason.empty()) << j.failure_reason;
}

// A job retried in a cancelled sweep runs, so the sweep is no longer marked
// cancelled (its state then follows its jobs).
TEST_F(StoreTest, RetryingAJobOfACancelledSweepClearsTheSweepsCancelMark) {
  Store s = open();
  const int64_t sweep = submit(s, sweep_toml("[0.1, 0.2]"));
  s.cancel_sweep(sweep, kT0 + 1);
  ASSERT_TRUE(s.get_sweep(sweep).cancelled);
  const auto jobs = all_jobs(s, sweep);
  s.retry_job(jobs[0].id, kT0 + 2);
  EXPECT_FALSE(s.get_sweep(sweep).cancelled);
  EXPECT_EQ(s.count_jobs(sweep), (StateCounts{1, 0, 0, 0, 1}));
}

// The expiry that ends the budget counts the expiries of this budget only:
// not those before a retry, and the message says when failures used it up too.
TEST_F(StoreTest, AnExpiryThatEndsTheBudgetCountsOnlyThatBudgetsExpiries) {
  Store s = open();
  const int64_t sweep = submit(s, sweep_toml("[0.1]", 0, 2));
  int64_t now = kT0;
  const auto expire_one = [&] {
    const auto l = s.lease_job(kWorkerA, now, 1000);
    ASSERT_TRUE(l.has_value());
    now += 1000;
    ASSERT_EQ(s.expire_leases(now), 1);
  };
  expire_one();
  expire_one();
  const int64_t job = all_jobs(s, sweep).at(0).id;
  EXPECT_EQ(s.get_job(job).failure_reason, "lease expired 2 times (max_attempts 2)");
  s.retry_job(job, now);
  const auto l = s.lease_job(kWorkerA, now, 1000);
  ASSERT_TRUE(l.has_value());
  s.fail_job(l->lease_id, "node lost", true, now + 1);
  expire_one();
  const JobRecord j = s.get_job(job);
  EXPECT_EQ(j.state, JobState::Failed);
  EXPECT_EQ(j.failure_reason, "lease expired on the last of 2 attempts (1 expired, the others failed; max_attempts 2)");
}

TEST_F(StoreTest, RetryRequeuesFailedAndCancelledJobsWithAFreshBudget) {
  Store s = open();
  const int64_t sweep = submit(s, sweep_toml("[0.1, 0.2, 0.3]", 0, 1));
  const auto jobs = all_jobs(s, sweep);
  auto l = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  s.fail_job(l->lease_id, "bad", false, kT0 + 1);
  s.cancel_job(jobs[1].id, kT0 + 2);
  JobRecord j = s.retry_job(jobs[0].id, kT0 + 3);
  EXPECT_EQ(j.state, JobState::Queued);
  EXPECT_EQ(j.attempts, 0);
  EXPECT_TRUE(j.failure_reason.empty());
  EXPECT_FALSE(j.finished_at_ms.has_value());
  EXPECT_EQ(s.retry_job(jobs[1].id, kT0 + 3).state, JobState::Queued);
  EXPECT_THROW(s.retry_job(jobs[2].id, kT0 + 3), WrongState);  // queued
  EXPECT_THROW(s.retry_job(jobs[2].id + 100, kT0 + 3), NotFound);
  l = s.lease_job(kWorkerA, kT0 + 4, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(l->job.id, jobs[0].id);
  EXPECT_EQ(l->attempt_number, 2);  // the history is kept
  EXPECT_THROW(s.retry_job(jobs[0].id, kT0 + 5), WrongState);  // leased
  s.complete_job(l->lease_id, "r.h5", 1, "x", "{}", kT0 + 5);
  EXPECT_THROW(s.retry_job(jobs[0].id, kT0 + 6), WrongState);  // succeeded
  EXPECT_EQ(s.get_job(jobs[0].id).state, JobState::Succeeded);
}

// ---- lists -------------------------------------------------------------------------

TEST_F(StoreTest, PagesCoverEveryItemExactlyOnce) {
  Store s = open();
  std::vector<int64_t> sweeps;
  // Without reuse, so that all eight identical jobs can be leased at once below.
  const std::string one = "reuse = false\n" + sweep_toml("[0.1]");
  for (int i = 0; i < 7; ++i) sweeps.push_back(submit(s, one));

  std::vector<int64_t> seen;
  std::string token;
  int pages = 0;
  do {
    const Page<SweepRecord> page = s.list_sweeps(3, token);
    EXPECT_LE(page.items.size(), 3u);
    for (const auto& sw : page.items) {
      seen.push_back(sw.id);
      EXPECT_EQ(sw.counts.queued, 1);
    }
    token = page.next_page_token;
    // A sweep added while paging comes after the ones already listed.
    if (pages == 0) sweeps.push_back(submit(s, one));
    ++pages;
  } while (!token.empty() && pages < 10);
  EXPECT_EQ(seen, sweeps);
  EXPECT_EQ(pages, 3);
  EXPECT_EQ(s.list_sweeps(0, "").items.size(), 8u);  // 0: the default size
  EXPECT_TRUE(s.list_sweeps(8, "").next_page_token.empty());

  // Jobs: 40 of them, and a state filter.
  const int64_t big = submit(s, sweep_toml("{ linspace = [0.1, 0.5, 40] }"));
  // Lease the 8 one-job sweeps and the first 3 jobs of the big one.
  for (int i = 0; i < 11; ++i) ASSERT_TRUE(s.lease_job(kWorkerA, kT0, kLeaseMs).has_value());
  const std::vector<std::pair<std::optional<JobState>, size_t>> cases = {
      {std::nullopt, 40}, {JobState::Queued, 37}, {JobState::Leased, 3}, {JobState::Succeeded, 0}};
  for (const auto& [state, count] : cases) {
    std::set<int64_t> ids;
    std::vector<int64_t> indices;
    token.clear();
    int n = 0;
    do {
      const Page<JobRecord> page = s.list_jobs(big, state, 7, token);
      for (const auto& j : page.items) {
        EXPECT_TRUE(ids.insert(j.id).second) << "job " << j.id << " listed twice";
        indices.push_back(j.index);
        if (state) {
          EXPECT_EQ(j.state, *state);
        }
      }
      token = page.next_page_token;
    } while (!token.empty() && ++n < 20);
    EXPECT_EQ(ids.size(), count) << (state ? job_state_name(*state) : "all");
    EXPECT_TRUE(std::is_sorted(indices.begin(), indices.end()));
  }
  // Tokens are checked: only the list (and filter) that issued one takes it.
  const std::string jobs_token = s.list_jobs(big, std::nullopt, 7, "").next_page_token;
  const std::string sweeps_token = s.list_sweeps(2, "").next_page_token;
  ASSERT_FALSE(jobs_token.empty());
  EXPECT_EQ(s.list_jobs(big, std::nullopt, 7, jobs_token).items.at(0).index, 7);
  EXPECT_THROW(s.list_jobs(big, JobState::Queued, 7, jobs_token), InvalidArgument);
  EXPECT_THROW(s.list_jobs(big, std::nullopt, 7, sweeps_token), InvalidArgument);
  EXPECT_THROW(s.list_sweeps(2, jobs_token), InvalidArgument);
  EXPECT_THROW(s.list_sweeps(2, "zz"), InvalidArgument);
  EXPECT_THROW(s.list_sweeps(2, "abc"), InvalidArgument);
  EXPECT_THROW(s.list_sweeps(-1, ""), InvalidArgument);
}

TEST_F(StoreTest, NewestFirstPagesGoBackwardsAndKeepTheirOwnTokens) {
  Store s = open();
  std::vector<int64_t> sweeps;
  for (int i = 0; i < 5; ++i) sweeps.push_back(submit(s, sweep_toml("[0.1]")));
  std::vector<int64_t> seen;
  std::string token;
  int pages = 0;
  do {
    const Page<SweepRecord> page = s.list_sweeps(2, token, true);
    for (const auto& sw : page.items) seen.push_back(sw.id);
    token = page.next_page_token;
  } while (!token.empty() && ++pages < 10);
  std::reverse(sweeps.begin(), sweeps.end());
  EXPECT_EQ(seen, sweeps);
  const std::string newest_token = s.list_sweeps(2, "", true).next_page_token;
  const std::string oldest_token = s.list_sweeps(2, "").next_page_token;
  EXPECT_THROW(s.list_sweeps(2, newest_token), InvalidArgument);
  EXPECT_THROW(s.list_sweeps(2, oldest_token, true), InvalidArgument);
}

TEST_F(StoreTest, AJobIsFoundByItsSweepAndIndex) {
  Store s = open();
  submit(s, sweep_toml("[0.1]"));
  const int64_t sweep = submit(s, sweep_toml("[0.1, 0.2, 0.3]"));
  const JobRecord j = s.get_job_at(sweep, 2);
  EXPECT_EQ(j.sweep_id, sweep);
  EXPECT_EQ(j.index, 2);
  EXPECT_EQ(j.id, all_jobs(s, sweep).at(2).id);
  try {
    s.get_job_at(sweep, 3);
    ADD_FAILURE() << "expected NotFound";
  } catch (const NotFound& e) {
    EXPECT_NE(std::string(e.what()).find("has no job 3 (it has 3 jobs, 0..2)"), std::string::npos) << e.what();
  }
  EXPECT_THROW(s.get_job_at(sweep + 10, 0), NotFound);
}

// ---- reuse (issue 25) -------------------------------------------------------------

namespace {

// A summary as a worker sends it: the hash the result file declares.
std::string summary_declaring(const std::string& scene_hash) {
  return R"({"numbers":{"restitution":0.875},"texts":{"scene_hash":")" + scene_hash + R"("}})";
}

// A result file in the data folder (results/SWEEP/INDEX.h5) and its size.
std::pair<std::string, int64_t> write_result(const fs::path& data_dir, const JobRecord& j) {
  const std::string rel = "results/" + std::to_string(j.sweep_id) + "/" + std::to_string(j.index) + ".h5";
  fs::create_directories((data_dir / rel).parent_path());
  const std::string content = "result of job " + std::to_string(j.id) + " " + j.scene_hash;
  std::ofstream(data_dir / rel, std::ios::binary) << content;
  return {rel, static_cast<int64_t>(content.size())};
}

// Leases and completes every queued job, as workers running this solver
// would: files in place, summaries declaring the jobs' own hashes.
void run_all(Store& s, const fs::path& data_dir, int64_t now) {
  while (const auto l = s.lease_job(kWorkerA, now, kLeaseMs)) {
    const auto [rel, size] = write_result(data_dir, l->job);
    s.complete_job(l->lease_id, rel, size, std::string(64, 'c'), summary_declaring(l->job.scene_hash), now + 1);
  }
}

}  // namespace

TEST_F(StoreTest, ASecondIdenticalSubmissionTakesTheResultsAndIsNeverLeased) {
  Store s = open();
  const int64_t first = submit(s, sweep_toml("[0.1, 0.2]"));
  run_all(s, dir_, kT0);
  const auto done = all_jobs(s, first);

  const SubmitResult again = submit_sweep_file(s, "", sweep_toml("[0.1, 0.2]"), "s.toml", 100, kT0 + 10);
  EXPECT_EQ(again.reused, 2);
  EXPECT_TRUE(s.get_sweep(again.sweep_id).reuse);
  EXPECT_EQ(s.count_jobs(again.sweep_id), (StateCounts{0, 0, 2, 0, 0}));
  const auto reused = all_jobs(s, again.sweep_id);
  ASSERT_EQ(reused.size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    const JobRecord& j = reused[i];
    EXPECT_EQ(j.state, JobState::Succeeded);
    ASSERT_TRUE(j.reused_from.has_value());
    EXPECT_EQ(*j.reused_from, (JobRef{done[i].id, first, static_cast<int64_t>(i)}));
    EXPECT_EQ(j.scene_hash, done[i].scene_hash);
    EXPECT_EQ(j.result_path, done[i].result_path);  // the same file, never deleted
    EXPECT_EQ(j.result_size, done[i].result_size);
    EXPECT_EQ(j.result_sha256, done[i].result_sha256);
    EXPECT_EQ(j.summary_json, done[i].summary_json);
    EXPECT_EQ(j.attempts, 0);
    EXPECT_EQ(j.finished_at_ms, kT0 + 10);
    EXPECT_TRUE(s.list_attempts(j.id).empty());
    EXPECT_FALSE(done[i].reused_from.has_value());
  }
  EXPECT_FALSE(s.lease_job(kWorkerA, kT0 + 11, kLeaseMs).has_value()) << "a reused job was offered";

  // A third submission names the job that computed the result, not the reuse.
  const int64_t third = submit(s, sweep_toml("[0.2]"), kT0 + 20);
  const JobRecord j = all_jobs(s, third).at(0);
  EXPECT_EQ(j.state, JobState::Succeeded);
  EXPECT_EQ(j.reused_from->job_id, done[1].id);
}

TEST_F(StoreTest, NoReuseOrReuseFalseInTheFileGivesRunnableJobs) {
  Store s = open();
  submit(s, sweep_toml("[0.1]"));
  run_all(s, dir_, kT0);
  const SubmitResult flagged = submit_sweep_file(s, "", sweep_toml("[0.1]"), "s.toml", 100, kT0 + 10, INT64_MAX, true);
  EXPECT_EQ(flagged.reused, 0);
  EXPECT_FALSE(s.get_sweep(flagged.sweep_id).reuse);
  const std::string off = "reuse = false\n" + sweep_toml("[0.1]");
  const SubmitResult in_file = submit_sweep_file(s, "", off, "s.toml", 100, kT0 + 11);
  EXPECT_FALSE(s.get_sweep(in_file.sweep_id).reuse);
  for (const int64_t sweep : {flagged.sweep_id, in_file.sweep_id}) {
    const auto l = s.lease_job(kWorkerA, kT0 + 12, kLeaseMs);
    ASSERT_TRUE(l.has_value());
    EXPECT_EQ(l->job.sweep_id, sweep);
    EXPECT_FALSE(l->job.reused_from.has_value());
  }
  EXPECT_THROW(submit_sweep_file(s, "", "reuse = 1\n" + sweep_toml("[0.1]"), "s.toml", 100, kT0), SweepError);
}

TEST_F(StoreTest, ASceneWithOneKeyChangedIsNotReused) {
  Store s = open();
  const int64_t first = submit(s, sweep_toml("[0.1]"));
  run_all(s, dir_, kT0);
  // Another value of the swept key; the same value with another [scene] key.
  const int64_t other_point = submit(s, sweep_toml("[0.1, 0.25]"), kT0 + 10);
  const std::string sliding = "name = \"t\"\n[scene]\npreset = \"binary-collision\"\ntangential_speed = 0.05\n"
                                "[sweep]\nnormal_speed = [0.1]\n";
  const int64_t other_scene = submit(s, sliding, kT0 + 11);
  const auto jobs = all_jobs(s, other_point);
  EXPECT_EQ(jobs[0].state, JobState::Succeeded);
  EXPECT_EQ(jobs[0].reused_from->sweep_id, first);
  EXPECT_EQ(jobs[1].state, JobState::Queued);
  EXPECT_FALSE(jobs[1].reused_from.has_value());
  const JobRecord slid = all_jobs(s, other_scene).at(0);
  EXPECT_NE(slid.scene_hash, jobs[0].scene_hash);
  EXPECT_EQ(slid.state, JobState::Queued);
}

// The hash covers the solver version: a result whose file declares another
// hash (another solver version made it) is not taken, nor one whose file is
// gone or has another size.
TEST_F(StoreTest, AResultOfAnotherSolverVersionOrWithoutItsFileIsNotReused) {
  Store s = open();
  submit(s, sweep_toml("[0.1, 0.2, 0.3]"));
  for (int k = 0; k < 3; ++k) {
    const auto l = s.lease_job(kWorkerA, kT0, kLeaseMs);
    ASSERT_TRUE(l.has_value());
    const auto [rel, size] = write_result(dir_, l->job);
    const std::string declared = k == 0 ? scene_hash(l->job.scene_toml) : std::string(64, 'e');
    EXPECT_EQ(declared == l->job.scene_hash, k == 0);  // the server's hash is the solver's
    s.complete_job(l->lease_id, rel, size, "cc", summary_declaring(declared), kT0 + 1);
    if (k == 2) fs::remove(dir_ / rel);
  }
  const int64_t again = submit(s, sweep_toml("[0.1, 0.2, 0.3]"), kT0 + 10);
  const auto jobs = all_jobs(s, again);
  EXPECT_EQ(jobs[0].state, JobState::Succeeded);
  EXPECT_EQ(jobs[1].state, JobState::Queued) << "a result of another solver version was reused";
  EXPECT_EQ(jobs[2].state, JobState::Queued);
  // The first file, cut short, is not reused either.
  std::ofstream(dir_ / jobs[0].result_path, std::ios::trunc) << "x";
  EXPECT_EQ(all_jobs(s, submit(s, sweep_toml("[0.1]"), kT0 + 20)).at(0).state, JobState::Queued);
}

TEST_F(StoreTest, QueuedJobsTakeTheResultWhenAJobWithTheirHashSucceedsOrBeforeALease) {
  Store s = open();
  const int64_t first = submit(s, sweep_toml("[0.1]"));
  const auto lease = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(lease.has_value());
  const int64_t waiting = submit(s, sweep_toml("[0.1]"), kT0 + 1);  // nothing to reuse yet
  const int64_t unreused = submit_sweep_file(s, "", sweep_toml("[0.1]"), "s.toml", 100, kT0 + 1, INT64_MAX, true).sweep_id;
  EXPECT_EQ(all_jobs(s, waiting).at(0).state, JobState::Queued);
  const auto [rel, size] = write_result(dir_, lease->job);
  std::vector<std::string> freed;
  s.complete_job(lease->lease_id, rel, size, "cc", summary_declaring(lease->job.scene_hash), kT0 + 2, &freed);
  EXPECT_TRUE(freed.empty());
  const JobRecord w = all_jobs(s, waiting).at(0);
  EXPECT_EQ(w.state, JobState::Succeeded);
  EXPECT_EQ(w.reused_from->sweep_id, first);
  EXPECT_EQ(w.result_path, rel);
  EXPECT_EQ(all_jobs(s, unreused).at(0).state, JobState::Queued);  // no_reuse: runs

  // A job queued again after its twin succeeded takes the result when a
  // worker asks, instead of being leased; its checkpoint goes to the caller.
  const int64_t late = submit(s, sweep_toml("[0.2]"), kT0 + 3);
  const int64_t twin = submit_sweep_file(s, "", sweep_toml("[0.2]"), "s.toml", 100, kT0 + 3, INT64_MAX, true).sweep_id;
  auto l = s.lease_job(kWorkerA, kT0 + 4, kLeaseMs);  // sweep `unreused`
  ASSERT_TRUE(l.has_value());
  s.fail_job(l->lease_id, "x", false, kT0 + 4);
  l = s.lease_job(kWorkerA, kT0 + 5, kLeaseMs);
  ASSERT_EQ(l->job.sweep_id, late);
  s.record_checkpoint(l->lease_id, {"checkpoints/late.h5", 10, "dd", 0.1, 0}, kT0 + 5);
  s.fail_job(l->lease_id, "node lost", false, kT0 + 6);
  l = s.lease_job(kWorkerA, kT0 + 7, kLeaseMs);
  ASSERT_EQ(l->job.sweep_id, twin);
  const auto [rel2, size2] = write_result(dir_, l->job);
  s.complete_job(l->lease_id, rel2, size2, "cc", summary_declaring(l->job.scene_hash), kT0 + 8);
  EXPECT_EQ(all_jobs(s, late).at(0).state, JobState::Failed);  // not queued: left alone
  s.retry_job(all_jobs(s, late).at(0).id, kT0 + 9);
  freed.clear();
  EXPECT_FALSE(s.lease_job(kWorkerA, kT0 + 10, kLeaseMs, {}, &freed).has_value()) << "the retried job was leased";
  EXPECT_EQ(freed, std::vector<std::string>{"checkpoints/late.h5"});
  const JobRecord r = all_jobs(s, late).at(0);
  EXPECT_EQ(r.state, JobState::Succeeded);
  EXPECT_EQ(r.reused_from->sweep_id, twin);
  EXPECT_FALSE(r.checkpoint.has_value());
}

// A job without a checkpoint of its own starts from the latest checkpoint of
// an unfinished job with its hash: the linker makes it a file of the job's
// own, the lease carries it and the attempt is a resumed one.
TEST_F(StoreTest, AFirstLeaseResumesFromTheCheckpointOfAnUnfinishedJobWithTheSameHash) {
  Store s = open();
  const int64_t failed = submit(s, sweep_toml("[0.1]"));
  auto l = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  s.record_checkpoint(l->lease_id, {"checkpoints/1/0-a.h5", 100, "aa", 0.25, 0}, kT0 + 1);
  s.fail_job(l->lease_id, "lease expired 3 times", false, kT0 + 2);
  const int64_t cancelled = submit(s, sweep_toml("[0.1]"), kT0 + 3);
  l = s.lease_job(kWorkerA, kT0 + 3, kLeaseMs);  // adopts 0.25 (no linker: none)
  ASSERT_TRUE(l.has_value());
  EXPECT_FALSE(l->job.checkpoint.has_value()) << "adopted without a linker";
  s.record_checkpoint(l->lease_id, {"checkpoints/2/0-b.h5", 110, "bb", 0.5, 0}, kT0 + 4);
  s.cancel_job(l->job.id, kT0 + 5);
  s.release_job(l->lease_id, kT0 + 5);
  EXPECT_EQ(s.get_job(l->job.id).state, JobState::Cancelled);

  const int64_t plain = submit_sweep_file(s, "", sweep_toml("[0.1]"), "s.toml", 100, kT0 + 6, INT64_MAX, true).sweep_id;
  const int64_t fresh = submit(s, sweep_toml("[0.1]"), kT0 + 6);
  std::vector<std::pair<int64_t, CheckpointRecord>> calls;
  const CheckpointLinker link = [&](const JobRecord& job, const CheckpointRecord& from) -> std::optional<std::string> {
    calls.emplace_back(job.sweep_id, from);
    return "checkpoints/" + std::to_string(job.sweep_id) + "/0-linked.h5";
  };
  l = s.lease_job(kWorkerA, kT0 + 7, kLeaseMs, link);  // `plain` first: no_reuse, no checkpoint
  ASSERT_EQ(l->job.sweep_id, plain);
  EXPECT_FALSE(l->job.checkpoint.has_value());
  EXPECT_TRUE(calls.empty());
  s.fail_job(l->lease_id, "x", false, kT0 + 7);

  l = s.lease_job(kWorkerB, kT0 + 8, kLeaseMs, link);
  ASSERT_EQ(l->job.sweep_id, fresh);
  ASSERT_EQ(calls.size(), 1u);
  EXPECT_EQ(calls[0].first, fresh);
  EXPECT_EQ(calls[0].second.path, "checkpoints/2/0-b.h5");  // the latest in simulated time
  ASSERT_TRUE(l->job.checkpoint.has_value());
  EXPECT_EQ(l->job.checkpoint->path, "checkpoints/" + std::to_string(fresh) + "/0-linked.h5");
  EXPECT_EQ(l->job.checkpoint->size, 110);
  EXPECT_EQ(l->job.checkpoint->sha256, "bb");
  EXPECT_DOUBLE_EQ(l->job.checkpoint->sim_time, 0.5);
  ASSERT_TRUE(l->job.checkpoint_from.has_value());
  EXPECT_EQ(l->job.checkpoint_from->sweep_id, cancelled);
  EXPECT_EQ(l->job.resumed_attempts, 1);
  const auto attempts = s.list_attempts(l->job.id);
  ASSERT_EQ(attempts.size(), 1u);
  EXPECT_TRUE(attempts[0].resumed);
  EXPECT_DOUBLE_EQ(attempts[0].start_sim_time, 0.5);
  // Its own next checkpoint replaces its own file, not the other job's.
  EXPECT_EQ(s.record_checkpoint(l->lease_id, {"checkpoints/4/0-c.h5", 120, "cc", 0.75, 0}, kT0 + 9),
            "checkpoints/" + std::to_string(fresh) + "/0-linked.h5");
  for (const int64_t other : {failed, cancelled}) EXPECT_TRUE(all_jobs(s, other).at(0).checkpoint.has_value());
  EXPECT_EQ(all_jobs(s, cancelled).at(0).checkpoint->path, "checkpoints/2/0-b.h5");
}

// ---- twins are not run side by side ------------------------------------------------

namespace {

// Completes the lease as a worker of this solver would.
void complete_as_worker(Store& s, const fs::path& data_dir, const Lease& l, int64_t now,
                        std::vector<std::string>* freed = nullptr) {
  const auto [rel, size] = write_result(data_dir, l.job);
  s.complete_job(l.lease_id, rel, size, std::string(64, 'c'), summary_declaring(l.job.scene_hash), now, freed);
}

}  // namespace

// A succeeded job keeps its latest checkpoint; reuse stays as it was: a
// later twin takes the result (and no checkpoint of its own, its own one
// freed), and only when the result's file is gone does a twin run,
// resuming from the succeeded job's checkpoint. A sweep without reuse
// takes neither.
TEST_F(StoreTest, ASucceededJobKeepsItsCheckpointAndATwinResumesFromItOnlyWhenTheResultIsGone) {
  Store s = open();
  const int64_t first = submit(s, sweep_toml("[0.1]"));
  const auto l = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  s.record_checkpoint(l->lease_id, {"checkpoints/1/0-a.h5", 100, "aa", 0.25, 0}, kT0 + 1);
  // A twin queued while the job runs takes its result when it completes.
  const int64_t waiting = submit(s, sweep_toml("[0.1]"), kT0 + 2);
  std::vector<std::string> freed;
  complete_as_worker(s, dir_, *l, kT0 + 3, &freed);
  const JobRecord done = all_jobs(s, first).at(0);
  EXPECT_EQ(done.state, JobState::Succeeded);
  ASSERT_TRUE(done.checkpoint.has_value());
  EXPECT_EQ(done.checkpoint->path, "checkpoints/1/0-a.h5");
  const JobRecord twin = all_jobs(s, waiting).at(0);
  EXPECT_EQ(twin.state, JobState::Succeeded);
  ASSERT_TRUE(twin.reused_from.has_value());
  EXPECT_FALSE(twin.checkpoint.has_value());
  EXPECT_TRUE(freed.empty()) << "the succeeded job's checkpoint must not be freed";
  // Reused at submission too, without a checkpoint and without a lease.
  const JobRecord later = all_jobs(s, submit(s, sweep_toml("[0.1]"), kT0 + 4)).at(0);
  EXPECT_EQ(later.state, JobState::Succeeded);
  EXPECT_FALSE(later.checkpoint.has_value());
  EXPECT_FALSE(s.lease_job(kWorkerA, kT0 + 5, kLeaseMs).has_value());

  // The result's file is gone: a new twin runs, from the kept checkpoint.
  fs::remove(dir_ / done.result_path);
  const int64_t plain = submit_sweep_file(s, "", sweep_toml("[0.1]"), "s.toml", 100, kT0 + 6, INT64_MAX, true).sweep_id;
  const int64_t rerun = submit(s, sweep_toml("[0.1]"), kT0 + 6);
  EXPECT_EQ(all_jobs(s, rerun).at(0).state, JobState::Queued);
  const CheckpointLinker link = [&](const JobRecord& job, const CheckpointRecord& from) -> std::optional<std::string> {
    EXPECT_EQ(from.path, "checkpoints/1/0-a.h5");
    return "checkpoints/" + std::to_string(job.sweep_id) + "/0-linked.h5";
  };
  auto next = s.lease_job(kWorkerB, kT0 + 7, kLeaseMs, link);
  ASSERT_TRUE(next.has_value());
  EXPECT_EQ(next->job.sweep_id, plain);
  EXPECT_FALSE(next->job.checkpoint.has_value()) << "a sweep without reuse took a checkpoint";
  next = s.lease_job(kWorkerB, kT0 + 8, kLeaseMs, link);
  ASSERT_TRUE(next.has_value());
  EXPECT_EQ(next->job.sweep_id, rerun);
  ASSERT_TRUE(next->job.checkpoint.has_value());
  EXPECT_DOUBLE_EQ(next->job.checkpoint->sim_time, 0.25);
  ASSERT_TRUE(next->job.checkpoint_from.has_value());
  EXPECT_EQ(next->job.checkpoint_from->sweep_id, first);
  EXPECT_TRUE(s.list_attempts(next->job.id).at(0).resumed);
  // Its success keeps its own link; the first job's checkpoint is untouched.
  complete_as_worker(s, dir_, *next, kT0 + 9);
  EXPECT_EQ(all_jobs(s, rerun).at(0).checkpoint->path, "checkpoints/" + std::to_string(rerun) + "/0-linked.h5");
  EXPECT_EQ(all_jobs(s, first).at(0).checkpoint->path, "checkpoints/1/0-a.h5");
}

// While a job runs, a queued job with its hash is passed over; when the
// running one succeeds, the waiting one takes its result without an attempt.
TEST_F(StoreTest, AQueuedTwinOfARunningJobWaitsAndTakesItsResult) {
  Store s = open();
  const int64_t first = submit(s, sweep_toml("[0.1]"));
  const int64_t second = submit(s, sweep_toml("[0.1]"), kT0 + 1);
  const auto running = s.lease_job(kWorkerA, kT0 + 2, kLeaseMs);
  ASSERT_TRUE(running.has_value());
  EXPECT_EQ(running->job.sweep_id, first);
  const auto twin = s.lease_job(kWorkerB, kT0 + 2, kLeaseMs);
  EXPECT_FALSE(twin.has_value()) << "the twin of a running job was leased: sweep " << twin->job.sweep_id;
  const JobRecord waiting = all_jobs(s, second).at(0);
  EXPECT_EQ(waiting.state, JobState::Queued);
  EXPECT_EQ(waiting.attempts, 0);

  complete_as_worker(s, dir_, *running, kT0 + 3);
  const JobRecord w = all_jobs(s, second).at(0);
  EXPECT_EQ(w.state, JobState::Succeeded);
  ASSERT_TRUE(w.reused_from.has_value());
  EXPECT_EQ(*w.reused_from, (JobRef{running->job.id, first, 0}));
  EXPECT_EQ(w.result_path, s.get_job(running->job.id).result_path);
  EXPECT_EQ(w.attempts, 0);
  EXPECT_TRUE(s.list_attempts(w.id).empty());
  EXPECT_FALSE(s.lease_job(kWorkerB, kT0 + 4, kLeaseMs).has_value());
}

// Jobs of other hashes are leased while a twin waits, in the usual order.
TEST_F(StoreTest, AJobOfAnotherHashIsLeasedWhileATwinWaits) {
  Store s = open();
  const int64_t first = submit(s, sweep_toml("[0.1]"));
  const int64_t second = submit(s, sweep_toml("[0.1, 0.2, 0.3]"), kT0 + 1);
  const auto running = s.lease_job(kWorkerA, kT0 + 2, kLeaseMs);
  ASSERT_EQ(running->job.sweep_id, first);
  std::vector<std::pair<int64_t, int64_t>> order;  // (sweep, index)
  while (const auto l = s.lease_job(kWorkerB, kT0 + 3, kLeaseMs)) order.emplace_back(l->job.sweep_id, l->job.index);
  EXPECT_EQ(order, (std::vector<std::pair<int64_t, int64_t>>{{second, 1}, {second, 2}}));
  EXPECT_EQ(all_jobs(s, second).at(0).state, JobState::Queued);
  complete_as_worker(s, dir_, *running, kT0 + 4);
  EXPECT_EQ(all_jobs(s, second).at(0).state, JobState::Succeeded);
}

// A failure of the running job, retryable or final, or a cancellation, lets
// the waiting twin run, from the failed job's checkpoint.
TEST_F(StoreTest, ATwinWaitsUntilTheRunningJobFailsOrIsCancelled) {
  Store s = open();
  const int64_t first = submit(s, sweep_toml("[0.1, 0.2, 0.3]"));
  std::vector<Lease> running;
  for (int k = 0; k < 3; ++k) running.push_back(*s.lease_job(kWorkerA, kT0, kLeaseMs));
  const int64_t second = submit(s, sweep_toml("[0.1, 0.2, 0.3]", 5), kT0 + 1);  // leased first, once free
  EXPECT_FALSE(s.lease_job(kWorkerB, kT0 + 2, kLeaseMs).has_value()) << "a twin of a running job was leased";
  s.record_checkpoint(running[0].lease_id, {"checkpoints/1/0-a.h5", 100, "aa", 0.25, 0}, kT0 + 2);
  const CheckpointLinker link = [](const JobRecord& job, const CheckpointRecord&) -> std::optional<std::string> {
    return "checkpoints/" + std::to_string(job.sweep_id) + "/" + std::to_string(job.index) + "-linked.h5";
  };

  // Retryable: the first job is queued again, and now waits for its twin.
  EXPECT_EQ(s.fail_job(running[0].lease_id, "worker lost", true, kT0 + 3).state, JobState::Queued);
  auto l = s.lease_job(kWorkerB, kT0 + 4, kLeaseMs, link);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(l->job.sweep_id, second);
  EXPECT_EQ(l->job.index, 0);
  ASSERT_TRUE(l->job.checkpoint.has_value());  // the failed job's, as a file of its own
  EXPECT_DOUBLE_EQ(l->job.checkpoint->sim_time, 0.25);
  EXPECT_EQ(l->job.checkpoint_from->sweep_id, first);
  EXPECT_FALSE(s.lease_job(kWorkerA, kT0 + 4, kLeaseMs).has_value()) << "the requeued job ran beside its twin";

  // Final: the twin is leasable at once.
  EXPECT_EQ(s.fail_job(running[1].lease_id, "bad scene", false, kT0 + 5).state, JobState::Failed);
  l = s.lease_job(kWorkerB, kT0 + 6, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(l->job.sweep_id, second);
  EXPECT_EQ(l->job.index, 1);

  // Cancelled: a cancel requested is enough, the twin need not wait for the worker.
  s.cancel_job(running[2].job.id, kT0 + 7);
  l = s.lease_job(kWorkerB, kT0 + 8, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(l->job.sweep_id, second);
  EXPECT_EQ(l->job.index, 2);
  s.release_job(running[2].lease_id, kT0 + 9);
  EXPECT_EQ(s.get_job(running[2].job.id).state, JobState::Cancelled);
}

// A twin never waits beyond the running job's lease: once it has expired the
// twin is leased, before and after expire_leases() has requeued the job. A
// heartbeat that extends the lease keeps it waiting.
TEST_F(StoreTest, ATwinIsLeasedOnceTheRunningJobsLeaseExpires) {
  Store s = open();
  const int64_t first = submit(s, sweep_toml("[0.1, 0.2]"));
  const auto a = s.lease_job(kWorkerA, kT0, kLeaseMs);
  const auto b = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(a && b);
  const int64_t second = submit(s, sweep_toml("[0.1, 0.2]", 5), kT0 + 1);
  EXPECT_FALSE(s.lease_job(kWorkerB, kT0 + kLeaseMs - 1, kLeaseMs).has_value());
  s.heartbeat(b->lease_id, Progress{}, kT0 + kLeaseMs - 1, kLeaseMs);  // b's lease runs on

  // a's lease has expired, the reaper has not run yet.
  auto l = s.lease_job(kWorkerB, kT0 + kLeaseMs, kLeaseMs);
  ASSERT_TRUE(l.has_value()) << "a twin waited for an expired lease";
  EXPECT_EQ(l->job.sweep_id, second);
  EXPECT_EQ(l->job.index, 0);
  EXPECT_FALSE(s.lease_job(kWorkerB, kT0 + kLeaseMs, kLeaseMs).has_value()) << "b's twin was leased";

  // b's lease expires too and the reaper requeues a and b: b's twin is
  // leased; a, requeued, now waits for its own twin (leased above).
  const int64_t later = kT0 + 2 * kLeaseMs - 1;
  EXPECT_EQ(s.expire_leases(later), 2);
  EXPECT_EQ(s.get_job(b->job.id).state, JobState::Queued);
  l = s.lease_job(kWorkerB, later, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(l->job.sweep_id, second);
  EXPECT_EQ(l->job.index, 1);
  EXPECT_FALSE(s.lease_job(kWorkerB, later, kLeaseMs).has_value()) << "a requeued job ran beside its twin";
  EXPECT_EQ(all_jobs(s, first).at(0).state, JobState::Queued);
}

// Jobs of a sweep without reuse run beside their twins, and do not hold
// back jobs of reuse sweeps; a job of a reuse sweep waits only for a job of
// a reuse sweep.
TEST_F(StoreTest, TwinsWithoutReuseRunSideBySide) {
  Store s = open();
  submit(s, sweep_toml("[0.1]"));
  const auto running = s.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(running.has_value());
  const int64_t waiting = submit(s, sweep_toml("[0.1]"), kT0 + 1);
  const int64_t flagged = submit_sweep_file(s, "", sweep_toml("[0.1]"), "s.toml", 100, kT0 + 1, INT64_MAX, true).sweep_id;
  const int64_t off = submit(s, "reuse = false\n" + sweep_toml("[0.1]"), kT0 + 1);
  std::vector<int64_t> order;
  while (const auto l = s.lease_job(kWorkerB, kT0 + 2, kLeaseMs)) order.push_back(l->job.sweep_id);
  EXPECT_EQ(order, (std::vector<int64_t>{flagged, off})) << "sweep " << waiting << " waits, the others run";
  EXPECT_EQ(all_jobs(s, waiting).at(0).state, JobState::Queued);

  // With only jobs without reuse running, a reuse twin is leased.
  s.fail_job(running->lease_id, "x", false, kT0 + 3);
  const auto l = s.lease_job(kWorkerB, kT0 + 4, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(l->job.sweep_id, waiting);
}

TEST_F(StoreTest, ARequestIdSeenWithTheOtherReuseSettingIsRefused) {
  Store s = open();
  const SubmitResult first = submit_sweep_file(s, "req-1", sweep_toml(), "s.toml", 100, kT0);
  EXPECT_TRUE(submit_sweep_file(s, "req-1", sweep_toml(), "s.toml", 100, kT0, INT64_MAX, false).existing);
  try {
    submit_sweep_file(s, "req-1", sweep_toml(), "s.toml", 100, kT0, INT64_MAX, true);
    ADD_FAILURE() << "no_reuse under a request id used with reuse was accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("with reuse on; this request has no_reuse"), std::string::npos) << e.what();
  }
  submit_sweep_file(s, "req-2", sweep_toml(), "s.toml", 100, kT0, INT64_MAX, true);
  EXPECT_TRUE(submit_sweep_file(s, "req-2", sweep_toml(), "s.toml", 100, kT0, INT64_MAX, true).existing);
  EXPECT_THROW(submit_sweep_file(s, "req-2", sweep_toml(), "s.toml", 100, kT0), InvalidArgument);
  // A file that says reuse = false: the flag changes nothing, so it is the same request.
  const std::string off = "reuse = false\n" + sweep_toml();
  submit_sweep_file(s, "req-3", off, "s.toml", 100, kT0);
  EXPECT_TRUE(submit_sweep_file(s, "req-3", off, "s.toml", 100, kT0, INT64_MAX, true).existing);
  EXPECT_EQ(s.list_sweeps(0, "").items.size(), 3u);
  EXPECT_EQ(first.sweep_id, 1);
}

// The plan is made outside the store's lock, also when a request id seen
// before with no_reuse needs the file's reuse setting: a plan may read the
// store (the server resolves a start_from there), and must not deadlock.
TEST_F(StoreTest, APlanMayReadTheStoreForARequestIdSeenWithTheOtherReuseSetting) {
  Store s = open();
  submit_sweep_file(s, "req-1", sweep_toml(), "s.toml", 100, kT0, INT64_MAX, true);
  int plans = 0;
  const auto plan_of = [&](const std::string& toml) {
    return [&, toml] {
      ++plans;
      EXPECT_EQ(s.get_sweep(1).id, 1);  // reads the store
      return plan_sweep(toml, "s.toml", 100);
    };
  };
  EXPECT_THROW(s.submit_sweep("req-1", sweep_toml(), "s.toml", plan_of(sweep_toml()), kT0), InvalidArgument);
  EXPECT_EQ(plans, 1);
  const std::string off = "reuse = false\n" + sweep_toml();
  submit_sweep_file(s, "req-2", off, "s.toml", 100, kT0, INT64_MAX, true);
  EXPECT_TRUE(s.submit_sweep("req-2", off, "s.toml", plan_of(off), kT0).existing);
  EXPECT_EQ(plans, 2);
  EXPECT_EQ(s.list_sweeps(0, "").items.size(), 2u);
}

// start_from (issue 24) as the store sees it: a plan with a start, its jobs'
// hashes already branched. Each job records start_from and gets its own
// checkpoint from the linker (checkpoint_from the start's job); a link
// that fails stores nothing.
TEST_F(StoreTest, APlanWithAStartGivesEachJobItsOwnLinkOfTheCheckpoint) {
  Store s = open();
  const int64_t base = submit(s, sweep_toml("[0.1]"));
  const int64_t base_job = all_jobs(s, base).at(0).id;
  BranchStart start;
  start.from_job_id = base_job;
  start.checkpoint = {"checkpoints/start-from-x.h5.tmp", 100, "aa", 0.25, 0};
  start.run_hash = all_jobs(s, base).at(0).scene_hash;
  start.time_s = 0.25;
  const std::string toml = "start_from = \"sweeps/1/jobs/0\"\n" + sweep_toml("[0.1, 0.2]");
  const StartResolver resolve = [&](const SweepSpec& spec, const std::vector<SweepJob>& jobs) {
    EXPECT_EQ(spec.start_from, "sweeps/1/jobs/0");
    EXPECT_EQ(jobs.size(), 2u);
    return start;
  };
  const NewSweep plan = plan_sweep(toml, "b.toml", 100, INT64_MAX, resolve);
  ASSERT_TRUE(plan.start.has_value());
  ASSERT_EQ(plan.jobs.size(), 2u);
  for (const NewJob& j : plan.jobs) {
    EXPECT_EQ(j.scene_hash, branched_scene_hash(j.scene_toml, BranchPoint{start.run_hash, start.time_s}));
    EXPECT_NE(j.scene_hash, start.run_hash);
  }
  std::vector<std::pair<int64_t, std::string>> calls;
  const CheckpointLinker link = [&](const JobRecord& job, const CheckpointRecord& from) -> std::optional<std::string> {
    calls.emplace_back(job.index, from.path);
    return "checkpoints/" + std::to_string(job.sweep_id) + "/" + std::to_string(job.index) + "-own.h5";
  };
  const CheckpointLinker broken = [&](const JobRecord&, const CheckpointRecord&) -> std::optional<std::string> {
    return std::nullopt;
  };
  EXPECT_THROW(s.submit_sweep("", toml, "b.toml", [&] { return plan; }, kT0 + 1, false, broken), StoreError);
  EXPECT_EQ(s.list_sweeps(0, "").items.size(), 1u);

  const int64_t branch = s.submit_sweep("", toml, "b.toml", [&] { return plan; }, kT0 + 2, false, link).sweep_id;
  ASSERT_EQ(calls.size(), 2u);
  const auto jobs = all_jobs(s, branch);
  ASSERT_EQ(jobs.size(), 2u);
  for (const JobRecord& j : jobs) {
    EXPECT_EQ(calls.at(j.index).second, "checkpoints/start-from-x.h5.tmp");
    EXPECT_EQ(j.scene_hash, plan.jobs.at(j.index).scene_hash);
    ASSERT_TRUE(j.start_from.has_value());
    EXPECT_EQ(*j.start_from, (JobRef{base_job, base, 0}));
    ASSERT_TRUE(j.checkpoint.has_value());
    EXPECT_EQ(j.checkpoint->path, "checkpoints/" + std::to_string(branch) + "/" + std::to_string(j.index) + "-own.h5");
    EXPECT_EQ(j.checkpoint->sha256, "aa");
    EXPECT_DOUBLE_EQ(j.checkpoint->sim_time, 0.25);
    ASSERT_TRUE(j.checkpoint_from.has_value());
    EXPECT_EQ(j.checkpoint_from->job_id, base_job);
  }
  // The base job's own record is untouched; without a resolver a start_from is refused.
  EXPECT_FALSE(all_jobs(s, base).at(0).checkpoint.has_value());
  EXPECT_FALSE(all_jobs(s, base).at(0).start_from.has_value());
  EXPECT_THROW(plan_sweep(toml, "b.toml", 100), SweepError);
  // The job limit is checked before the start_from is resolved.
  bool resolved = false;
  EXPECT_THROW(plan_sweep(toml, "b.toml", 1, INT64_MAX,
                          [&](const SweepSpec&, const std::vector<SweepJob>&) {
                            resolved = true;
                            return start;
                          }),
               SweepTooLarge);
  EXPECT_FALSE(resolved);
}

// Results stored before schema version 4 get the hash their summary declares
// at the migration, and are reused.
TEST_F(StoreTest, ResultsOfAVersionThreeDatabaseAreReusedAfterTheMigration) {
  {
    Store s = open();
    submit(s, sweep_toml("[0.1]"));
    run_all(s, dir_, kT0);
  }
  const std::string path = (dir_ / "wetbed.sqlite").string();
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  for (const char* sql : {"DROP INDEX jobs_scene_hash", "ALTER TABLE sweeps DROP COLUMN reuse",
                          "ALTER TABLE jobs DROP COLUMN result_scene_hash", "ALTER TABLE jobs DROP COLUMN reused_from",
                          "ALTER TABLE jobs DROP COLUMN checkpoint_from", "ALTER TABLE jobs DROP COLUMN start_from",
                          "ALTER TABLE attempts DROP COLUMN log_tail", "PRAGMA user_version = 3"})
    ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, nullptr), SQLITE_OK) << sql << ": " << sqlite3_errmsg(db);
  sqlite3_close(db);
  Store s = open();
  EXPECT_EQ(s.schema_version(), kSchemaVersion);
  const JobRecord j = all_jobs(s, submit(s, sweep_toml("[0.1]"), kT0 + 10)).at(0);
  EXPECT_EQ(j.state, JobState::Succeeded);
  ASSERT_TRUE(j.reused_from.has_value());
  EXPECT_EQ(j.reused_from->sweep_id, 1);
}

// ---- durability ----------------------------------------------------------------------

TEST_F(StoreTest, ReopeningTheStoreKeepsEverything) {
  int64_t sweep = 0;
  std::string running_lease;
  std::vector<JobRecord> before;
  {
    Store s = open();
    sweep = submit_sweep_file(s, "req-1", sweep_toml("[0.1, 0.2, 0.3]"), "s.toml", 100, kT0).sweep_id;
    const auto a = s.lease_job(kWorkerA, kT0, kLeaseMs);
    const auto b = s.lease_job(kWorkerA, kT0, kLeaseMs);
    const auto c = s.lease_job(kWorkerB, kT0, kLeaseMs);
    ASSERT_TRUE(a && b && c);
    s.heartbeat(a->lease_id, {0.5, 1.0, 0.5, 0.2, 0.01}, kT0 + 10, kLeaseMs);
    s.complete_job(a->lease_id, "a.h5", 10, "sha-a", R"({"x":1})", kT0 + 20);
    s.fail_job(b->lease_id, "bad", false, kT0 + 30);
    s.heartbeat(c->lease_id, {0.25, 1.0, 0.25, std::nullopt, std::nullopt}, kT0 + 40, kLeaseMs);
    running_lease = c->lease_id;
    before = all_jobs(s, sweep);
  }  // closed
  Store s = open();
  EXPECT_EQ(s.schema_version(), kSchemaVersion);
  const SweepRecord sw = s.get_sweep(sweep);
  EXPECT_EQ(sw.request_id, "req-1");
  EXPECT_EQ(sw.counts, (StateCounts{0, 1, 1, 1, 0}));
  const auto after = all_jobs(s, sweep);
  ASSERT_EQ(after.size(), before.size());
  for (size_t i = 0; i < after.size(); ++i) {
    EXPECT_EQ(after[i].state, before[i].state);
    EXPECT_EQ(after[i].attempts, before[i].attempts);
    EXPECT_EQ(after[i].lease_id, before[i].lease_id);
    EXPECT_EQ(after[i].lease_expires_at_ms, before[i].lease_expires_at_ms);
    EXPECT_EQ(after[i].result_path, before[i].result_path);
    EXPECT_EQ(after[i].result_sha256, before[i].result_sha256);
    EXPECT_EQ(after[i].summary_json, before[i].summary_json);
    EXPECT_EQ(after[i].failure_reason, before[i].failure_reason);
    EXPECT_EQ(after[i].scene_toml, before[i].scene_toml);
    EXPECT_EQ(after[i].progress.has_value(), before[i].progress.has_value());
    EXPECT_EQ(s.list_attempts(after[i].id).size(), 1u);
  }
  EXPECT_EQ(after[0].result_sha256, "sha-a");
  EXPECT_EQ(after[1].failure_reason, "bad");
  EXPECT_EQ(after[2].progress->sim_time, 0.25);
  // The idempotency record and the running lease survive too.
  EXPECT_TRUE(submit_sweep_file(s, "req-1", sweep_toml("[0.1, 0.2, 0.3]"), "s.toml", 100, kT0).existing);
  EXPECT_FALSE(s.heartbeat(running_lease, {}, kT0 + 50, kLeaseMs).cancelled);
  EXPECT_EQ(s.complete_job(running_lease, "c.h5", 3, "sha-c", "{}", kT0 + 60).state, JobState::Succeeded);
}

TEST_F(StoreTest, AKilledProcessLosesNothingItAcknowledged) {
  { Store s = open(); }  // create it here, so the child only writes
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    // Every call below has returned (been acknowledged) before the kill.
    try {
      Store s = Store::open(dir_);
      submit_sweep_file(s, "req-k", sweep_toml("[0.1, 0.2]"), "s.toml", 100, kT0);
      const auto l = s.lease_job(kWorkerA, kT0, kLeaseMs);
      if (l) s.complete_job(l->lease_id, "k.h5", 5, "sha-k", "{}", kT0 + 1);
    } catch (...) {
      ::_exit(3);
    }
    // Reopened so that a connection is open at the kill (no clean close).
    Store* open_at_kill = new Store(Store::open(dir_));
    open_at_kill->lease_job(kWorkerB, kT0 + 2, kLeaseMs);
    ::kill(::getpid(), SIGKILL);
    ::_exit(4);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "child status " << status;
  Store s = open();
  const auto sweeps = s.list_sweeps(0, "").items;
  ASSERT_EQ(sweeps.size(), 1u);
  EXPECT_EQ(sweeps[0].request_id, "req-k");
  EXPECT_EQ(sweeps[0].counts, (StateCounts{0, 1, 1, 0, 0}));
  const auto jobs = all_jobs(s, sweeps[0].id);
  EXPECT_EQ(jobs.at(0).result_sha256, "sha-k");
  EXPECT_EQ(jobs.at(1).worker, "worker-b");
}

TEST_F(StoreTest, TheSchemaIsVersionedAndTheDatabaseInWalMode) {
  { Store s = open(); EXPECT_EQ(s.schema_version(), kSchemaVersion); }
  const std::string path = (dir_ / "wetbed.sqlite").string();
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  const auto one = [&](const char* sql) {
    sqlite3_stmt* st = nullptr;
    EXPECT_EQ(sqlite3_prepare_v2(db, sql, -1, &st, nullptr), SQLITE_OK) << sql;
    std::string v;
    if (sqlite3_step(st) == SQLITE_ROW) v = reinterpret_cast<const char*>(sqlite3_column_text(st, 0));
    sqlite3_finalize(st);
    return v;
  };
  EXPECT_EQ(one("PRAGMA user_version"), std::to_string(kSchemaVersion));
  EXPECT_EQ(one("PRAGMA journal_mode"), "wal");  // WAL is a property of the file
  EXPECT_EQ(one("SELECT group_concat(name, ',') FROM (SELECT name FROM sqlite_master WHERE type = 'table' "
                "AND name NOT LIKE 'sqlite_%' ORDER BY name)"),
            "attempts,jobs,sweeps");
  // A database from a newer server is refused, not migrated down or misread.
  ASSERT_EQ(sqlite3_exec(db, "PRAGMA user_version = 99", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
  try {
    open();
    ADD_FAILURE() << "a newer schema was accepted";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("schema version 99 is newer"), std::string::npos) << e.what();
  }
}

// A version-1 database (before checkpoints) is migrated in place: its sweeps
// and jobs stay, and get the new columns' defaults.
TEST_F(StoreTest, AVersionOneDatabaseIsMigratedKeepingItsJobs) {
  int64_t job_id = 0;
  {
    Store s = open();
    submit(s, sweep_toml("[0.1, 0.2]"));
    const auto l = s.lease_job(kWorkerA, kT0, kLeaseMs);
    ASSERT_TRUE(l.has_value());
    job_id = l->job.id;
  }
  // Take the file back to version 1: drop what migrations 2 to 6 added.
  const std::string path = (dir_ / "wetbed.sqlite").string();
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  for (const char* sql :
       {"ALTER TABLE sweeps DROP COLUMN checkpoint_every_s", "ALTER TABLE jobs DROP COLUMN checkpoint_size",
        "ALTER TABLE jobs DROP COLUMN checkpoint_sim_time", "ALTER TABLE jobs DROP COLUMN checkpoint_at",
        "ALTER TABLE attempts DROP COLUMN start_sim_time", "ALTER TABLE attempts DROP COLUMN resumed",
        "ALTER TABLE attempts DROP COLUMN checkpoints", "ALTER TABLE jobs DROP COLUMN estimate_particles",
        "ALTER TABLE jobs DROP COLUMN estimate_cells", "ALTER TABLE jobs DROP COLUMN estimate_bytes",
        "DROP INDEX jobs_scene_hash", "ALTER TABLE sweeps DROP COLUMN reuse",
        "ALTER TABLE jobs DROP COLUMN result_scene_hash", "ALTER TABLE jobs DROP COLUMN reused_from",
        "ALTER TABLE jobs DROP COLUMN checkpoint_from", "ALTER TABLE jobs DROP COLUMN start_from",
        "ALTER TABLE attempts DROP COLUMN log_tail", "PRAGMA user_version = 1"})
    ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, nullptr), SQLITE_OK) << sql << ": " << sqlite3_errmsg(db);
  sqlite3_close(db);
  Store s = open();
  EXPECT_EQ(s.schema_version(), kSchemaVersion);
  const JobRecord j = s.get_job(job_id);
  EXPECT_EQ(j.state, JobState::Leased);
  EXPECT_FALSE(j.checkpoint.has_value());
  EXPECT_DOUBLE_EQ(j.checkpoint_every_s, 600.0);
  const auto attempts = s.list_attempts(job_id);
  ASSERT_EQ(attempts.size(), 1u);
  EXPECT_FALSE(attempts[0].resumed);
  EXPECT_EQ(s.count_jobs(j.sweep_id).total(), 2);
  // Jobs stored before estimates get theirs at the open (issue 25).
  ASSERT_TRUE(j.estimate.has_value());
  const ResourceEstimate e = estimate_resources(parse_scene(j.scene_toml));
  EXPECT_EQ(*j.estimate, (JobEstimate{e.particles, e.cells, e.bytes}));
}

// ---- resource estimates (issue 25) ------------------------------------------------

// A fluidized sweep over phi: the jobs' estimates grow with phi.
std::string phi_sweep(const std::string& phis, int64_t priority = 0) {
  return "name = \"phi\"\npriority = " + std::to_string(priority) +
         "\n[scene]\npreset = \"fluidized\"\nNx = 6\nNy = 6\nNz = 6\nLx = 0.006\nLy = 0.006\nLz = 0.006\n"
         "[sweep]\nphi = " + phis + "\n";
}

TEST_F(StoreTest, EachJobIsStoredWithItsEstimate) {
  Store s = open();
  const int64_t sweep = submit(s, phi_sweep("[0.05, 0.3]"));
  const auto jobs = all_jobs(s, sweep);
  ASSERT_EQ(jobs.size(), 2u);
  for (const JobRecord& j : jobs) {
    ASSERT_TRUE(j.estimate.has_value());
    const ResourceEstimate e = estimate_resources(parse_scene(j.scene_toml));
    EXPECT_EQ(*j.estimate, (JobEstimate{e.particles, e.cells, e.bytes}));
    EXPECT_EQ(j.estimate->cells, 216);
  }
  EXPECT_GT(jobs[1].estimate->bytes, jobs[0].estimate->bytes);
  EXPECT_EQ(jobs[1].estimate->particles, particle_count_for(0.3, {0.006, 0.006, 0.006}, 1.45e-4));
}

TEST_F(StoreTest, AJobAboveTheMemoryLimitRefusesTheSweepNamingJobEstimateAndLimit) {
  Store s = open();
  const std::string toml = phi_sweep("[0.05, 0.3]");
  const auto jobs = expand_sweep(parse_sweep(toml));
  const int64_t limit = (jobs[0].estimate.bytes + jobs[1].estimate.bytes) / 2;  // the second does not fit
  try {
    submit_sweep_file(s, "", toml, "phi.toml", 10000, kT0, limit);
    FAIL() << "expected JobTooLarge";
  } catch (const JobTooLarge& e) {
    const std::string msg = e.what();
    for (const std::string& part : {std::string("phi.toml:"), std::string("job 1 (sweep point 1 (phi = 0.3))"),
                                   std::to_string(jobs[1].estimate.bytes) + " bytes",
                                   std::to_string(limit) + " bytes, wetbed-server --max-job-memory",
                                   std::string("particles, 216 cells, about ")})
      EXPECT_NE(msg.find(part), std::string::npos) << "'" << part << "' not in: " << msg;
  }
  EXPECT_TRUE(s.list_sweeps(0, "").items.empty());  // nothing stored
  // At the limit it fits.
  EXPECT_EQ(submit_sweep_file(s, "", toml, "phi.toml", 10000, kT0, jobs[1].estimate.bytes).job_count, 2);
}

TEST_F(StoreTest, AWorkerIsLeasedOnlyJobsThatFitItsMemory) {
  Store s = open();
  const int64_t sweep = submit(s, phi_sweep("[0.3, 0.05]", 5));  // the big job first in the queue
  const auto jobs = all_jobs(s, sweep);
  const int64_t big = jobs[0].estimate->bytes, small = jobs[1].estimate->bytes;
  ASSERT_GT(big, small);
  WorkerInfo tiny = kWorkerA, medium = kWorkerA, any = kWorkerB;
  tiny.max_memory_bytes = small - 1;
  medium.max_memory_bytes = small;
  // Too small for both: nothing leased, and no attempt recorded.
  EXPECT_FALSE(s.lease_job(tiny, kT0, kLeaseMs).has_value());
  EXPECT_TRUE(s.list_attempts(jobs[0].id).empty());
  // Big enough for the second only: it is passed over for the first.
  const auto l1 = s.lease_job(medium, kT0, kLeaseMs);
  ASSERT_TRUE(l1.has_value());
  EXPECT_EQ(l1->job.index, 1);
  EXPECT_EQ(s.get_job(jobs[0].id).state, JobState::Queued);
  EXPECT_EQ(s.get_job(jobs[0].id).attempts, 0);
  EXPECT_FALSE(s.lease_job(medium, kT0, kLeaseMs).has_value());
  // A worker without a limit takes it.
  const auto l2 = s.lease_job(any, kT0, kLeaseMs);
  ASSERT_TRUE(l2.has_value());
  EXPECT_EQ(l2->job.index, 0);
}

TEST_F(StoreTest, ASecondConnectionReadsWhileAnotherWrites) {
  Store a = open();
  const int64_t sweep = submit(a, sweep_toml());
  Store b = open();
  EXPECT_EQ(b.get_sweep(sweep).counts.queued, 3);
  const auto l = a.lease_job(kWorkerA, kT0, kLeaseMs);
  ASSERT_TRUE(l.has_value());
  EXPECT_EQ(b.get_job(l->job.id).state, JobState::Leased);  // committed writes are seen
  // A write transaction held open elsewhere: readers go on (WAL) and see the last commit.
  sqlite3* raw = nullptr;
  ASSERT_EQ(sqlite3_open(a.database_path().c_str(), &raw), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(raw, "BEGIN IMMEDIATE; UPDATE sweeps SET name = 'changed';", nullptr, nullptr, nullptr),
            SQLITE_OK);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(b.get_sweep(sweep).name, "t");
  EXPECT_EQ(a.list_jobs(sweep, JobState::Queued, 0, "").items.size(), 2u);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(1));  // did not wait for the lock
  ASSERT_EQ(sqlite3_exec(raw, "ROLLBACK", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(raw);
  EXPECT_EQ(b.get_sweep(sweep).name, "t");
}

TEST_F(StoreTest, AWriterWaitsForAnotherConnectionsTransaction) {
  Store s = open();
  submit(s, sweep_toml("[0.1]"));
  sqlite3* raw = nullptr;
  ASSERT_EQ(sqlite3_open(s.database_path().c_str(), &raw), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(raw, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK);
  std::thread holder([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    sqlite3_exec(raw, "COMMIT", nullptr, nullptr, nullptr);
  });
  const auto t0 = std::chrono::steady_clock::now();
  std::optional<Lease> l;
  EXPECT_NO_THROW(l = s.lease_job(kWorkerA, kT0, kLeaseMs));  // waits (busy timeout), then succeeds
  const auto waited = std::chrono::steady_clock::now() - t0;
  holder.join();
  sqlite3_close(raw);
  EXPECT_TRUE(l.has_value());
  EXPECT_GE(waited, std::chrono::milliseconds(200));
}

TEST_F(StoreTest, TwoThreadsWithTheirOwnConnectionsNeverLeaseTheSameJob) {
  constexpr int kJobs = 60;
  int64_t sweep = 0;
  {
    Store s = open();
    sweep = submit(s, sweep_toml("{ linspace = [0.1, 0.5, " + std::to_string(kJobs) + "] }"));
  }
  std::vector<int64_t> got[2];
  std::atomic<int> errors{0};
  std::atomic<bool> go{false};
  const auto lease_all = [&](int t) {
    try {
      Store s = Store::open(dir_);
      const WorkerInfo w{"w" + std::to_string(t), "h", "", std::nullopt, std::nullopt};
      while (!go) std::this_thread::yield();
      while (auto l = s.lease_job(w, kT0, kLeaseMs)) got[t].push_back(l->job.id);
    } catch (const std::exception& e) {
      ++errors;
      ADD_FAILURE() << "thread " << t << ": " << e.what();
    }
  };
  std::thread t0(lease_all, 0), t1(lease_all, 1);
  go = true;
  t0.join();
  t1.join();
  EXPECT_EQ(errors, 0);
  std::set<int64_t> all(got[0].begin(), got[0].end());
  all.insert(got[1].begin(), got[1].end());
  EXPECT_EQ(all.size(), got[0].size() + got[1].size()) << "a job was leased twice";
  EXPECT_EQ(all.size(), static_cast<size_t>(kJobs));
  Store s = open();
  EXPECT_EQ(s.count_jobs(sweep).leased, kJobs);
  for (const auto& j : all_jobs(s, sweep)) EXPECT_EQ(s.list_attempts(j.id).size(), 1u);
}

TEST(StoreLeaseId, IsRandomHex) {
  std::set<std::string> ids;
  for (int i = 0; i < 100; ++i) {
    const std::string id = new_lease_id();
    EXPECT_EQ(id.size(), 32u);
    EXPECT_EQ(id.find_first_not_of("0123456789abcdef"), std::string::npos) << id;
    ids.insert(id);
  }
  EXPECT_EQ(ids.size(), 100u);
}
