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
            # The engine's Vulkan backend; the services do not read this yet and run the CPU
            # kernels until it lands (tests/tests/deploy.rs lists it as pending).
            - name: MESHPAD_BACKEND
              value: vulkan
            - name: NVIDIA_DRIVER_CAPABILITIES
              value: compute,graphics,utility
          resources:
            limits:
              nvidia.com/gpu: 1
