# The services on CPU nodes: the engine's CPU kernels (picked at run time), images with Mesa's
# lavapipe as their Vulkan device.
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
    newTag: 0.1.0-cpu
  - name: meshpad/deletion
    newTag: 0.1.0-cpu
  - name: meshpad/orchestrator
    newTag: 0.1.0-cpu
