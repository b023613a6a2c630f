# Voluntary disruptions (node drains, upgrades) take one pod of each service at a time.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: meshpad-addition
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: meshpad-addition
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: meshpad-deletion
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: meshpad-deletion
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: meshpad-orchestrator
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: meshpad-orchestrator
