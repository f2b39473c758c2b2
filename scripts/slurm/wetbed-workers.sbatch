#!/bin/bash
# wetbed workers as a Slurm job array: a template for sites that write their
# own batch files. `wetbed workers slurm --dry-run` prints the script wetbed
# itself would submit; this one does the same, with every choice commented,
# and also takes the token from a file (WETBED_WORKER_TOKEN_FILE).
#
# Submit (the token goes in the environment, never on a command line):
#   export WETBED_WORKER_TOKEN="$(cat ~/.wetbed/worker.token)"   # a 0600 file
#   sbatch --export=ALL scripts/slurm/wetbed-workers.sbatch
# or give a token file that the compute nodes can read (mode 0600):
#   sbatch --export=ALL,WETBED_WORKER_TOKEN_FILE=$HOME/.wetbed/worker.token ...
#
# Edit: the array size, CPUs per worker, time limit, partition/account, and
# WETBED_SERVER (the address the compute nodes reach wetbed-server at).
#SBATCH --job-name=wetbed-worker
#SBATCH --array=0-3                  # four workers; each leases jobs until the queue is empty
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=8            # OpenMP threads per worker (results are bitwise
#                                    # reproducible for a fixed thread count)
#SBATCH --time=04:00:00
##SBATCH --partition=compute
##SBATCH --account=myproject
#SBATCH --output=wetbed-worker-%A_%a.log
# Two minutes before the limit the worker gets SIGUSR1: it checkpoints its job,
# uploads the checkpoint, gives the job back and exits 0; the next worker
# resumes it. (Slurm may send the signal up to a minute early.)
#SBATCH --signal=B:USR1@120
# Never let Slurm rerun a worker: wetbed's leases decide who owns a job.
#SBATCH --no-requeue

set -eu
: "${WETBED_SERVER:=login1.example.org:50051}"
if [ -z "${WETBED_WORKER_TOKEN:-}" ] && [ -n "${WETBED_WORKER_TOKEN_FILE:-}" ]; then
  token_args=(--token-file "$WETBED_WORKER_TOKEN_FILE")
elif [ -n "${WETBED_WORKER_TOKEN:-}" ]; then
  token_args=()   # wetbed-worker reads $WETBED_WORKER_TOKEN itself
else
  echo "wetbed: set WETBED_WORKER_TOKEN or WETBED_WORKER_TOKEN_FILE in the job environment" >&2
  exit 2
fi
threads=${SLURM_CPUS_PER_TASK:-1}
export OMP_NUM_THREADS=$threads OMP_PROC_BIND=close OMP_PLACES=cores
# No --work-dir: the worker keeps result and checkpoint files before upload in
# its own folder under $TMPDIR (node-local scratch) and removes it at exit (a
# result it could not deliver stays there, named in the log); a
# folder given with --work-dir is never removed, so every task would leave one.
# exec, so that the worker itself receives SIGUSR1 (walltime) and SIGTERM (scancel).
exec wetbed-worker serve --server "$WETBED_SERVER" "${token_args[@]}" --threads "$threads" \
  --idle-exit 300
