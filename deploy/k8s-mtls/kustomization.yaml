# Mutual TLS: the base (deploy/k8s/) with every process started with
# --tls_cert/--tls_key/--tls_ca from the Secret `mlin-tls` (make it from
# deploy/make_certs.sh's output:
#   kubectl -n mlin create secret generic mlin-tls \
#     --from-file=node.crt=DIR/node.crt --from-file=node.key=DIR/node.key \
#     --from-file=ca.crt=DIR/ca.crt
# ), and exec probes (`mlinctl health` with the same certificates): the
# kubelet's gRPC probe speaks no TLS. The HTTP ports stay plain HTTP inside
# the cluster (docs/DEPLOY.md).
#   kubectl apply -k deploy/k8s-mtls
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../k8s
patches:
  - path: coordinator.yaml
  - path: workers.yaml
