#!/usr/bin/env bash
# The docker-compose cluster, tested for real:
#  1. a Docker daemon (started here if none runs) and a local
#     debian:bookworm-slim (pulled, or debootstrapped + imported, cached);
#  2. the image from deploy/Dockerfile;
#  3. a local-threads reference run of configs/smoke.textproto in the image;
#  4. coordinator + 3 workers with docker-compose, followed through the
#     published port; one worker container killed once generation 2's metrics
#     line is out; one worker added once generation 5's is out;
#  5. the run must end with the reference's metrics and champion, and the
#     added worker must have evaluated genomes. Then everything is torn down.
# On failure it prints the containers' logs. Bounded: MLIN_SMOKE_LIMIT_S.
#
#   deploy/smoke_test.sh [build_dir]
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
BUILD=${1:-build}
LIMIT=${MLIN_SMOKE_LIMIT_S:-1200}
CACHE=${MLIN_CACHE_DIR:-/var/cache/mlin}
IMAGE=${MLIN_SMOKE_IMAGE:-mlin:smoke}
PROJECT=mlinsmoke$$
T0=$SECONDS
log() { echo "[smoke +$((SECONDS - T0))s] $*"; }
fail() { echo "[smoke] FAILED: $*" >&2; exit 1; }
deadline_check() { [ $((SECONDS - T0)) -lt "$LIMIT" ] || fail "over the ${LIMIT}s limit"; }

. "$ROOT/deploy/docker_env.sh"
TMPD=$(mktemp -d /tmp/mlin-smoke.XXXXXX)
COMPOSE=(docker-compose -p "$PROJECT" -f "$ROOT/deploy/docker-compose.yml")
cleanup() {
  rc=$?
  if [ $rc -ne 0 ] && [ -n "${DOCKER_HOST:-}${DOCKERD_PID:-}" -o -S /var/run/docker.sock ]; then
    echo "---- container logs (failure)"; "${COMPOSE[@]}" logs --no-color --tail=80 2>&1 || true
  fi
  "${COMPOSE[@]}" down -v --remove-orphans >/dev/null 2>&1 || true
  docker_daemon_stop
  rm -rf "$TMPD"
  exit $rc
}
trap cleanup EXIT

# ---- tools, daemon, base image, image
docker_tools
docker_daemon || fail "dockerd did not start"
docker_base_image
log "base image ready"
docker_image "$IMAGE"
log "image $IMAGE built"
deadline_check

# ---- numerics: the image computes the host build's bits (numerics v2: the
# fingerprint is a constant of the source tree, whatever -march or CPU)
IMG_FP=$(docker run --rm "$IMAGE" mlin_eval --numerics) || fail "mlin_eval in the image"
if [ -x "$ROOT/build/tools/mlin_eval" ]; then
  HOST_FP=$("$ROOT/build/tools/mlin_eval" --numerics)
  [ "$IMG_FP" = "$HOST_FP" ] || fail "image fingerprint $IMG_FP != host build's $HOST_FP"
  log "image and host build: one numerics fingerprint ($IMG_FP)"
fi

# ---- reference: local threads inside the same image (same build, same numerics)
docker run --rm "$IMAGE" sh -c 'mlin_coordinator --config=/opt/mlin/configs/smoke.textproto \
    --run_dir=/tmp/ref --listen=127.0.0.1:0 --linger_s=0 >/dev/null 2>&1 \
    && cat /tmp/ref/metrics.jsonl && sha256sum /tmp/ref/champion.mlg' > "$TMPD/ref.txt" \
  || fail "reference run in the image"
grep '^{' "$TMPD/ref.txt" > "$TMPD/ref_metrics.jsonl"
REF_SHA=$(grep champion.mlg "$TMPD/ref.txt" | cut -d' ' -f1)
log "reference run: $(wc -l < "$TMPD/ref_metrics.jsonl") generations, champion $REF_SHA"

