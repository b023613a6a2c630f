# Prometheus scrape_configs entry: the pods in namespace meshpad annotated
# prometheus.io/scrape=true, on the port and path their annotations name.
- job_name: meshpad-pods
  kubernetes_sd_configs:
    - role: pod
      namespaces:
        names: [meshpad]
  relabel_configs:
    - source_labels: [__meta_kubernetes_pod_annotation_prometheus_io_scrape]
      action: keep
      regex: "true"
    - source_labels: [__meta_kubernetes_pod_phase]
      action: drop
      regex: (Pending|Succeeded|Failed)
    - source_labels: [__meta_kubernetes_pod_annotation_prometheus_io_path]
      action: replace
      target_label: __metrics_path__
      regex: (.+)
    - source_labels: [__address__, __meta_kubernetes_pod_annotation_prometheus_io_port]
      action: replace
      regex: ([^:]+)(?::\d+)?;(\d+)
      replacement: $1:$2
      target_label: __address__
    - source_labels: [__meta_kubernetes_namespace]
      target_label: namespace
    - source_labels: [__meta_kubernetes_pod_name]
      target_label: pod
    - source_labels: [__meta_kubernetes_pod_label_app_kubernetes_io_name]
      target_label: app
