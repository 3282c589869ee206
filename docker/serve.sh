#!/bin/sh
# The one place the dashboard's serve command lives. The Dockerfile's CMD runs this script, and
# tests/test_docker.py runs this same script (in the dev venv) to check what the image would serve.
#
# Every setting comes from an environment variable with a default (docs/docker.md has the table).
# Extra arguments are passed on to `panel serve` (e.g. --prefix /wispsim --use-xheaders).
# `exec` replaces the shell, so SIGTERM from `docker stop` reaches panel (bokeh stops on SIGTERM).
set -eu

: "${WISPSIM_ADDRESS:=0.0.0.0}"
: "${WISPSIM_PORT:=5006}"
: "${WISPSIM_ALLOW_WEBSOCKET_ORIGIN:=localhost:5006}"
: "${WISPSIM_NUM_THREADS:=0}"
: "${WISPSIM_CHECK_UNUSED_SESSIONS_MS:=5000}"
: "${WISPSIM_UNUSED_SESSION_LIFETIME_MS:=15000}"
: "${WISPSIM_WEBSOCKET_MAX_MESSAGE_BYTES:=10485760}"
: "${WISPSIM_LIBRARY:=/data/wispsim-library.sqlite3}"
: "${WISPSIM_LOG_LEVEL:=info}"
: "${BOKEH_RESOURCES:=server}"
export WISPSIM_LIBRARY BOKEH_RESOURCES

fail() { echo "serve.sh: $*" >&2; exit 64; }

for pair in "WISPSIM_PORT=$WISPSIM_PORT" "WISPSIM_NUM_THREADS=$WISPSIM_NUM_THREADS" \
    "WISPSIM_CHECK_UNUSED_SESSIONS_MS=$WISPSIM_CHECK_UNUSED_SESSIONS_MS" \
    "WISPSIM_UNUSED_SESSION_LIFETIME_MS=$WISPSIM_UNUSED_SESSION_LIFETIME_MS" \
    "WISPSIM_WEBSOCKET_MAX_MESSAGE_BYTES=$WISPSIM_WEBSOCKET_MAX_MESSAGE_BYTES"; do
  case "${pair#*=}" in
    ''|*[!0-9]*) fail "${pair%%=*} must be a whole number, got '${pair#*=}'" ;;
  esac
done

# Origins: host[:port] separated by commas or spaces. "*" (any origin) is refused on purpose:
# behind a reverse proxy, list the public host name the browser sees instead.
set -f
origin_flags=""
for origin in $(echo "$WISPSIM_ALLOW_WEBSOCKET_ORIGIN" | tr ',' ' '); do
  case "$origin" in
    *'*'*) fail "WISPSIM_ALLOW_WEBSOCKET_ORIGIN may not contain '*'; list the host[:port] names the browser uses" ;;
    *[!A-Za-z0-9.:\[\]-]*) fail "WISPSIM_ALLOW_WEBSOCKET_ORIGIN entry '$origin' is not host[:port]" ;;
  esac
  origin_flags="$origin_flags --allow-websocket-origin=$origin"
done
[ -n "$origin_flags" ] || fail "WISPSIM_ALLOW_WEBSOCKET_ORIGIN is empty"

thread_flags=""
[ "$WISPSIM_NUM_THREADS" -gt 0 ] && thread_flags="--num-threads=$WISPSIM_NUM_THREADS"

# shellcheck disable=SC2086  # origin_flags/thread_flags are word lists on purpose (globbing is off)
exec panel serve app \
  --address "$WISPSIM_ADDRESS" \
  --port "$WISPSIM_PORT" \
  $origin_flags \
  $thread_flags \
  --check-unused-sessions "$WISPSIM_CHECK_UNUSED_SESSIONS_MS" \
  --unused-session-lifetime "$WISPSIM_UNUSED_SESSION_LIFETIME_MS" \
  --websocket-max-message-size "$WISPSIM_WEBSOCKET_MAX_MESSAGE_BYTES" \
  --liveness \
  --log-level "$WISPSIM_LOG_LEVEL" \
  "$@"
