#!/usr/bin/env bash
# The service on a real orchestrator: deploy/stack.yml on a one-node Docker
# swarm, tested end to end:
#  1. a Docker daemon and the image (deploy/docker_env.sh); swarm mode on
#     127.0.0.1 (no port is published: every command runs in a container);
#  2. the stack: the --serve coordinator and 3 worker replicas;
#  3. a sweep of configs/smoke.textproto over 2 seeds, submitted with mlinctl
#     in the coordinator's container;
#  4. mid-sweep: the workers scaled down to 1 and up to 3 again; the worker
#     image rolled to another tag (docker service update --image, one task
#     at a time); a worker task killed (swarm replaces it); the
#     coordinator's task killed (swarm restarts it, and the service resumes
#     every run from its volume);
#  5. every run must equal the same config run alone on local threads in the
#     image: metrics but for their volatile fields, and the champion's bytes.
# Exits 77 (skipped), saying so, only if the engine cannot be installed or
# started. Bounded: MLIN_SWARM_LIMIT_S.
#
#   deploy/swarm_test.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
LIMIT=${MLIN_SWARM_LIMIT_S:-900}
CACHE=${MLIN_CACHE_DIR:-/var/cache/mlin}
IMAGE=${MLIN_SWARM_IMAGE:-mlin:smoke}
ROLLED=mlin:swarm-rolled
STACK=mlinswarm$$
SEEDS=(1 2)
T0=$SECONDS
log() { echo "[swarm +$((SECONDS - T0))s] $*"; }
fail() { echo "[swarm] FAILED: $*" >&2; exit 1; }
skip() { echo "[swarm] SKIPPED: $*" >&2; exit 77; }
deadline_check() { [ $((SECONDS - T0)) -lt "$LIMIT" ] || fail "over the ${LIMIT}s limit"; }

. "$ROOT/deploy/docker_env.sh"
TMPD=$(mktemp -d /tmp/mlin-swarm.XXXXXX)
SWARM_STARTED=""
cleanup() {
  rc=$?
  if [ $rc -ne 0 ] && [ $rc -ne 77 ] && [ -n "$SWARM_STARTED" ]; then
    echo "---- service logs (failure)"
    docker service logs --no-task-ids --tail=60 "${STACK}_coordinator" 2>&1 || true
    docker service ps --no-trunc "${STACK}_worker" "${STACK}_coordinator" 2>&1 || true
  fi
  if [ -n "$SWARM_STARTED" ]; then
    docker stack rm "$STACK" >/dev/null 2>&1 || true
    for _ in $(seq 1 60); do
      [ -z "$(docker ps -q -f label=com.docker.stack.namespace=$STACK)" ] && break
      sleep 0.5
    done
    docker volume rm "${STACK}_runs" >/dev/null 2>&1 || true
    docker swarm leave --force >/dev/null 2>&1 || true
  fi
  docker_daemon_stop
  rm -rf "$TMPD"
  exit $rc
}
trap cleanup EXIT

# ---- engine (or a skip), base image, image
docker_tools || skip "the Docker engine cannot be installed"
docker_daemon || skip "the Docker daemon cannot be started"
docker_base_image
docker_image "$IMAGE"
docker tag "$IMAGE" "$ROLLED"
log "image $IMAGE built (and tagged $ROLLED for the roll)"
if [ "$(docker info --format '{{.Swarm.LocalNodeState}}')" = active ]; then
  # A daemon this test started carries a swarm only as state left in its
  # data root by an earlier run that died: left here. Someone else's daemon
  # in a swarm is not this test's to change.
  [ -n "${DOCKERD_PID:-}" ] || fail "the running Docker daemon is in a swarm: the test makes and leaves its own (stop that daemon, or run this where none runs)"
  log "leaving the swarm an earlier run left in the daemon's state"
  docker swarm leave --force >/dev/null 2>&1 || fail "docker swarm leave"
fi
docker swarm init --advertise-addr 127.0.0.1 >/dev/null 2>&1 || skip "swarm mode cannot start"
SWARM_STARTED=1
MLIN_IMAGE=$IMAGE MLIN_WORKERS=3 docker stack deploy -c deploy/stack.yml "$STACK" \
  >/dev/null 2>&1 || fail "docker stack deploy"
log "stack $STACK deployed: the service and 3 workers"

