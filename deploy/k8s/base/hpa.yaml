# The model services scale on their queue depth (per-pod custom metrics served by
# prometheus-adapter, see ../monitoring), with CPU utilisation beside it: the HPA takes the
# largest proposal, and while the custom metric cannot be read it still scales up on CPU.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: meshpad-addition
  labels:
    app.kubernetes.io/name: meshpad-addition
    app.kubernetes.io/component: model
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: meshpad-addition
  minReplicas: 2
  maxReplicas: 10
  metrics:
    # Sequences waiting to join the decode batch, averaged over the pods.
    - type: Pods
      pods:
        metric:
          name: meshpad_queue_size
        target:
          type: AverageValue
          averageValue: "16"
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 80
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 30
      selectPolicy: Max
      policies:
        - type: Pods
          value: 2
          periodSeconds: 60
        - type: Percent
          value: 100
          periodSeconds: 60
    # Model pods take a while to load and warm up: give a burst time to pass first.
    scaleDown:
      stabilizationWindowSeconds: 300
      selectPolicy: Min
      policies:
        - type: Pods
          value: 1
          periodSeconds: 120
---
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: meshpad-deletion
  labels:
    app.kubernetes.io/name: meshpad-deletion
    app.kubernetes.io/component: model
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: meshpad-deletion
  minReplicas: 2
  maxReplicas: 6
  metrics:
    # Requests waiting for admission (--max-concurrent are running), averaged over the pods.
    - type: Pods
      pods:
        metric:
          name: meshpad_admission_waiting
        target:
          type: AverageValue
          averageValue: "4"
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 80
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 30
      selectPolicy: Max
      policies:
        - type: Pods
          value: 2
          periodSeconds: 60
        - type: Percent
          value: 100
          periodSeconds: 60
    scaleDown:
      stabilizationWindowSeconds: 300
      selectPolicy: Min
      policies:
        - type: Pods
          value: 1
          periodSeconds: 120
