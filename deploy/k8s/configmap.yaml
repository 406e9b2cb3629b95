# The experiment config the coordinator runs (edit, then re-apply).
apiVersion: v1
kind: ConfigMap
metadata:
  name: mlin-config
  namespace: mlin
data:
  experiment.textproto: |
    name: "paper"
    seed: 1
    profile: PROFILE_DESCRIBED
    variant: VARIANT_MLIN
    evolution {
      population: 480
      generations: 250
    }
