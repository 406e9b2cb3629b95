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
            - --config=/etc/mlin/experiment.textproto
            - --run_dir=/runs/paper
            - --workers=mlin-workers.mlin.svc.cluster.local:50051
            - --resolve_interval=10
            - --startup_resolve_s=600
            - --listen=0.0.0.0:50050
            - --http_listen=0.0.0.0:8470
            - --resume
            - --threads=1
            - --linger_s=86400
            - --tls_cert=/etc/mlin-tls/node.crt
            - --tls_key=/etc/mlin-tls/node.key
            - --tls_ca=/etc/mlin-tls/ca.crt
          volumeMounts:
            - name: tls
              mountPath: /etc/mlin-tls
              readOnly: true
          startupProbe:
            grpc: null
            exec:
              command: ["mlinctl", "--timeout_s=2", "--coordinator=127.0.0.1:50050",
                        "--tls_cert=/etc/mlin-tls/node.crt", "--tls_key=/etc/mlin-tls/node.key",
                        "--tls_ca=/etc/mlin-tls/ca.crt", "health"]
            timeoutSeconds: 3
          readinessProbe:
            grpc: null
            exec:
              command: ["mlinctl", "--timeout_s=2", "--coordinator=127.0.0.1:50050",
                        "--tls_cert=/etc/mlin-tls/node.crt", "--tls_key=/etc/mlin-tls/node.key",
                        "--tls_ca=/etc/mlin-tls/ca.crt", "health"]
            timeoutSeconds: 3
          livenessProbe:
            grpc: null
            exec:
              command: ["mlinctl", "--timeout_s=2", "--coordinator=127.0.0.1:50050",
                        "--tls_cert=/etc/mlin-tls/node.crt", "--tls_key=/etc/mlin-tls/node.key",
                        "--tls_ca=/etc/mlin-tls/ca.crt", "health"]
            timeoutSeconds: 3
      volumes:
        - name: tls
          secret:
            secretName: mlin-tls
            defaultMode: 0440
