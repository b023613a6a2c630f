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
            # Vulkan or nothing: a pod that cannot open the GPU fails its start (and says
            # why) instead of serving from the CPU of a node sized for a GPU.
            - name: MESHPAD_BACKEND
              value: vulkan
          resources:
            limits:
              nvidia.com/gpu: 1
