# The model services on NVIDIA GPU nodes (the NVIDIA device plugin and container toolkit
# installed): one GPU per pod, the gpu images (Vulkan through the NVIDIA driver), the Vulkan
# backend. The orchestrator does no model work and stays on CPU nodes with the cpu image.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
labels:
  - pairs:
      app.kubernetes.io/version: 0.1.0
    includeSelectors: false
    includeTemplates: true
images:
  - name: meshpad/addition
    newTag: 0.1.0-gpu
  - name: meshpad/deletion
    newTag: 0.1.0-gpu
  - name: meshpad/orchestrator
    newTag: 0.1.0-cpu
patches:
  - path: gpu-addition.yaml
  - path: gpu-deletion.yaml
