# The service on Docker swarm: one coordinator hosting many runs
# (mlin_coordinator --serve) and a replicated worker service.
#
#   docker swarm init --advertise-addr 127.0.0.1     # once, on a manager
#   MLIN_IMAGE=mlin:latest docker stack deploy -c deploy/stack.yml mlin
#   docker exec "$(docker ps -q -f label=com.docker.swarm.service.name=mlin_coordinator)" \
#       mlinctl sweep --config=/opt/mlin/configs/smoke.textproto --seeds=1-3
#   docker service scale mlin_worker=8                 # more workers, mid-run
#   docker service update --image mlin:NEW mlin_worker # roll the workers
#   docker stack rm mlin
#
# The coordinator finds every worker task through `tasks.worker` (one DNS
# address per task, re-resolved every 2 s, so tasks added, replaced or
# rolled join the runs). Its runs root is the volume `runs`: a coordinator
# task that dies is restarted and resumes every unfinished run from there.
# Workers roll one task at a time, the new one started first.
version: "3.8"
services:
  worker:
    image: ${MLIN_IMAGE:-mlin:latest}
    command: ["mlin_worker", "--listen=0.0.0.0:50051", "--threads=${MLIN_WORKER_THREADS:-1}"]
    deploy:
      replicas: ${MLIN_WORKERS:-3}
      update_config:
        parallelism: 1
        delay: 1s
        order: start-first
      restart_policy:
        condition: any
        delay: 1s
  coordinator:
    image: ${MLIN_IMAGE:-mlin:latest}
    command:
      - mlin_coordinator
      - --serve
      - --runs_root=/runs
      - --workers=tasks.worker:50051
      - --resolve_interval=2
      - --listen=0.0.0.0:50050
    volumes:
      - runs:/runs
    deploy:
      replicas: 1
      restart_policy:
        condition: any
        delay: 1s
volumes:
  runs: {}
