# Workers: a Deployment behind a headless Service. The coordinator's
# --workers is the Service's DNS name; a headless Service resolves to every
# ready pod's address, re-resolved while the run goes on, so scaling the
# Deployment adds or removes workers mid-run.
#
# Resources (measured, docs/DEPLOY.md): one evaluation thread is one core and
# ~31 MB resident at SPEC's defaults; 2 threads per pod.
apiVersion: v1
kind: Service
metadata:
  name: mlin-workers
  namespace: mlin
spec:
  clusterIP: None
  selector:
    app: mlin-worker
  ports:
    - name: grpc
      port: 50051
      targetPort: 50051
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mlin-worker
  namespace: mlin
spec:
  replicas: 4
  selector:
    matchLabels:
      app: mlin-worker
  template:
    metadata:
      labels:
        app: mlin-worker
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8471"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 40
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001   # the mTLS overlay's Secret files are group-readable
      containers:
        - name: worker
          image: mlin:latest
          imagePullPolicy: IfNotPresent
          command: ["mlin_worker", "--listen=0.0.0.0:50051", "--threads=2",
                    "--lineage_cache_mb=64", "--shutdown_grace_s=30",
                    "--http_listen=0.0.0.0:8471"]
          ports:
            - containerPort: 50051
              name: grpc
            - containerPort: 8471
              name: http
          resources:
            requests:
              cpu: "2"
              memory: 128Mi
            limits:
              cpu: "2"
              # docs/DEPLOY.md: a 2-thread worker stays under 256 MiB even
              # when flooded (admission control + resource quota), plus its
              # 64 MiB lineage cache.
              memory: 384Mi
          # Kubernetes' gRPC health probes (>= 1.24; plaintext only: the
          # mTLS overlay, deploy/k8s-mtls/, uses exec probes instead). A
          # draining worker (SIGTERM) says NOT_SERVING and leaves the
          # Service's endpoints.
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 20
            failureThreshold: 3
