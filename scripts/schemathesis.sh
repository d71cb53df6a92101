#!/usr/bin/env bash
# The published OpenAPI document against the running service: Schemathesis (from PyPI, in a
# throwaway virtual environment in the user's cache) generates requests from /api/openapi.json and
# runs every check it has: no server error; every status, content type, header and body as the
# document describes; schema-valid requests accepted (but for the six semantic refusals that
# scripts/schemathesis.toml names) and invalid ones refused; no use of a deleted resource. Part of
# the README's test command (scripts/test.sh). FRAGFLOW_SCHEMATHESIS_SEED picks another seed.
#
#   scripts/schemathesis.sh FRAGFLOW_BINARY
#
# The server gets the proxy weights from FRAGFLOW_PROXY (or ../shared/proxy); without them it runs
# in its no-weights mode (503s), which the document describes too. Bounded: a fixed seed and at most
# a few examples per operation. GET /api/events is left out: it is a stream that stays open by design
# (every run's progress), so each request would end at the timeout; tests/server.rs tests it.
set -euo pipefail
cd "$(dirname "$0")/.."

bin="${1:?usage: scripts/schemathesis.sh FRAGFLOW_BINARY}"
VERSION=4.32.5
VENV="${XDG_CACHE_HOME:-$HOME/.cache}/fragflow/schemathesis-$VERSION"
if [[ ! -x "$VENV/bin/st" ]]; then
    echo "schemathesis: installing schemathesis $VERSION into $VENV" >&2
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q "schemathesis==$VERSION"
fi

tmp="$(mktemp -d)"
server=""
cleanup() {
    [[ -n "$server" ]] && kill "$server" 2>/dev/null && wait "$server" 2>/dev/null
    rm -rf "$tmp"
}
trap cleanup EXIT

proxy="${FRAGFLOW_PROXY:-../shared/proxy}"
proxy_args=()
if [[ -e "$proxy" ]]; then
    proxy_args=(--proxy "$proxy")
else
    echo "schemathesis: no proxy weights at $proxy: testing the service in its no-weights mode" >&2
    export FRAGFLOW_PROXY_URL="http://127.0.0.1:1/unreachable"
    export XDG_CACHE_HOME="$tmp/cache"
fi
env -u FRAGFLOW_PROXY -u FRAGFLOW_TOKEN "$bin" serve --addr 127.0.0.1:0 --db "$tmp/db.sqlite" \
    --data-dir "$tmp/data" --max-queued-runs 2 "${proxy_args[@]}" 2> "$tmp/server.log" &
server=$!
url=""
for _ in $(seq 1 100); do
    url="$(grep -o 'dashboard: http://[0-9.:]*' "$tmp/server.log" | head -1 | sed 's/dashboard: //')" || true
    [[ -n "$url" ]] && break
    sleep 0.2
done
[[ -n "$url" ]] || { echo "schemathesis: the server did not start:" >&2; cat "$tmp/server.log" >&2; exit 1; }

# From the temporary directory: schemathesis keeps its cache (.schemathesis/) in the working directory.
# Every check; the response-time one only as a hang guard at the request timeout (its default, 10 s,
# would time a loaded machine: speed is measured by `fragflow bench`).
config="$(pwd)/scripts/schemathesis.toml"
cd "$tmp"
"$VENV/bin/st" --config-file "$config" run "$url/api/openapi.json" \
    --checks all --max-response-time 60 --max-examples 5 --seed "${FRAGFLOW_SCHEMATHESIS_SEED:-1}" --request-timeout 60 --no-color \
    --exclude-path /api/events \
    --report-dir "$tmp/report" \
    || { echo "schemathesis: failures above; the server's log:" >&2; tail -50 "$tmp/server.log" >&2; exit 1; }
