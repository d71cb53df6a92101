#!/usr/bin/env bash
# Builds docker/Dockerfile unchanged and runs the image and the compose fleet, on a machine that
# reaches the package registries but no registry of base images. Not part of the README's test
# command (it takes most of an hour); run it after changing the Dockerfile, the compose file or
# what the image needs.
#
#   scripts/docker-check.sh            (root; FRAGFLOW_PROXY: the sEH proxy weights, default ../shared/proxy)
#
# 1. Installs Debian's docker.io, debootstrap and docker-compose if missing and starts a dockerd of
#    its own (data root, socket and pid file in a temporary directory; vfs storage, no iptables, no
#    default bridge), stopped by its pid at the end.
# 2. Stands in for the three base images under the tags the files use, from Debian's packages only:
#    debian:bookworm-slim (debootstrap --variant=minbase), rust:1-bookworm (that root, the build
#    tools the official image has, and this machine's Rust toolchain copied in), postgres:15-bookworm
#    (Debian's PostgreSQL 15 with an entrypoint that honours POSTGRES_USER, POSTGRES_PASSWORD and
#    POSTGRES_DB as the official image does).
# 3. Builds the image (docker build --network host: the build reaches the package registries), runs
#    it on SQLite with the weights mounted, and checks /api/health, a 3-step run and a score job.
# 4. Brings docker/compose.yaml up (PostgreSQL, the API server, two workers), uploads the weights,
#    runs two small runs, kills one worker mid-run, and checks that both runs finish with exactly
#    steps x batch_size molecules and no duplicate. Then everything is torn down.
set -euo pipefail
cd "$(dirname "$0")/.."
root_dir=$(pwd)
proxy=${FRAGFLOW_PROXY:-$root_dir/../shared/proxy}
[[ $(id -u) -eq 0 ]] || { echo "docker-check: run as root (it starts a dockerd)" >&2; exit 1; }
[[ -e "$proxy" ]] || { echo "docker-check: no proxy weights at $proxy (set FRAGFLOW_PROXY)" >&2; exit 1; }
proxy=$(cd "$(dirname "$proxy")" && pwd)/$(basename "$proxy")

say() { echo "docker-check: $*" >&2; }
started=$(date +%s)
elapsed() { echo "$(( $(date +%s) - started )) s"; }

