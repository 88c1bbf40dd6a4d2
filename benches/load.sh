#!/usr/bin/env bash
# Load benchmark of the job service: submit and GET latency at 64 concurrent clients while
# every worker computes. Needs `wrk` (apt-get install wrk) and a release build.
#
#     [SATURATE=sweep|simulate] bash benches/load.sh [seconds per phase, default 15]
#
# Prints wrk's latency distributions; docs/service.md records a run.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-15}
command -v wrk >/dev/null || { echo "needs wrk: apt-get install wrk" >&2; exit 1; }
cargo build --release --bin occsim
tmp=$(mktemp -d)
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
base=http://127.0.0.1:$port
RUST_LOG=warn target/release/occsim serve --addr 127.0.0.1:$port --db "$tmp/load.db" \
    --max-queued 10000000 &
server=$!
trap 'kill $server; wait $server 2>/dev/null; rm -rf "$tmp"' EXIT
until curl -sf "$base/healthz" >/dev/null; do sleep 0.2; done

# Saturate the pool for the whole run. SATURATE=sweep (default): 8 sweeps of 20,000 points
# (each stores thousands of points a second and ends with an 8 MB result); SATURATE=simulate:
# 60 simulate jobs of 10^6 frames.
if [ "${SATURATE:-sweep}" = simulate ]; then
    for _ in $(seq 60); do
        curl -sf -H 'content-type: application/json' \
            -d '{"kind":"simulate","scenario":{"link":"v2v","frames":1000000}}' \
            "$base/v1/jobs" >/dev/null
    done
else
    seeds=$(python3 -c 'print(list(range(20000)))')
    for _ in $(seq 8); do
        curl -sf -H 'content-type: application/json' \
            -d "{\"kind\":\"sweep\",\"base\":{\"link\":\"v2v\",\"frames\":1000},\"axes\":{\"seed\":$seeds}}" \
            "$base/v1/jobs" >/dev/null
    done
fi
sleep 1
echo "workers busy: $(curl -s "$base/metrics" | grep 'status="running"')"

cat > "$tmp/submit.lua" <<'LUA'
wrk.method = "POST"
wrk.headers["Content-Type"] = "application/json"
wrk.body = '{"kind":"simulate","scenario":{"link":"i2v","speed_kmh":30,"frames":500,"seed":1},"method":"analytic"}'
LUA
echo "== POST /v1/jobs, 64 connections, ${secs}s"
wrk -t 2 -c 64 -d "${secs}s" --latency -s "$tmp/submit.lua" "$base/v1/jobs"

id=$(curl -sf -H 'content-type: application/json' \
    -d '{"kind":"illumination","distances_m":[10,20]}' "$base/v1/jobs" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
echo "== GET /v1/jobs/{id}, 64 connections, ${secs}s"
wrk -t 2 -c 64 -d "${secs}s" --latency "$base/v1/jobs/$id"
echo "workers still busy: $(curl -s "$base/metrics" | grep 'status="running"')"
echo "database files after the run:"
ls -l "$tmp" | grep -v '\.lua$'