# ---- cluster
PORT=$(/usr/bin/python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
HTTP_PORT=$(/usr/bin/python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
export MLIN_IMAGE=$IMAGE MLIN_CONFIG=smoke MLIN_PORT=$PORT MLIN_HTTP_PORT=$HTTP_PORT MLIN_LINGER_S=600
"${COMPOSE[@]}" up -d --no-build --scale worker=3 >/dev/null 2>&1 || fail "docker-compose up"
log "cluster up: coordinator on 127.0.0.1:$PORT, 3 workers"
if [ -x "$BUILD/tools/mlinctl" ]; then
  CTL=("$BUILD/tools/mlinctl" "--coordinator=127.0.0.1:$PORT" --timeout_s=3)
else
  CTL=("${COMPOSE[@]}" exec -T coordinator mlinctl --timeout_s=3)
fi
last_generation() {
  "${CTL[@]}" status 2>/dev/null | sed -n 's/.*last generation \([0-9]*\):.*/\1/p'
}
wait_generation() {  # wait until generation $1's metrics are out
  while :; do
    deadline_check
    g=$(last_generation); [ -n "$g" ] && [ "$g" -ge "$1" ] && return 0
    sleep 0.2
  done
}
wait_generation 2
# The dashboard's port, published by compose: /metrics from the container.
/usr/bin/python3 - "$HTTP_PORT" <<'PY' || fail "the coordinator's /metrics on 127.0.0.1:$HTTP_PORT"
import sys, urllib.request
page = urllib.request.urlopen("http://127.0.0.1:%s/metrics" % sys.argv[1], timeout=5).read().decode()
line = [l for l in page.splitlines() if l.startswith("mlin_generations_completed_total ")]
assert line and float(line[0].split()[1]) >= 3, line
print("smoke: /metrics says %s" % line[0])
PY
victim=$("${COMPOSE[@]}" ps -q worker | sed -n 1p)
docker kill "$victim" >/dev/null
log "generation 2 done: killed worker ${victim:0:12}"
wait_generation 5
before=$("${COMPOSE[@]}" ps -q worker | sort)
"${COMPOSE[@]}" up -d --no-build --no-recreate --scale worker=4 >/dev/null 2>&1 || fail "scale up"
after=$("${COMPOSE[@]}" ps -q worker | sort)
added=$(comm -13 <(echo "$before") <(echo "$after") | sed -n 1p)
[ -n "$added" ] || fail "no worker was added"
NEW_IP=$(docker inspect -f '{{range .NetworkSettings.Networks}}{{.IPAddress}}{{end}}' "$added")
log "generation 5 done: added worker ${added:0:12} at $NEW_IP"

timeout $((LIMIT - (SECONDS - T0))) "${CTL[@]}" watch > "$TMPD/watch.txt" 2>&1 \
  || { cat "$TMPD/watch.txt"; fail "watch did not end cleanly"; }
tail -1 "$TMPD/watch.txt"
"${CTL[@]}" workers > "$TMPD/workers.txt"
cat "$TMPD/workers.txt"
if [ -x "$BUILD/tools/mlinctl" ]; then
  "${CTL[@]}" champion --out="$TMPD/champion.mlg" >/dev/null
else  # mlinctl ran in the container: its file is there
  "${CTL[@]}" champion --out=/tmp/champion.mlg >/dev/null
  docker cp "$("${COMPOSE[@]}" ps -q coordinator):/tmp/champion.mlg" "$TMPD/champion.mlg"
fi
docker cp "$("${COMPOSE[@]}" ps -q coordinator):/runs/smoke/metrics.jsonl" "$TMPD/metrics.jsonl"

# ---- checks
deploy/same_run.py "$TMPD/ref_metrics.jsonl" "$TMPD/metrics.jsonl" 25 smoke \
  || fail "metrics differ"
GOT_SHA=$(sha256sum "$TMPD/champion.mlg" | cut -d' ' -f1)
[ "$GOT_SHA" = "$REF_SHA" ] || fail "champion differs: $GOT_SHA vs $REF_SHA"
echo "[smoke] champion byte-identical ($GOT_SHA)"
awk -v ip="$NEW_IP:50051" '$1 == ip && $5 > 0 { found = 1 } END { exit !found }' "$TMPD/workers.txt" \
  || fail "the added worker $NEW_IP never evaluated a genome"
echo "[smoke] the added worker was used"
grep -q failed <("${COMPOSE[@]}" logs --no-color coordinator 2>&1) \
  || fail "the coordinator never noticed the killed worker"
echo "[smoke] the killed worker's failure was seen and survived"
log "passed"
