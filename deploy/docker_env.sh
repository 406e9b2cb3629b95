# Sourced by deploy/smoke_test.sh and deploy/swarm_test.sh: the Docker tools,
# a daemon (started here if none answers), the debian:bookworm-slim base
# (pulled, or debootstrapped and imported, cached in $CACHE) and the image
# from deploy/Dockerfile. The caller sets TMPD, CACHE and defines log and
# fail; docker_daemon sets DOCKERD_PID (empty when a daemon already ran)
# and, when it starts one, DOCKER_HOST.

# Installs what is missing of docker.io, docker-compose, debootstrap; fails
# (returns 1) if apt cannot.
docker_tools() {
  local missing=()
  command -v dockerd >/dev/null || missing+=(docker.io)
  command -v docker-compose >/dev/null || missing+=(docker-compose)
  command -v debootstrap >/dev/null || missing+=(debootstrap)
  [ ${#missing[@]} -eq 0 ] && return 0
  log "installing ${missing[*]}"
  DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 install -y -q \
    "${missing[@]}" >/dev/null
}

# A daemon that answers; returns 1 (its log printed) if one cannot start.
docker_daemon() {
  DOCKERD_PID=""
  docker info >/dev/null 2>&1 && return 0
  log "starting dockerd"
  dockerd --host "unix://$TMPD/docker.sock" --pidfile "$TMPD/docker.pid" \
    --exec-root "$TMPD/exec" >"$TMPD/dockerd.log" 2>&1 &
  DOCKERD_PID=$!
  export DOCKER_HOST="unix://$TMPD/docker.sock"
  for _ in $(seq 1 120); do docker info >/dev/null 2>&1 && return 0; sleep 0.5; done
  cat "$TMPD/dockerd.log"
  return 1
}

# Stops the daemon docker_daemon started (none: nothing).
docker_daemon_stop() {
  if [ -n "${DOCKERD_PID:-}" ]; then
    kill "$DOCKERD_PID" 2>/dev/null || true
    wait "$DOCKERD_PID" 2>/dev/null || true
  fi
}

docker_base_image() {
  docker image inspect debian:bookworm-slim >/dev/null 2>&1 && return 0
  timeout 30 docker pull -q debian:bookworm-slim >/dev/null 2>&1 && return 0
  mkdir -p "$CACHE"
  if [ ! -f "$CACHE/bookworm-minbase.tar" ]; then
    log "debootstrap bookworm (cached in $CACHE)"
    debootstrap --variant=minbase bookworm "$TMPD/rootfs" http://deb.debian.org/debian \
      >"$TMPD/debootstrap.log" 2>&1 || { tail -20 "$TMPD/debootstrap.log"; fail "debootstrap"; }
    tar -C "$TMPD/rootfs" -c . > "$CACHE/bookworm-minbase.tar.tmp"
    mv "$CACHE/bookworm-minbase.tar.tmp" "$CACHE/bookworm-minbase.tar"
    rm -rf "$TMPD/rootfs"
  fi
  docker import "$CACHE/bookworm-minbase.tar" debian:bookworm-slim >/dev/null
}

# docker_image TAG: the image from deploy/Dockerfile (the legacy builder:
# no BuildKit here); the layer cache makes a second build of one tree quick.
docker_image() {
  DOCKER_BUILDKIT=0 docker build -q -t "$1" -f deploy/Dockerfile . >"$TMPD/build.log" 2>&1 \
    || { tail -40 "$TMPD/build.log"; fail "docker build"; }
}
