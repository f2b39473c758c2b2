# The start the end-to-end scripts share (sourced): BIN, the folder of the
# binaries (the script's first argument); WORK, a fresh folder /tmp/NAME.XXXXXX
# (the second argument of `source lib.sh BIN_DIR NAME`); PIDS, the processes
# killed at exit, when WORK is removed too (both kept with E2E_KEEP set);
# fail MESSAGE; a random loopback port in ADDR and the server's folder DATA.
BIN=$(cd "$1" && pwd)
WORK=$(mktemp -d "/tmp/$2.XXXXXX")
PIDS=()
cleanup() {
  for p in "${PIDS[@]}"; do kill -9 "$p" 2>/dev/null || true; done
  rm -rf "$WORK"
}
trap cleanup EXIT
[ -n "${E2E_KEEP:-}" ] && trap - EXIT
fail() { echo "E2E FAIL: $*" >&2; exit 1; }

PORT=$((20000 + RANDOM % 20000))
ADDR=127.0.0.1:$PORT
DATA=$WORK/data
