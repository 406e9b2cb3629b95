# The coordinator: one replica with a persistent volume for its run
# directory, always started with --resume so a rescheduled pod continues the
# run exactly from its last checkpoint.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: mlin-runs
  namespace: mlin
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 2Gi
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mlin-coordinator
  namespace: mlin
spec:
  replicas: 1
  strategy:
    type: Recreate   # never two coordinators on one run directory
  selector:
    matchLabels:
      app: mlin-coordinator
  template:
    metadata:
      labels:
        app: mlin-coordinator
      annotations:
        # Prometheus's kubernetes_sd "pod" role, the common relabelling.
        prometheus.io/scrape: "true"
        prometheus.io/port: "8470"
        prometheus.io/path: /metrics
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: coordinator
          image: mlin:latest
          imagePullPolicy: IfNotPresent
          command:
            - mlin_coordinator
            - --config=/etc/mlin/experiment.textproto
            - --run_dir=/runs/paper
            - --workers=mlin-workers.mlin.svc.cluster.local:50051
            - --resolve_interval=10
            # Worker pods may take minutes to pull and start: wait for the
            # headless Service's name that long before giving up.
            - --startup_resolve_s=600
            - --listen=0.0.0.0:50050
            # Dashboard, JSON API and /metrics: plain HTTP inside the
            # cluster (kubectl port-forward for a browser).
            - --http_listen=0.0.0.0:8470
            - --resume
            - --threads=1
            - --linger_s=86400
          ports:
            - containerPort: 50050
              name: grpc
            - containerPort: 8470
              name: http
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              memory: 1Gi
          volumeMounts:
            - name: runs
              mountPath: /runs
            - name: config
              mountPath: /etc/mlin
          # Kubernetes' own gRPC health probes (>= 1.24; plaintext only: the
          # mTLS overlay, deploy/k8s-mtls/, uses exec probes instead). The
          # startup probe covers a resume: loading the checkpoint and waiting
          # up to --startup_resolve_s for the workers' name.
          startupProbe:
            grpc:
              port: 50050
            periodSeconds: 10
            failureThreshold: 70
          readinessProbe:
            grpc:
              port: 50050
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50050
            periodSeconds: 20
            failureThreshold: 3
      volumes:
        - name: runs
          persistentVolumeClaim:
            claimName: mlin-runs
        - name: config
          configMap:
            name: mlin-config
---
apiVersion: v1
kind: Service
metadata:
  name: mlin-coordinator
  namespace: mlin
spec:
  selector:
    app: mlin-coordinator
  ports:
    - name: grpc
      port: 50050
      targetPort: 50050
    - name: http
      port: 8470
      targetPort: 8470
