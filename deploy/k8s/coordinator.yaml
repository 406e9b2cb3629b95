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
            - --resume
            - --threads=1
            - --linger_s=86400
          ports:
            - containerPort: 50050
              name: grpc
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
          readinessProbe:
            exec:
              command: ["mlinctl", "--timeout_s=2", "--coordinator=127.0.0.1:50050", "health"]
            periodSeconds: 5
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
