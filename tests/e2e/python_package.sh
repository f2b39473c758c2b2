#!/usr/bin/env bash
# End-to-end test of the Python package wetbed (build/python) against a real
# server and worker on loopback: tests/e2e/python_package.py submits, watches,
# reads results, downloads, cancels and retries through it, and checks its
# numbers against the C++ client's. Then proto/README.md's protoc command for
# Python stubs is run as written there and the stubs it makes are used by a
# client of their own (python_client.py). A second server with
# TLS checks the package's tls_ca (skipped without openssl, except in CI).
# Usage: python_package.sh BIN_DIR PYTHON_DIR
set -euo pipefail
# shellcheck source=tests/e2e/lib.sh
source "$(dirname "$0")/lib.sh" "$1" wetbed-e2e-python
PYDIR=$(cd "$2" && pwd)
SRC=$(cd "$(dirname "$0")/../.." && pwd)
mkdir -p "$DATA"

# start_server LOG DATA_DIR ADDR [options]: waits for its ready line.
start_server() {
  local log=$1 data=$2 addr=$3
  shift 3
  "$BIN/wetbed-server" --data-dir "$data" --listen "$addr" "$@" > "$WORK/$log" 2>&1 &
  PIDS+=("$!")
  for _ in $(seq 1 100); do
    grep -q "listening" "$WORK/$log" 2>/dev/null && return 0
    sleep 0.1
  done
  cat "$WORK/$log" >&2
  fail "server did not start ($log)"
}
start_server server.log "$DATA" "$ADDR"

# --- TLS: a server with a self-signed certificate -----------------------------
TLS_ADDR= TLS_CA=
if ! command -v openssl > /dev/null; then
  [ -z "${CI+set}" ] || fail "openssl is missing (CI is set; scripts/setup.sh installs it): the TLS case cannot run"
  echo "e2e python: TLS case skipped (no openssl)"
else
  openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost \
    -addext subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout "$WORK/tls.key" -out "$WORK/tls.crt" > /dev/null 2>&1
  TLS_ADDR=127.0.0.1:$((PORT + 1))
  TLS_CA=$WORK/tls.crt
  start_server tls-server.log "$WORK/tls-data" "$TLS_ADDR" --tls-cert "$WORK/tls.crt" --tls-key "$WORK/tls.key"
fi

PYTHONPATH=$PYDIR /usr/bin/python3 "$SRC/tests/e2e/python_package.py" "$BIN" "$DATA" "$ADDR" "$WORK" \
  "$TLS_ADDR" "$TLS_CA" "${TLS_ADDR:+$WORK/tls-data}" || fail "the Python package (see above)"

# --- proto/README.md's two lines for Python stubs, exactly as written there -----
readme_line() {
  grep -E "^$1" "$SRC/proto/README.md" || fail "proto/README.md has no line starting '$1'"
}
PROTOC_LINE=$(readme_line 'protoc -I proto --python_out=OUT ')
IMPORT_LINE=$(readme_line 'PYTHONPATH=OUT /usr/bin/python3 ')
mkdir -p "$WORK/py"
for line in "$PROTOC_LINE" "$IMPORT_LINE"; do
  (cd "$SRC" && eval "${line//OUT/\"$WORK/py\"}") > "$WORK/readme.log" 2>&1 ||
    fail "proto/README.md's line failed: $line: $(cat "$WORK/readme.log")"
done
grep -q "SweepServiceStub" "$WORK/readme.log" || fail "proto/README.md's import printed: $(cat "$WORK/readme.log")"
/usr/bin/python3 "$SRC/tests/e2e/python_client.py" "$WORK/py" "$ADDR" "$(cat "$DATA/client.token")" ||
  fail "a client of the stubs of proto/README.md's command"

echo "e2e python: ok"
