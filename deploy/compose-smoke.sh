#!/bin/sh
# End-to-end check of docker-compose.yml: build the image, bring the simulation up, wait until the follower
# reports "follow", check the healthchecks, the web viewer and the viewer's .rrd (the vehicle's entities),
# then stop everything (timed, every container must exit 0) and remove it.
#
#   deploy/compose-smoke.sh                 (root or a docker group member; dockerd running)
#
# Environment: BASE_IMAGE (default: uwbf-base:bookworm if present, built by deploy/make-base-image.sh when
# MAKE_BASE=1, else python:3.11-slim), UWBF_IMAGE (uwb-follow:latest), NO_BUILD=1 (reuse the image),
# FOLLOW_TIMEOUT_S (180), COMPOSE ("docker compose" or "docker-compose"; detected), SMOKE_DEVICES=1 (also run
# the device-level profile for SMOKE_DEVICES_S seconds, default 30).
# Not part of the test suite (an image build takes minutes on 2 cores).
set -eu
cd "$(dirname "$0")/.."

log() { printf '%s compose-smoke: %s\n' "$(date +%H:%M:%S)" "$*"; }
fail() { log "FAIL: $*"; exit 1; }

if [ -z "${COMPOSE:-}" ]; then
    if docker compose version >/dev/null 2>&1; then COMPOSE="docker compose"
    elif command -v docker-compose >/dev/null 2>&1; then COMPOSE="docker-compose"
    else fail "neither 'docker compose' nor 'docker-compose' is installed"; fi
fi
docker info >/dev/null 2>&1 || fail "no Docker daemon (start dockerd)"
log "using $COMPOSE ($($COMPOSE version 2>/dev/null | head -n 1))"

if [ -z "${BASE_IMAGE:-}" ]; then
    if docker image inspect uwbf-base:bookworm >/dev/null 2>&1; then BASE_IMAGE=uwbf-base:bookworm
    elif [ "${MAKE_BASE:-}" = 1 ]; then deploy/make-base-image.sh uwbf-base:bookworm; BASE_IMAGE=uwbf-base:bookworm
    else BASE_IMAGE=python:3.11-slim; fi
fi
export BASE_IMAGE
export UWBF_IMAGE="${UWBF_IMAGE:-uwb-follow:latest}"

free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
WEB_PORT=$(free_port); GRPC_PORT=$(free_port)
export WEB_PORT GRPC_PORT
PROJECT="uwbfsmoke$$"
DC="$COMPOSE -p $PROJECT"

cleanup() {
    $DC down -v --timeout 10 >/dev/null 2>&1 || true
}
trap cleanup EXIT INT TERM

if [ "${NO_BUILD:-}" != 1 ]; then
    log "building $UWBF_IMAGE from $BASE_IMAGE"
    t0=$(date +%s)
    docker build --network host -f deploy/Dockerfile --build-arg BASE_IMAGE="$BASE_IMAGE" -t "$UWBF_IMAGE" . >/tmp/uwbf-compose-build.log 2>&1 \
        || { tail -n 30 /tmp/uwbf-compose-build.log; fail "image build failed (log /tmp/uwbf-compose-build.log)"; }
    log "built in $(( $(date +%s) - t0 )) s"
fi

log "up (project $PROJECT, web viewer on port $WEB_PORT)"
$DC up -d --no-build || fail "compose up failed"
t_up=$(date +%s)

