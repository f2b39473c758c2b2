#!/usr/bin/env bash
# The command lines of wetbed, wetbed-server and wetbed-worker (CLI11 with the
# rules of common/include/wetbed/cli.hpp), without a server: a usage error
# exits 2 and names the word, --help exits 0. Usage: client_cli.sh BIN_DIR
set -uo pipefail
BIN=$(cd "$1" && pwd)
fail() { echo "FAIL: $*" >&2; exit 1; }
# Usage errors are found before any call, so no server is needed (this
# address has none; a command that got that far would exit 5).
export WETBED_TOKEN=unused WETBED_SERVER=127.0.0.1:1

expect() {  # expect RC "MESSAGE PART" PROGRAM ARGS...
  local want_rc=$1 want=$2
  shift 2
  local out rc
  out=$("$@" 2>&1 < /dev/null)
  rc=$?
  [ "$rc" = "$want_rc" ] || fail "'$*' exited $rc, not $want_rc: $(echo "$out" | head -3)"
  grep -qF -- "$want" <<< "$out" || fail "'$*': '$want' not in: $(echo "$out" | head -3)"
}

C="$BIN/wetbed"
expect 2 "wetbed: unknown option '--bogus'" "$C" --bogus status
expect 2 "wetbed status: unknown option '--bogus'" "$C" status --bogus
expect 2 "wetbed results: unknown option '--fromat'" "$C" results sweeps/1 --fromat csv
expect 2 "wetbed: unknown command 'stauts'" "$C" stauts
expect 2 "wetbed: --server needs a value" "$C" --server
expect 2 "wetbed: --json takes no value ('--json=no')" "$C" --json=no status
expect 2 "wetbed download: --overwrite takes no value ('--overwrite=no')" "$C" download sweeps/1 --overwrite=no
expect 2 "wetbed download: -o needs a value" "$C" download sweeps/1 -o --overwrite
expect 2 "wetbed download: -o needs a value (got an empty one)" "$C" download sweeps/1 -o ""
expect 2 "wetbed watch: --interval needs a value" "$C" watch sweeps/1 --interval
expect 2 "wetbed results: unexpected argument 'sweeps/2'" "$C" results sweeps/1 sweeps/2
expect 2 "wetbed results: needs a sweep name" "$C" results
expect 2 "usage: wetbed results SWEEP" "$C" results --format
expect 2 "must be table, csv or json" "$C" results sweeps/1 --format=xml
expect 0 "usage: wetbed submit SWEEP.toml" "$C" submit --help
expect 0 "Exit codes:" "$C" --help
# Values after '=' and options in any order still work: these get as far as
# the (absent) server.
expect 5 "failed to connect" "$C" --server=127.0.0.1:1 results --format=csv sweeps/1 --group
expect 5 "failed to connect" "$C" download -o /tmp --overwrite sweeps/1 --json

S="$BIN/wetbed-server"
expect 2 "wetbed-server: unknown option '--listne'" "$S" --data-dir /tmp/x --listne 127.0.0.1:0
expect 2 "wetbed-server: --data-dir is required" "$S"
expect 2 "wetbed-server: --lease-seconds needs an integer, got 'x'" "$S" --data-dir /tmp/x --lease-seconds x
expect 2 "--lease-seconds = 0 is out of range: 1 <= lease-seconds <= 86400" "$S" --data-dir /tmp/x --lease-seconds=0
expect 2 "wetbed-server: unexpected argument 'extra'" "$S" --data-dir /tmp/x extra
expect 0 "Exit codes: 0 ok, 1 start-up error" "$S" --help

W="$BIN/wetbed-worker"
expect 2 "wetbed-worker: unknown option '--outt'" "$W" run x.toml --outt y.h5
expect 2 "wetbed-worker: unexpected argument 'y.toml'" "$W" run x.toml y.toml --out r.h5
expect 2 "wetbed-worker: run needs --out RESULT.h5" "$W" run x.toml
expect 2 "wetbed-worker: --threads must be a positive integer, got '0'" "$W" run x.toml --out r.h5 --threads 0
expect 2 "wetbed-worker: --quiet takes no value ('--quiet=no')" "$W" run x.toml --out r.h5 --quiet=no
expect 2 "wetbed-worker: unknown command 'runn'" "$W" runn
expect 2 "wetbed-worker serve: unknown option '--servre'" "$W" serve --servre a:1
expect 2 "wetbed-worker serve: --max-memory = 'lots' is not a size" "$W" serve --max-memory lots
expect 0 "wetbed-worker serve: lease and run jobs" "$W" serve --help
expect 0 "Exit codes: 0 ok, 2 usage error" "$W" run --help
echo "command lines OK"