missing=()
for pkg in docker.io debootstrap docker-compose curl; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if ((${#missing[@]} > 0)); then
    say "installing ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi

work=$(mktemp -d "${TMPDIR:-/var/tmp}/fragflow-docker.XXXXXX")
export DOCKER_HOST="unix://$work/docker.sock"
project=fragflowcheck
compose=(docker-compose -p "$project" -f docker/compose.yaml)
cleanup() {
    set +e
    "${compose[@]}" down -v --remove-orphans >/dev/null 2>&1
    docker rm -f fragflow-single >/dev/null 2>&1
    if [[ -f "$work/docker.pid" ]]; then
        kill "$(cat "$work/docker.pid")" 2>/dev/null
        for _ in $(seq 1 100); do [[ -f "$work/docker.pid" ]] || break; sleep 0.2; done
    fi
    # What dockerd left mounted (its network namespace) would keep the directory.
    findmnt -rn -o TARGET | grep "^$work" | sort -r | xargs -r umount 2>/dev/null
    rm -rf "$work"
}
trap cleanup EXIT

say "starting a dockerd in $work"
dockerd --data-root "$work/data" --exec-root "$work/exec" --pidfile "$work/docker.pid" \
    -H "$DOCKER_HOST" --storage-driver=vfs --iptables=false --bridge=none > "$work/dockerd.log" 2>&1 &
for _ in $(seq 1 100); do docker version >/dev/null 2>&1 && break; sleep 0.2; done
docker version >/dev/null || { cat "$work/dockerd.log" >&2; exit 1; }

# The Debian mirror this machine's apt uses (never a host name written here).
mirror=$(cat /etc/apt/sources.list.d/*.sources /etc/apt/sources.list 2>/dev/null \
    | awk '/^(URIs:|deb )/ { for (i = 2; i <= NF; i++) if ($i ~ /^https?:\/\//) { print $i; exit } }' || true)
[[ -n "$mirror" ]] || { echo "docker-check: no Debian mirror in /etc/apt" >&2; exit 1; }

say "debian:bookworm-slim from debootstrap ($(elapsed))"
debootstrap --variant=minbase bookworm "$work/rootfs" "$mirror" > "$work/debootstrap.log" 2>&1 \
    || { tail -20 "$work/debootstrap.log" >&2; exit 1; }
tar -C "$work/rootfs" -c . | docker import - debian:bookworm-slim >/dev/null

say "rust:1-bookworm: that root, build tools and this machine's Rust toolchain ($(elapsed))"
toolchain=$(rustc --print sysroot)
mkdir -p "$work/rust/rustup/toolchains" "$work/rust/cargo/bin"
cp -a "$toolchain" "$work/rust/rustup/toolchains/"
printf 'default_toolchain = "%s"\nprofile = "default"\nversion = "12"\n' "$(basename "$toolchain")" \
    > "$work/rust/rustup/settings.toml"
cp -a "$(command -v rustup)" "$work/rust/cargo/bin/"
for tool in cargo rustc rustdoc rustfmt cargo-fmt cargo-clippy clippy-driver; do
    ln -s rustup "$work/rust/cargo/bin/$tool"
done
# This machine may reach the registries through a TLS proxy of its own: its added certificate
# authorities go into the stand-in (as its network's trust), never into docker/Dockerfile.
mkdir -p "$work/rust/ca"
cp /usr/local/share/ca-certificates/*.crt "$work/rust/ca/" 2>/dev/null || true
cat > "$work/rust/Dockerfile" <<'EOF'
FROM debian:bookworm-slim
RUN apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        ca-certificates curl git gcc libc6-dev make pkg-config && rm -rf /var/lib/apt/lists/*
COPY ca /usr/local/share/ca-certificates
RUN update-ca-certificates >/dev/null
ENV SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt PIP_CERT=/etc/ssl/certs/ca-certificates.crt \
    NODE_EXTRA_CA_CERTS=/etc/ssl/certs/ca-certificates.crt
COPY rustup /usr/local/rustup
COPY cargo /usr/local/cargo
ENV RUSTUP_HOME=/usr/local/rustup CARGO_HOME=/usr/local/cargo PATH=/usr/local/cargo/bin:$PATH
RUN cargo --version
EOF
docker build -q --network host -t rust:1-bookworm "$work/rust" >/dev/null

say "postgres:15-bookworm from Debian's PostgreSQL 15 ($(elapsed))"
mkdir -p "$work/postgres"
cat > "$work/postgres/entrypoint.sh" <<'EOF'
#!/bin/sh
# What docker/compose.yaml uses of the official image: POSTGRES_USER, POSTGRES_PASSWORD and
# POSTGRES_DB make the first start's cluster, in the data volume; the server listens on all addresses.
set -eu
data=/var/lib/postgresql/data
bin=/usr/lib/postgresql/15/bin
user=${POSTGRES_USER:-postgres}
mkdir -p "$data" /run/postgresql
chown -R postgres:postgres "$data" /run/postgresql
if [ ! -s "$data/PG_VERSION" ]; then
    printf '%s' "${POSTGRES_PASSWORD:?}" > /tmp/pw
    chown postgres /tmp/pw
    su postgres -c "$bin/initdb -D $data -U $user --pwfile=/tmp/pw --auth-local=trust --auth-host=scram-sha-256" >/dev/null
    rm /tmp/pw
    echo "host all all all scram-sha-256" >> "$data/pg_hba.conf"
    su postgres -c "$bin/pg_ctl -D $data -o '-c listen_addresses=' -w start" >/dev/null
    db=${POSTGRES_DB:-$user}
    [ "$db" = postgres ] || su postgres -c "$bin/psql -U $user -d postgres -c 'CREATE DATABASE \"$db\"'" >/dev/null
    su postgres -c "$bin/pg_ctl -D $data -m fast -w stop" >/dev/null
fi
exec su postgres -c "exec $bin/postgres -D $data -c listen_addresses='*'"
EOF
cat > "$work/postgres/Dockerfile" <<'EOF'
FROM debian:bookworm-slim
RUN apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        postgresql-15 && rm -rf /var/lib/apt/lists/*
COPY entrypoint.sh /entrypoint.sh
RUN chmod +x /entrypoint.sh
ENV PATH=/usr/lib/postgresql/15/bin:$PATH
ENTRYPOINT ["/entrypoint.sh"]
EOF
docker build -q --network host -t postgres:15-bookworm "$work/postgres" >/dev/null

say "building docker/Dockerfile ($(elapsed))"
build_start=$(date +%s)
docker build --network host -f docker/Dockerfile -t fragflow . > "$work/build.log" 2>&1 \
    || { tail -40 "$work/build.log" >&2; exit 1; }
build_seconds=$(( $(date +%s) - build_start ))
image_size=$(docker image inspect fragflow --format '{{.Size}}')
say "image built in ${build_seconds} s; size $(( image_size / 1000000 )) MB"

token=check-$RANDOM$RANDOM
api() { # METHOD URL [JSON]: the response body; fails on a status >= 400
    local method=$1 url=$2
    shift 2
    curl -sS --fail-with-body -X "$method" -H "Authorization: Bearer $token" \
        -H 'Content-Type: application/json' ${1:+-d "$1"} "$url"
}
json() { python3 -c "import json,sys; v=json.load(sys.stdin); print(eval(sys.argv[1], {'v': v}))" "$1"; }
wait_for() { # SECONDS DESCRIPTION COMMAND...: until COMMAND succeeds
    local seconds=$1 what=$2
    shift 2
    for _ in $(seq 1 "$seconds"); do "$@" >/dev/null 2>&1 && return 0; sleep 1; done
    echo "docker-check: still not $what after $seconds s" >&2
    return 1
}
run_status() { api GET "$1/api/runs/$2" | json "v['status']"; }
finished() { [[ "$(run_status "$1" "$2")" == finished ]]; }

say "the image alone: SQLite, the weights mounted ($(elapsed))"
port=18080
docker run -d --name fragflow-single --network host -e FRAGFLOW_TOKEN="$token" \
    -v "$proxy:/weights:ro" fragflow serve --addr "127.0.0.1:$port" --db /data/fragflow.sqlite \
    --data-dir /data --proxy /weights >/dev/null
base="http://127.0.0.1:$port"
wait_for 120 "healthy" curl -sf "$base/api/health" \
    || { docker logs fragflow-single >&2; exit 1; }
health=$(curl -sf "$base/api/health" | json "v['proxy']['status']")
[[ "$health" == ready ]] || { echo "docker-check: health says the proxy is $health" >&2; exit 1; }
id=$(api POST "$base/api/runs" '{"algo": "tb", "steps": 3, "batch_size": 4, "max_frags": 3}' | json "v['id']")
wait_for 600 "finished (run $id)" finished "$base" "$id" || { docker logs fragflow-single >&2; exit 1; }
molecules=$(curl -sf "$base/api/runs/$id/molecules.csv" | tail -n +2 | wc -l)
[[ "$molecules" -eq 12 ]] || { echo "docker-check: run $id has $molecules molecules, not 12" >&2; exit 1; }
job=$(api POST "$base/api/jobs" '{"kind": "score", "smiles": ["CCO", "c1ccccc1O"]}' | json "v['id']")
job_done() { [[ "$(api GET "$base/api/jobs/$job" | json "v['status']")" == finished ]]; }
wait_for 120 "finished (job $job)" job_done
rewards=$(api GET "$base/api/jobs/$job/results" | json "','.join(str(r['reward']) for r in v)")
say "single container: health ready, run $id finished with $molecules molecules, score job rewards $rewards"
docker rm -f fragflow-single >/dev/null

say "the fleet: docker/compose.yaml with PostgreSQL, the API server and two workers ($(elapsed))"
export FRAGFLOW_TOKEN=$token POSTGRES_PASSWORD=check-$RANDOM$RANDOM
"${compose[@]}" up -d --no-build --scale worker=2 > "$work/compose.log" 2>&1 || { cat "$work/compose.log" >&2; exit 1; }
base="http://127.0.0.1:8080"
wait_for 180 "serving" curl -sf "$base/api/health" || { "${compose[@]}" logs >&2; exit 1; }
# The weights through the upload endpoint: the fleet shares them on its /data volume.
weights=$(find "$proxy" -maxdepth 1 -type f \( -name '*.safetensors' -o -name '*.pkl.gz' \) | head -1)
[[ -f "$proxy" ]] && weights=$proxy
curl -sS --fail-with-body -X POST -H "Authorization: Bearer $token" \
    -H 'Content-Type: application/octet-stream' --data-binary "@$weights" "$base/api/proxy" >/dev/null
steps=30
batch=8
ids=()
for seed in 1 2; do
    ids+=("$(api POST "$base/api/runs" "{\"algo\": \"pcl\", \"decoupled\": true, \"steps\": $steps, \"batch_size\": $batch, \"max_frags\": 4, \"seed\": $seed}" | json "v['id']")")
done
# Kill the worker that holds the first run once it has made progress.
running() { [[ "$(api GET "$base/api/runs/${ids[0]}" | json "v['step']")" -ge 3 ]]; }
wait_for 600 "running (run ${ids[0]})" running || { "${compose[@]}" logs >&2; exit 1; }
holder=$(api GET "$base/api/runs/${ids[0]}" | json "v['worker'] or ''")
victim=""
for c in $("${compose[@]}" ps -q worker); do
    [[ -n "$holder" && "$holder" == "$(docker inspect -f '{{.Config.Hostname}}' "$c")"* ]] && victim=$c
done
[[ -n "$victim" ]] || victim=$("${compose[@]}" ps -q worker | head -1)
docker kill "$victim" >/dev/null
say "killed worker $(docker inspect -f '{{.Name}}' "$victim") (held by: ${holder:-unknown}) at step >= 3 of run ${ids[0]}"
for id in "${ids[@]}"; do
    wait_for 1200 "finished (run $id)" finished "$base" "$id" || { "${compose[@]}" logs >&2; exit 1; }
done
for id in "${ids[@]}"; do
    csv=$(curl -sf "$base/api/runs/$id/molecules.csv" | tail -n +2)
    rows=$(printf '%s\n' "$csv" | wc -l)
    unique=$(printf '%s\n' "$csv" | cut -d, -f1,2 | sort -u | wc -l)
    say "fleet run $id: $rows molecules, $unique distinct (step, seq); expected $((steps * batch))"
    [[ "$rows" -eq $((steps * batch)) && "$unique" -eq "$rows" ]] \
        || { echo "docker-check: run $id lost or repeated molecules" >&2; exit 1; }
done
say "passed in $(elapsed): image built in ${build_seconds} s, $(( image_size / 1000000 )) MB"