# 1. the follower reports "follow" (read with uwbf echo inside the follower's container)
timeout_s=${FOLLOW_TIMEOUT_S:-180}
mode=""
while :; do
    line=$($DC exec -T follower uwbf echo uwbf/uav1/follower/status --connect tcp/router:7447 --count 1 2>/dev/null | head -n 1 || true)
    mode=$(printf '%s' "$line" | python3 -c 'import json,sys
try: print(json.loads(sys.stdin.read())["sample"]["mode"])
except Exception: print("")')
    [ "$mode" = "follow" ] && break
    [ $(( $(date +%s) - t_up )) -gt "$timeout_s" ] && { $DC logs --tail 30; fail "follower not following after $timeout_s s (mode '$mode')"; }
    sleep 2
done
log "follower mode follow after $(( $(date +%s) - t_up )) s: $(printf '%s' "$line" | cut -c1-160)"

# 2. every service healthy (healthchecks from liveliness)
for svc in router sim-world follower viewer; do
    cid=$($DC ps -q "$svc")
    n=0
    while :; do
        h=$(docker inspect --format '{{.State.Health.Status}}' "$cid")
        [ "$h" = healthy ] && break
        n=$((n + 1)); [ $n -gt 40 ] && fail "$svc is $h"
        sleep 1
    done
    log "$svc healthy"
done

# 3. the web viewer answers on the published port
python3 - "$WEB_PORT" <<'EOF' || fail "web viewer not answering"
import sys, urllib.request
with urllib.request.urlopen(f"http://127.0.0.1:{sys.argv[1]}/", timeout=10) as r:
    body = r.read()
    assert r.status == 200 and len(body) > 1000, (r.status, len(body))
print(f"web viewer: HTTP {r.status}, {len(body)} bytes")
EOF

# 4. the viewer records the vehicle's entities (its .rrd in the recordings volume, read back in the container)
sleep 3
$DC exec -T viewer python - <<'EOF' || fail "the viewer's recording lacks the vehicle's entities"
import collections, warnings
import rerun as rr
warnings.simplefilter("ignore")  # the file is still being written (no footer yet)
rows = collections.Counter()
for chunk in rr.chunk.RrdReader("/recordings/viewer.rrd").stream().to_chunks():
    if chunk.timeline_names:
        rows[chunk.entity_path.lstrip("/")] += chunk.num_rows
need = {"world/uav1/drone": 100, "world/uav1/target_truth": 100, "world/uav1/uwb_ray": 20, "world/uav1/target_estimate": 10,
        "plots/uav1/range/planar_m": 10, "plots/uav1/aoa/measured_deg": 20, "plots/uav1/height/actual_m": 100,
        "plots/uav1/error/x_m": 10, "log/uav1/follower": 2}
for entity, n in need.items():
    print(f"  {entity}: {rows[entity]} rows")
missing = {e: rows[e] for e, n in need.items() if rows[e] < n}
assert not missing, f"too few rows: {missing}"
print(f"viewer recording: {len(rows)} entities, {sum(rows.values())} rows")
EOF

# 5. stop: every container exits 0 within a few seconds
t0=$(date +%s)
$DC stop --timeout 10 >/dev/null 2>&1 || fail "compose stop failed"
dt=$(( $(date +%s) - t0 ))
for svc in router sim-world follower viewer; do
    cid=$($DC ps -q "$svc")
    rc=$(docker inspect --format '{{.State.ExitCode}}' "$cid")
    log "$svc exited with $rc"
    [ "$rc" = 0 ] || { $DC logs --tail 20 "$svc"; fail "$svc exit code $rc (not a clean SIGTERM shutdown)"; }
done
[ "$dt" -le 8 ] || fail "stopping took $dt s"
log "stopped in $dt s"
t0=$(date +%s)
$DC down -v --timeout 10 >/dev/null 2>&1 || fail "compose down failed"
log "down in $(( $(date +%s) - t0 )) s"

# 6. optional: the device-level profile (emulated devices, real drivers) for a short scenario
if [ "${SMOKE_DEVICES:-}" = 1 ]; then
    log "devices profile: uwbf sim --devices for ${SMOKE_DEVICES_S:-30} s"
    UWBF_DEVICES_DURATION_S=${SMOKE_DEVICES_S:-30} timeout 300 $DC --profile devices up --no-build --exit-code-from sim-devices sim-devices \
        >/tmp/uwbf-compose-devices.log 2>&1 || { tail -n 20 /tmp/uwbf-compose-devices.log; fail "device-level simulation failed"; }
    $DC --profile devices run --rm --no-deps --entrypoint python sim-devices -c \
        'import json; m = json.load(open("/recordings/devices/metrics.json")); print("device-level metrics:", json.dumps(m)[:300])' \
        || fail "no metrics from the device-level run"
    $DC --profile devices down -v --timeout 10 >/dev/null 2>&1 || true
    log "devices profile ok"
fi
trap - EXIT INT TERM
log "PASS"
