apiVersion: apps/v1
kind: Deployment
metadata:
  name: mlin-worker
  namespace: mlin
spec:
  template:
    spec:
      containers:
        - name: worker
          command: ["mlin_worker", "--listen=0.0.0.0:50051", "--threads=2",
                    "--lineage_cache_mb=64", "--shutdown_grace_s=30",
                    "--http_listen=0.0.0.0:8471",
                    "--tls_cert=/etc/mlin-tls/node.crt", "--tls_key=/etc/mlin-tls/node.key",
                    "--tls_ca=/etc/mlin-tls/ca.crt"]
          volumeMounts:
            - name: tls
              mountPath: /etc/mlin-tls
              readOnly: true
          readinessProbe:
            grpc: null
            exec:
              command: ["mlinctl", "--timeout_s=2", "--coordinator=127.0.0.1:50051",
                        "--tls_cert=/etc/mlin-tls/node.crt", "--tls_key=/etc/mlin-tls/node.key",
                        "--tls_ca=/etc/mlin-tls/ca.crt", "health"]
            timeoutSeconds: 3
          livenessProbe:
            grpc: null
            exec:
              command: ["mlinctl", "--timeout_s=2", "--coordinator=127.0.0.1:50051",
                        "--tls_cert=/etc/mlin-tls/node.crt", "--tls_key=/etc/mlin-tls/node.key",
                        "--tls_ca=/etc/mlin-tls/ca.crt", "health"]
            timeoutSeconds: 3
      volumes:
        - name: tls
          secret:
            secretName: mlin-tls
            defaultMode: 0440
