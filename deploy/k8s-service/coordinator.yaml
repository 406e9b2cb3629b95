# The coordinator's command for --serve (a list: it replaces the base's).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mlin-coordinator
  namespace: mlin
spec:
  template:
    spec:
      containers:
        - name: coordinator
          command:
            - mlin_coordinator
            - --serve
            - --runs_root=/runs/service
            - --workers=mlin-workers.mlin.svc.cluster.local:50051
            - --resolve_interval=10
            # Worker pods may take minutes to pull and start.
            - --startup_resolve_s=600
            - --listen=0.0.0.0:50050
            - --http_listen=0.0.0.0:8470
            - --threads=1
            - --max_active_runs=16
