#pragma once
// The gRPC services of wetbed-server (proto/wetbed/v1/wetbed.proto) over the
// job store (server/store.hpp) and the result files in the data folder.
//
// Every RPC starts with the bearer-token check (tokens.hpp): a missing or
// unknown token is UNAUTHENTICATED, the other role's token PERMISSION_DENIED.
// Store and sweep errors map to status codes as follows:
//   SweepTooLarge -> RESOURCE_EXHAUSTED, SweepError -> INVALID_ARGUMENT (the
//   parser's message: file, line, key, range), NotFound -> NOT_FOUND,
//   StaleLease and WrongState -> FAILED_PRECONDITION, InvalidArgument ->
//   INVALID_ARGUMENT, a busy database -> UNAVAILABLE, anything else INTERNAL.
//
// Result files: an upload goes to results/<sweep>/<job>.lease-<lease>.h5
// (written under a temporary name, fsynced, renamed, the folder fsynced), so
// an upload under a stale lease can never touch another attempt's file.
// CompleteJob renames the current lease's upload to results/<sweep>/<job>.h5
// and records it in the store; lease checks, that rename, the store's commit
// and lease expiry run under one mutex, so a job's result is committed once.
#include <grpcpp/grpcpp.h>

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <map>
#include <mutex>
#include <string>

#include "store.hpp"
#include "wetbed/v1/wetbed.grpc.pb.h"

namespace wetbed::server {

namespace pb = ::wetbed::v1;

struct Config {
  std::filesystem::path data_dir;
  std::string client_token, worker_token;
  int64_t lease_ms = 60'000;
  int64_t max_jobs_per_sweep = 10'000;
  int64_t max_upload_bytes = int64_t(64) << 30;  // 64 GiB
  // A job whose estimated memory (estimate_resources) is above this is
  // refused at submission (RESOURCE_EXHAUSTED, JobTooLarge).
  int64_t max_job_memory_bytes = INT64_MAX;
  int64_t max_sweep_toml_bytes = int64_t(1) << 20;
  int max_wait_seconds = 30;  // LeaseJob's long poll is capped here
  int64_t poll_ms = 200;      // LeaseJob polls the store this often
};

int64_t now_ms();

// State shared by the services and the server's lease reaper.
class Core {
 public:
  Core(Config config, Store store);

  const Config& config() const { return config_; }
  Store& store() { return store_; }
  // Held while a lease is checked and ended (complete, fail, release) and
  // while leases expire.
  std::mutex& lease_mutex() { return lease_mu_; }

  // Expires leases (under the lease mutex); how many expired.
  int64_t expire_leases();
  // The same with lease_mutex() held by the caller. The uploads of the
  // expired leases are deleted: a stale lease's result is never used.
  int64_t expire_leases_locked(int64_t now_ms);

  // Shutting down: long polls return, new calls are answered UNAVAILABLE.
  void stop() { stopping_ = true; }
  bool stopping() const { return stopping_; }
  // RPCs of our services running now (counted by the services' call wrapper).
  int in_flight() const { return in_flight_; }
  struct CallCounter {
    explicit CallCounter(Core& c) : core(c) { ++core.in_flight_; }
    ~CallCounter() { --core.in_flight_; }
    CallCounter(const CallCounter&) = delete;
    CallCounter& operator=(const CallCounter&) = delete;
    Core& core;
  };

  // The size and SHA-256 of the upload of `lease_id`, recorded when it was
  // stored (false if unknown, e.g. after a restart: the file is then hashed).
  struct Upload {
    int64_t sweep_id = 0, index = 0, size = 0;
    std::string sha256;
  };
  void record_upload(const std::string& lease_id, const Upload& u);
  bool find_upload(const std::string& lease_id, Upload& out);
  void forget_uploads(int64_t sweep_id, int64_t index);
  void forget_upload(const std::string& lease_id);