coordinator() {  # the coordinator task's container now ("" while none runs)
  docker ps -q -f "label=com.docker.swarm.service.name=${STACK}_coordinator" | sed -n 1p
}
ctl() {  # mlinctl in the coordinator's container
  local c; c=$(coordinator)
  [ -n "$c" ] || return 1
  docker exec "$c" mlinctl --timeout_s=5 "$@"
}
running_workers() {
  docker service ps -q -f desired-state=running "${STACK}_worker" 2>/dev/null | wc -l
}
# `mlinctl runs` as "name state generation" lines.
runs() { ctl runs 2>/dev/null | awk 'NR > 1 { split($3, g, "/"); print $1, $2, g[1] }'; }
wait_until() {  # wait_until WHAT COMMAND...: until COMMAND succeeds
  local what=$1; shift
  until "$@"; do deadline_check; sleep 0.5; done
  log "$what"
}
any_run_at() { runs | awk -v g="$1" '$3 >= g { found = 1 } END { exit !found }'; }
all_finished() {
  local out; out=$(runs)
  [ "$(echo "$out" | grep -c ' finished ')" -eq ${#SEEDS[@]} ]
}

service_up() { ctl runs >/dev/null 2>&1; }
wait_until "the service answers" service_up
seeds=$(IFS=,; echo "${SEEDS[*]}")
ctl sweep --config=/opt/mlin/configs/smoke.textproto --seeds="$seeds" > "$TMPD/sweep.txt" \
  || { cat "$TMPD/sweep.txt"; fail "mlinctl sweep"; }
log "submitted: $(grep -c submitted "$TMPD/sweep.txt") runs"

wait_until "a run reached generation 2" any_run_at 2
docker service scale -d "${STACK}_worker=1" >/dev/null
wait_until "workers scaled down to 1" sh -c "[ \$(docker service ps -q -f desired-state=running ${STACK}_worker | wc -l) -eq 1 ]"
wait_until "a run reached generation 4" any_run_at 4
docker service scale -d "${STACK}_worker=3" >/dev/null
wait_until "workers scaled up to 3" sh -c "[ \$(docker service ps -q -f desired-state=running ${STACK}_worker | wc -l) -eq 3 ]"
docker service update -d --image "$ROLLED" "${STACK}_worker" >/dev/null 2>&1 \
  || fail "docker service update --image"
rolled() {
  [ "$(docker service inspect -f '{{.UpdateStatus.State}}' "${STACK}_worker" 2>/dev/null)" = completed ]
}
wait_until "the workers rolled to $ROLLED" rolled
victim=$(docker ps -q -f "label=com.docker.swarm.service.name=${STACK}_worker" | sed -n 1p)
[ -n "$victim" ] || fail "no worker task to kill"
docker kill "$victim" >/dev/null
log "killed worker task ${victim:0:12}"
wait_until "swarm replaced it" sh -c "[ \$(docker ps -q -f label=com.docker.swarm.service.name=${STACK}_worker | wc -l) -eq 3 ]"
if all_finished; then fail "the sweep ended before the coordinator could be killed"; fi
old=$(coordinator)
docker kill "$old" >/dev/null
log "killed the coordinator's task ${old:0:12}"
new_coordinator() { local c; c=$(coordinator); [ -n "$c" ] && [ "$c" != "$old" ]; }
wait_until "swarm restarted the coordinator" new_coordinator
wait_until "every run finished" all_finished
runs
c=$(coordinator)
docker logs "$c" 2>&1 | grep -q "resumed" || fail "the restarted service resumed no run"

# ---- checks: each run against its config run alone on local threads
mkdir -p "$TMPD/ref"
chmod 777 "$TMPD/ref"
for s in "${SEEDS[@]}"; do
  r=smoke_s$s
  mkdir -p "$TMPD/$r"
  for f in config.textproto metrics.jsonl champion.mlg; do
    docker cp "$c:/runs/$r/$f" "$TMPD/$r/$f" >/dev/null || fail "copy $r/$f"
  done
  cp "$TMPD/$r/config.textproto" "$TMPD/ref/$r.textproto"
  chmod 644 "$TMPD/ref/$r.textproto"
  docker run --rm -v "$TMPD/ref:/ref" "$IMAGE" sh -c "mlin_coordinator \
      --config=/ref/$r.textproto --run_dir=/tmp/ref --listen=127.0.0.1:0 --http_listen= \
      --linger_s=0 >/dev/null 2>&1 && cat /tmp/ref/metrics.jsonl && sha256sum \
      /tmp/ref/champion.mlg" > "$TMPD/$r.ref.txt" || fail "the reference run of $r"
  grep '^{' "$TMPD/$r.ref.txt" > "$TMPD/$r.ref.jsonl"
  want=$(grep champion.mlg "$TMPD/$r.ref.txt" | cut -d' ' -f1)
  got=$(sha256sum "$TMPD/$r/champion.mlg" | cut -d' ' -f1)
  [ "$got" = "$want" ] || fail "$r: champion $got, alone $want"
  deploy/same_run.py "$TMPD/$r.ref.jsonl" "$TMPD/$r/metrics.jsonl" 25 "$r" \
    || fail "$r: metrics differ"
  echo "[swarm] $r: champion byte-identical ($got)"
done
log "passed"
