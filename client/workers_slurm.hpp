#pragma once
// `wetbed workers slurm`: workers as one Slurm job array (workers_slurm.cpp).
#include <string>
#include <vector>

namespace wetbed::client {

// What the batch script is made of (checked by the option parser; count 0
// means not given, which the parser refuses).
struct SlurmOptionsView {
  std::string server, partition, time, job_name = "wetbed-worker", output = "wetbed-worker-%A_%a.log";
  std::string worker_bin, tls_ca;
  std::string mem_per_worker;  // "" or a size like 16G: Slurm --mem and the worker's --max-memory
  long count = 0, cpus = 1, signal_seconds = 120, idle_exit = 300;
};

// The sbatch script of one worker array; it holds no token.
std::string slurm_batch_script(const SlurmOptionsView& options);

// `wetbed workers ARGS...`; returns the exit code.
int cmd_workers(const std::vector<std::string>& args, const char* argv0);

}  // namespace wetbed::client
