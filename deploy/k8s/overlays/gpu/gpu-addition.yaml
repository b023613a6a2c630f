# The addition service on an NVIDIA GPU node.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: meshpad-addition
spec:
  template:
    spec:
      nodeSelector:
        nvidia.com/gpu.present: "true"
      tolerations:
        - key: nvidia.com/gpu
          operator: Exists
          effect: NoSchedule
      containers:
        - name: addition
          env:
            - name: NVIDIA_DRIVER_CAPABILITIES
              value: compute,graphics,utility
          resources:
            limits:
              nvidia.com/gpu: 1
