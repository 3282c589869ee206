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
: "${WISPSIM_PROCS:=1}"
: "${WISPSIM_CHECK_UNUSED_SESSIONS_MS:=5000}"
: "${WISPSIM_UNUSED_SESSION_LIFETIME_MS:=15000}"
: "${WISPSIM_WEBSOCKET_MAX_MESSAGE_BYTES:=10485760}"
: "${WISPSIM_LIBRARY:=/data/wispsim-library.sqlite3}"
: "${WISPSIM_LOG_LEVEL:=info}"
: "${BOKEH_RESOURCES:=server}"
: "${WISPSIM_AUTH:=none}"
: "${WISPSIM_USERS_FILE:=/run/secrets/wispsim-users}"
export WISPSIM_LIBRARY BOKEH_RESOURCES
here=$(dirname "$0")

fail() { echo "serve.sh: $*" >&2; exit 64; }

for pair in "WISPSIM_PORT=$WISPSIM_PORT" "WISPSIM_NUM_THREADS=$WISPSIM_NUM_THREADS" "WISPSIM_PROCS=$WISPSIM_PROCS" \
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

# Sign-in (docs/docker.md, "Sign-in"): Panel's own auth. Secrets travel in PANEL_* environment
# variables, which Panel reads itself, never on the command line (visible in `ps`).
need() { eval "v=\${$1:-}"; [ -n "$v" ] || fail "WISPSIM_AUTH=$WISPSIM_AUTH needs $1 ($2)"; }
auth_flags=""
case "$WISPSIM_AUTH" in
  none) ;;
  basic|oauth)
    need WISPSIM_COOKIE_SECRET "a long random string that signs the session cookies: python -c 'import secrets; print(secrets.token_urlsafe(32))'"
    [ "${#WISPSIM_COOKIE_SECRET}" -ge 32 ] || fail "WISPSIM_COOKIE_SECRET must be at least 32 characters, got ${#WISPSIM_COOKIE_SECRET}"
    export PANEL_COOKIE_SECRET="$WISPSIM_COOKIE_SECRET"
    auth_flags="--logout-template=$here/logout.html"
    ;;
  *) fail "WISPSIM_AUTH must be none, basic or oauth, got '$WISPSIM_AUTH'" ;;
esac
if [ "$WISPSIM_AUTH" = basic ]; then
  [ -f "$WISPSIM_USERS_FILE" ] && [ -r "$WISPSIM_USERS_FILE" ] \
    || fail "WISPSIM_USERS_FILE '$WISPSIM_USERS_FILE' is not a readable file (write it with: wispsim add-user FILE NAME)"
  python -c 'import sys
from wispsim.users import UsersFileError, read_users
try:
    n = len(read_users(sys.argv[1]))
except UsersFileError as exc:
    sys.exit(f"serve.sh: WISPSIM_USERS_FILE: {exc}")
if not n:
    sys.exit(f"serve.sh: WISPSIM_USERS_FILE {sys.argv[1]!r} lists no user (add one with: wispsim add-user FILE NAME)")' \
    "$WISPSIM_USERS_FILE" || exit 64
  export WISPSIM_USERS_FILE
  auth_flags="$auth_flags --oauth-provider=wispsim-users --basic-login-template=$here/login.html"
elif [ "$WISPSIM_AUTH" = oauth ]; then
  : "${WISPSIM_OAUTH_PROVIDER:=generic}"
  case "$WISPSIM_OAUTH_PROVIDER" in
    generic|github|gitlab|google|azure|azurev2|okta|auth0) ;;
    *) fail "WISPSIM_OAUTH_PROVIDER must be one of generic, github, gitlab, google, azure, azurev2, okta, auth0; got '$WISPSIM_OAUTH_PROVIDER'" ;;
  esac
  need WISPSIM_OAUTH_KEY "the client id registered with the provider"
  need WISPSIM_OAUTH_SECRET "the client secret"
  need WISPSIM_OAUTH_REDIRECT_URI "the public address of the login page, e.g. https://wispsim.example.org/login"
  export PANEL_OAUTH_KEY="$WISPSIM_OAUTH_KEY" PANEL_OAUTH_SECRET="$WISPSIM_OAUTH_SECRET" \
    PANEL_OAUTH_REDIRECT_URI="$WISPSIM_OAUTH_REDIRECT_URI"
  if [ "$WISPSIM_OAUTH_PROVIDER" = generic ]; then
    need WISPSIM_OAUTH_AUTHORIZE_URL "the provider's authorization endpoint"
    need WISPSIM_OAUTH_TOKEN_URL "the provider's token endpoint"
    need WISPSIM_OAUTH_USER_URL "the provider's userinfo endpoint"
    export PANEL_OAUTH_AUTHORIZE_URL="$WISPSIM_OAUTH_AUTHORIZE_URL" PANEL_OAUTH_TOKEN_URL="$WISPSIM_OAUTH_TOKEN_URL" \
      PANEL_OAUTH_USER_URL="$WISPSIM_OAUTH_USER_URL"
    [ -z "${WISPSIM_OAUTH_LOGOUT_URL:-}" ] || export PANEL_OAUTH_LOGOUT_URL="$WISPSIM_OAUTH_LOGOUT_URL"
  fi
  [ -z "${WISPSIM_OAUTH_USER_KEY:-}" ] || export PANEL_OAUTH_JWT_USER="$WISPSIM_OAUTH_USER_KEY"
  [ -z "${WISPSIM_OAUTH_EXTRA_PARAMS:-}" ] || export PANEL_OAUTH_EXTRA_PARAMS="$WISPSIM_OAUTH_EXTRA_PARAMS"
  auth_flags="$auth_flags --oauth-provider=$WISPSIM_OAUTH_PROVIDER --oauth-error-template=$here/auth-error.html"
fi

thread_flags=""
[ "$WISPSIM_NUM_THREADS" -gt 0 ] && thread_flags="--num-threads=$WISPSIM_NUM_THREADS"
# Several server processes on one port (docs/docker.md, "Capacity / scale-out"): the kernel hands
# each new connection to one of them; a session lives in the process its websocket reached.
[ "$WISPSIM_PROCS" -ge 1 ] || fail "WISPSIM_PROCS must be at least 1, got '$WISPSIM_PROCS'"
proc_flags=""
[ "$WISPSIM_PROCS" -gt 1 ] && proc_flags="--num-procs=$WISPSIM_PROCS"

# shellcheck disable=SC2086  # origin/thread/proc/auth flags are word lists on purpose (globbing is off)
exec panel serve app \
  --address "$WISPSIM_ADDRESS" \
  --port "$WISPSIM_PORT" \
  $origin_flags \
  $thread_flags \
  $proc_flags \
  $auth_flags \
  --check-unused-sessions "$WISPSIM_CHECK_UNUSED_SESSIONS_MS" \
  --unused-session-lifetime "$WISPSIM_UNUSED_SESSION_LIFETIME_MS" \
  --websocket-max-message-size "$WISPSIM_WEBSOCKET_MAX_MESSAGE_BYTES" \
  --liveness \
  --log-level "$WISPSIM_LOG_LEVEL" \
  "$@"
