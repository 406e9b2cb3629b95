# A local cluster: one coordinator and N workers (`--scale worker=N`).
#
#   cd deploy
#   docker-compose up -d --build --scale worker=3
#   ../build/tools/mlinctl watch           # or: docker-compose exec coordinator mlinctl watch
#   xdg-open http://127.0.0.1:8470/        # the live dashboard (and /metrics)
#   docker-compose up -d --no-recreate --scale worker=5    # more workers, mid-run
#   ../build/tools/mlinctl champion --out=champion.mlg
#   docker-compose down -v
#
# The coordinator finds every worker replica through the service's DNS name
# (`worker`), re-resolved every 2 s, so added workers join the run. Its run
# directory is the named volume `runs`; `--resume` makes a restarted
# coordinator continue where it stopped. MLIN_CONFIG picks configs/<name>.textproto.
version: "2.4"
services:
  worker:
    image: ${MLIN_IMAGE:-mlin:latest}
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command: ["mlin_worker", "--listen=0.0.0.0:50051", "--threads=${MLIN_WORKER_THREADS:-1}"]
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "mlinctl", "--timeout_s=2", "--coordinator=127.0.0.1:50051", "health"]
      interval: 5s
      timeout: 3s
      retries: 3
  coordinator:
    image: ${MLIN_IMAGE:-mlin:latest}
    command:
      - mlin_coordinator
      - --config=/opt/mlin/configs/${MLIN_CONFIG:-quick}.textproto
      - --run_dir=/runs/${MLIN_CONFIG:-quick}
      - --workers=worker:50051
      - --resolve_interval=2
      - --listen=0.0.0.0:50050
      - --http_listen=0.0.0.0:8470
      - --resume
      - --linger_s=${MLIN_LINGER_S:-86400}
    ports:
      - "127.0.0.1:${MLIN_PORT:-50050}:50050"
      # The dashboard and /metrics: http://127.0.0.1:8470/
      - "127.0.0.1:${MLIN_HTTP_PORT:-8470}:8470"
    volumes:
      - runs:/runs
    depends_on:
      - worker
    restart: on-failure
    healthcheck:
      test: ["CMD", "mlinctl", "--timeout_s=2", "--coordinator=127.0.0.1:50050", "health"]
      interval: 5s
      timeout: 3s
      retries: 3
volumes:
  runs: {}
