# What the monitoring stack needs for MeshPad, for the namespace Prometheus and
# prometheus-adapter run in (here `monitoring`; the NetworkPolicies in ../base let that namespace
# reach the metrics ports):
#   - meshpad-prometheus-scrape: a scrape job for the annotated MeshPad pods, to add to
#     Prometheus's scrape_configs (it keeps the namespace and pod labels the adapter maps);
#   - meshpad-prometheus-adapter: prometheus-adapter rules serving meshpad_queue_size and
#     meshpad_admission_waiting as per-pod custom metrics (custom.metrics.k8s.io), which the
#     HorizontalPodAutoscalers in ../base scale on.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: monitoring
labels:
  - pairs:
      app.kubernetes.io/part-of: meshpad
      app.kubernetes.io/managed-by: kustomize
generatorOptions:
  disableNameSuffixHash: true
configMapGenerator:
  - name: meshpad-prometheus-scrape
    files:
      - scrape-config.yaml
  - name: meshpad-prometheus-adapter
    files:
      - config.yaml=adapter-rules.yaml