  // Builds the answer to a LeaseJob that has leased `lease_id` (committed).
  // If that fails, the lease goes back at once (the attempt "released", not
  // counted) and the error is rethrown: a worker that never heard of its
  // lease would otherwise leave the job leased until the lease expired, and
  // the expiry would count as an attempt.
  template <class Answer>
  void answer_lease_or_release(const std::string& lease_id, Answer&& answer) {
    try {
      answer();
    } catch (const std::exception& e) {
      release_unsent_lease(lease_id, e.what());
      throw;
    } catch (...) {
      release_unsent_lease(lease_id, "unknown error");
      throw;
    }
  }
  void release_unsent_lease(const std::string& lease_id, const std::string& why);

 private:
  void remove_stale_staged_uploads();

  Config config_;
  Store store_;
  std::mutex lease_mu_;
  std::atomic<bool> stopping_{false};
  std::atomic<int> in_flight_{0};
  std::mutex uploads_mu_;
  std::map<std::string, Upload> uploads_;
};

class SweepServiceImpl final : public pb::SweepService::Service {
 public:
  explicit SweepServiceImpl(Core& core) : core_(core) {}

  grpc::Status SubmitSweep(grpc::ServerContext*, const pb::SubmitSweepRequest*, pb::SubmitSweepResponse*) override;
  grpc::Status GetSweep(grpc::ServerContext*, const pb::GetSweepRequest*, pb::Sweep*) override;
  grpc::Status ListSweeps(grpc::ServerContext*, const pb::ListSweepsRequest*, pb::ListSweepsResponse*) override;
  grpc::Status ListJobs(grpc::ServerContext*, const pb::ListJobsRequest*, pb::ListJobsResponse*) override;
  grpc::Status GetJob(grpc::ServerContext*, const pb::GetJobRequest*, pb::Job*) override;
  grpc::Status CancelSweep(grpc::ServerContext*, const pb::CancelSweepRequest*, pb::Sweep*) override;
  grpc::Status CancelJob(grpc::ServerContext*, const pb::CancelJobRequest*, pb::Job*) override;
  grpc::Status RetryJob(grpc::ServerContext*, const pb::RetryJobRequest*, pb::Job*) override;
  grpc::Status DownloadResult(grpc::ServerContext*, const pb::DownloadResultRequest*,
                              grpc::ServerWriter<pb::DownloadResultResponse>*) override;
  grpc::Status DownloadJobCheckpoint(grpc::ServerContext*, const pb::DownloadJobCheckpointRequest*,
                                     grpc::ServerWriter<pb::DownloadCheckpointResponse>*) override;

 private:
  Core& core_;
};

class WorkerServiceImpl final : public pb::WorkerService::Service {
 public:
  explicit WorkerServiceImpl(Core& core) : core_(core) {}

  grpc::Status LeaseJob(grpc::ServerContext*, const pb::LeaseJobRequest*, pb::LeaseJobResponse*) override;
  grpc::Status Heartbeat(grpc::ServerContext*, const pb::HeartbeatRequest*, pb::HeartbeatResponse*) override;
  grpc::Status UploadResult(grpc::ServerContext*, grpc::ServerReader<pb::UploadResultRequest>*,
                            pb::UploadResultResponse*) override;
  grpc::Status UploadCheckpoint(grpc::ServerContext*, grpc::ServerReader<pb::UploadCheckpointRequest>*,
                                pb::UploadCheckpointResponse*) override;
  grpc::Status DownloadCheckpoint(grpc::ServerContext*, const pb::DownloadCheckpointRequest*,
                                  grpc::ServerWriter<pb::DownloadCheckpointResponse>*) override;
  grpc::Status CompleteJob(grpc::ServerContext*, const pb::CompleteJobRequest*, pb::Job*) override;
  grpc::Status FailJob(grpc::ServerContext*, const pb::FailJobRequest*, pb::Job*) override;
  grpc::Status ReleaseJob(grpc::ServerContext*, const pb::ReleaseJobRequest*, pb::Job*) override;

 private:
  Core& core_;
};

}  // namespace wetbed::server
