# A batch run: the edit sequences of /data/manifest.jsonl (on the meshpad-batch-data claim)
# replayed through the orchestrator of an overlay applied beforehand, sharded over an Indexed
# Job. Applied on its own: a Job runs once and its pod template cannot be changed in place.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: meshpad
labels:
  - pairs:
      app.kubernetes.io/part-of: meshpad
      app.kubernetes.io/managed-by: kustomize
      app.kubernetes.io/version: 0.1.0
    includeSelectors: false
    includeTemplates: true
resources:
  - pvc.yaml
  - job.yaml
images:
  - name: meshpad/cli
    newTag: 0.1.0-cpu
