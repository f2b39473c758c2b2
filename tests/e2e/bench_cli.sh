#!/usr/bin/env bash
# The command line of wetbed-bench (CLI11 with the rules of
# common/include/wetbed/cli.hpp), without timing anything: a usage error
# exits 2, names the benchmark and the word or flag and repeats the
# benchmark's synopsis; --help exits 0, per benchmark; values after '=' and
# repeated options are taken. The only runs: scenes refused before their
# first step, and FFT plans of 2x2x2 and 2x4x2 grids (a fraction of a
# second). Usage: bench_cli.sh BIN_DIR
set -uo pipefail
BIN=$(cd "$1" && pwd)
fail() { echo "FAIL: $*" >&2; exit 1; }
B="$BIN/wetbed-bench"

expect() {  # expect RC "MESSAGE PART" ARGS... (of wetbed-bench; stdout and stderr)
  local want_rc=$1 want=$2
  shift 2
  local out rc
  out=$("$B" "$@" 2>&1 < /dev/null)
  rc=$?
  [ "$rc" = "$want_rc" ] || fail "'wetbed-bench $*' exited $rc, not $want_rc: $(echo "$out" | head -3)"
  grep -qF -- "$want" <<< "$out" || fail "'wetbed-bench $*': '$want' not in: $(echo "$out" | head -5)"
}
# expect_not "TEXT" ARGS...: TEXT is not in what wetbed-bench ARGS prints.
expect_not() {
  local unwanted=$1
  shift
  ! "$B" "$@" 2>&1 < /dev/null | grep -qF -- "$unwanted" || fail "'wetbed-bench $*' printed '$unwanted'"
}

# --- the whole program ----------------------------------------------------------
expect 2 "wetbed-bench: speed benchmarks" # no benchmark: the usage, exit 2 (as before)
expect 0 "wetbed-bench fft-wisdom [--grid NXxNYxNZ ...]" --help
expect 0 "Exit codes: 0 ok" -h
expect 2 "wetbed-bench: unknown benchmark 'dme' (dem, fluidized, fft-wisdom, accuracy)" dme
expect 2 "wetbed-bench: unknown benchmark '--phi'" --phi 0.05 dem

# --- --help per benchmark: its synopsis and description, not the others' -------
expect 0 "dem   The homogeneous-cooling scene" dem --help
expect_not "fluidized  The default" dem --help
expect 0 "--from CHECKPOINT starts instead from a checkpoint" fluidized -h
expect_not "dem   The homogeneous" fluidized --help
expect 0 "fft-wisdom  Plans the pressure preconditioner" fft-wisdom --help
expect 0 "accuracy  Speed against error" accuracy --help
expect 0 "Exit codes: 0 ok" accuracy --help
expect 0 "dem   The homogeneous-cooling scene" dem --steps 5 --help  # help wins over the run

# --- usage errors: exit 2, the benchmark and the flag named, its synopsis -------
expect 2 "wetbed-bench dem: unknown option '--stesp'" dem --stesp 5
expect 2 "  wetbed-bench dem --phi PHI [--Bo BO --Lambda L]" dem --stesp 5
expect 2 "wetbed-bench dem: unexpected argument 'extra'" dem extra
expect 2 "wetbed-bench dem: --phi needs a value" dem --phi
expect 2 "wetbed-bench dem: --phi needs a value" dem --phi --steps 5
expect 2 "wetbed-bench dem: --phi needs a value (got an empty one)" dem --phi ""
expect 2 "wetbed-bench dem: --phi expects a number, got 'x'" dem --phi x
expect 2 "wetbed-bench dem: --skin expects a number, got 'wide'" dem --skin wide
expect 2 "wetbed-bench dem: --frictionless takes no value ('--frictionless=yes')" dem --frictionless=yes
expect 2 "wetbed-bench dem: --steps expects a whole number in 1..1099511627776, got '2.5'" dem --steps 2.5
expect 2 "wetbed-bench dem: --steps expects a whole number in 1..1099511627776, got '-3'" dem --steps -3
expect 2 "wetbed-bench dem: --warmup expects a whole number in 0..1099511627776, got '-1'" dem --warmup=-1
expect 2 "wetbed-bench dem: --threads expects a whole number in 0..1024, got '0.5'" dem --threads 0.5
expect 2 "wetbed-bench dem: --seed expects a whole number in 0..9007199254740992, got 'x'" dem --seed x
expect 2 "wetbed-bench dem: --pair-mode is 'two'; allowed: auto, lanes, one" dem --pair-mode two
expect 2 "wetbed-bench dem: unknown option '--preconditioner'" dem --preconditioner ic
expect 2 "wetbed-bench fluidized: --from needs a value" fluidized --from
expect 2 "wetbed-bench fluidized: --no-dem-only takes no value ('--no-dem-only=1')" fluidized --no-dem-only=1
expect 2 "wetbed-bench fluidized: unknown option '--skin'" fluidized --skin 0.3
expect 2 "  wetbed-bench fluidized --from CHECKPOINT" fluidized --skin 0.3
expect 2 "wetbed-bench fft-wisdom: unknown option '--grids'" fft-wisdom --grids 4x8x4
expect 2 "wetbed-bench fft-wisdom: --grid needs a value" fft-wisdom --grid
expect 2 "wetbed-bench fft-wisdom: --grid '4x8' is not NXxNYxNZ with each 1 to 4096" fft-wisdom --grid 4x8
expect 2 "wetbed-bench fft-wisdom: unexpected argument '4x8x4'" fft-wisdom 4x8x4
expect 2 "wetbed-bench accuracy: --jobs expects a whole number in 1..64, got '0'" accuracy --jobs 0
expect 2 "wetbed-bench accuracy: --t-end expects a number, got 'soon'" accuracy --t-end soon
expect 2 "wetbed-bench accuracy: --quick takes no value ('--quick=no')" accuracy --quick=no
expect 2 "wetbed-bench accuracy: unknown option '--job'" accuracy --job 2

# --- what reaches the benchmark: '=' values, a repeated option's last value,
# refusals of the benchmark itself (exit 2 as before), repeated --grid ----
expect 2 "wetbed-bench: --phi 1e-09 gives no particle in the box: nothing to time" dem --phi=1e-9 --steps=5
expect 2 "--phi 1e-09 gives no particle" dem --phi 0.05 --phi 1e-9 --steps 5
expect 2 "wetbed-bench: --from takes the scene from the checkpoint; drop --phi, --Bo, --Lambda and --seed" \
  fluidized --from=/nonexistent.h5 --seed 2
expect 2 "/nonexistent.h5" fluidized --from /nonexistent.h5
expect 2 "--preconditioner expects spectral, ic or diagonal, got 'cg'" fluidized --preconditioner=cg --phi 1e-9
expect 0 "// \`wetbed-bench fft-wisdom --grid 2x2x2 --grid 2x4x2\`." fft-wisdom --grid 2x2x2 --grid=2x4x2
echo "wetbed-bench command line OK"
