# The three services, without images' tags: apply an overlay (../overlays/cpu or ../overlays/gpu).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: meshpad
labels:
  - pairs:
      app.kubernetes.io/part-of: meshpad
      app.kubernetes.io/managed-by: kustomize
    includeSelectors: false
    includeTemplates: true
resources:
  - namespace.yaml
  - addition.yaml
  - deletion.yaml
  - orchestrator.yaml
  - hpa.yaml
  - pdb.yaml
  - networkpolicy.yaml
