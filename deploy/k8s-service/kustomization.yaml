# The coordinator as a service: the base (deploy/k8s/) with the coordinator
# started with --serve, hosting many runs under its volume (/runs) on the
# same workers. Runs are submitted with mlinctl (submit, sweep) through
#   kubectl -n mlin port-forward svc/mlin-coordinator 50050 8470
# and a restarted pod resumes every unfinished run. The ConfigMap's
# experiment is not used: each run brings its own config.
#   kubectl apply -k deploy/k8s-service
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../k8s
patches:
  - path: coordinator.yaml
