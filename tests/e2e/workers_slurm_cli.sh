#!/usr/bin/env bash
# `wetbed workers slurm` without a cluster: the batch script --dry-run prints
# (array size, CPUs, time limit, partition, the walltime signal, no requeue,
# exec of the worker with its options), that the token never appears in it,
# and the refusals that name the option, the value and the allowed range.
# Usage: workers_slurm_cli.sh BIN_DIR
set -euo pipefail
BIN=$(cd "$1" && pwd)
W=$(mktemp -d /tmp/wetbed-slurm-cli.XXXXXX)
trap 'rm -rf "$W"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
CLIENT="$BIN/wetbed"
echo "s3cret-token-value" > "$W/token"
chmod 600 "$W/token"

"$CLIENT" workers slurm --server node1:50051 --count 3 --cpus-per-worker 4 --time 02:30:00 --partition short \
  --worker-token-file "$W/token" --signal-seconds 300 --idle-exit 60 --sbatch-arg=--account=proj --dry-run > "$W/out"
for want in '#SBATCH --array=0-2' '#SBATCH --cpus-per-task=4' '#SBATCH --time=02:30:00' '#SBATCH --partition=short' \
  '#SBATCH --signal=B:USR1@300' '#SBATCH --no-requeue' '#SBATCH --export=ALL' 'OMP_NUM_THREADS=4' \
  "serve --server 'node1:50051' --threads 4 --idle-exit 60" '# sbatch --parsable --account=proj'; do
  grep -qF -- "$want" "$W/out" || fail "dry run lacks '$want':
$(cat "$W/out")"
done
grep -q '^exec .*wetbed-worker' "$W/out" || fail "the script does not exec the worker"
! grep -q "s3cret" "$W/out" || fail "the token is in the batch script"
# No --work-dir: the worker makes (and at exit removes) its own folder under
# $TMPDIR; a --work-dir folder would stay behind after every array task.
! grep -q -- "--work-dir" "$W/out" || fail "the batch script passes --work-dir"
# --mem-per-worker: Slurm's --mem and the worker's --max-memory, the same size.
"$CLIENT" workers slurm --server node1:50051 --count 1 --mem-per-worker 16G --dry-run > "$W/mem"
grep -qF -- '#SBATCH --mem=16G' "$W/mem" || fail "no --mem line: $(cat "$W/mem")"
grep -qF -- "--idle-exit 300 --max-memory 16G" "$W/mem" || fail "the worker lacks --max-memory: $(cat "$W/mem")"
! grep -q -- "--max-memory" "$W/out" || fail "--max-memory without --mem-per-worker"
# Global options before `workers` reach it; the command's own --server wins.
"$CLIENT" --server node2:50051 workers slurm --count 1 --dry-run > "$W/g1"
grep -qF -- "serve --server 'node2:50051'" "$W/g1" || fail "global --server not passed to workers slurm: $(grep exec "$W/g1")"
"$CLIENT" --server=node2:50051 workers slurm --server node3:50051 --count 1 --dry-run > "$W/g2"
grep -qF -- "serve --server 'node3:50051'" "$W/g2" || fail "workers slurm's own --server did not win: $(grep exec "$W/g2")"
# The script is valid shell.
sed '/^# submitted with/,$d' "$W/out" | bash -n || fail "the batch script is not valid bash"

expect_refusal() {  # expect_refusal "MESSAGE PART" ARGS...
  local want=$1
  shift
  set +e
  "$CLIENT" workers slurm "$@" > "$W/o" 2> "$W/e"
  local rc=$?
  set -e
  [ "$rc" = 2 ] || fail "'$*' exited $rc, not 2"
  grep -qF -- "$want" "$W/e" || fail "'$*': '$want' not in: $(head -3 "$W/e")"
}
expect_refusal "--count = 0 is out of range: allowed 1 <= count <= 10000" --server a:1 --count 0 --dry-run
expect_refusal "--count is required" --server a:1 --dry-run
expect_refusal "--cpus-per-worker = 'x' is not an integer (allowed 1 <= cpus-per-worker <= 4096)" --server a:1 --count 1 --cpus-per-worker x --dry-run
expect_refusal "--partition = 'a\nb' contains a control character" --server a:1 --count 1 --partition "$(printf 'a\nb')" --dry-run
expect_refusal "--mem-per-worker = '16GB' is not a memory size: a whole number of K, M, G or T, e.g. 16G" --server a:1 --count 1 --mem-per-worker 16GB --dry-run
expect_refusal "--mem-per-worker = '0G' is not a memory size" --server a:1 --count 1 --mem-per-worker 0G --dry-run
expect_refusal "--time = '90 min' is not a Slurm time limit" --server a:1 --count 1 --time "90 min" --dry-run
expect_refusal "--server is required" --count 1 --dry-run
expect_refusal "no worker token" --server a:1 --count 1
expect_refusal "unknown option '--nodes'" --server a:1 --count 1 --nodes 2
"$CLIENT" workers slurm --help | grep -q "walltime" || fail "--help does not explain the walltime signal"
set +e
"$CLIENT" workers pbs > /dev/null 2>&1
[ $? = 2 ] || fail "an unknown launcher is not a usage error"
set -e
echo "workers slurm CLI OK"
