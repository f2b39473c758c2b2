# The start the end-to-end scripts share (sourced): BIN, the folder of the
# binaries (the script's first argument); WORK, a fresh folder /tmp/NAME.XXXXXX
# (the second argument of `source lib.sh BIN_DIR NAME`); PIDS, the processes
# killed at exit, when WORK is removed too (both kept with E2E_KEEP set);
# fail MESSAGE; a random loopback port in ADDR and the server's folder DATA;
# start_server [ARGS...]: a wetbed-server on ADDR with its store in DATA (its
# log WORK/server.log), waited for, and WETBED_SERVER and WETBED_TOKEN set.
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

start_server() {
  mkdir -p "$DATA"
  "$BIN/wetbed-server" --data-dir "$DATA" --listen "$ADDR" "$@" > "$WORK/server.log" 2>&1 &
  PIDS+=("$!")
  for _ in $(seq 1 100); do grep -q listening "$WORK/server.log" 2>/dev/null && break; sleep 0.1; done
  grep -q listening "$WORK/server.log" || fail "server did not start: $(cat "$WORK/server.log")"
  export WETBED_SERVER=$ADDR
  WETBED_TOKEN=$(cat "$DATA/client.token")
  export WETBED_TOKEN
}
