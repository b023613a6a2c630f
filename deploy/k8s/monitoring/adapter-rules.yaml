# prometheus-adapter configuration (its --config file; with the Helm chart, the same entries go
# under rules.custom). Each rule serves one gauge of the MeshPad model services as a per-pod
# custom metric under its own name, averaged over a minute so one scrape does not swing the
# HorizontalPodAutoscaler.
rules:
  # The addition service's batch queue: sequences waiting to join the decode batch.
  - seriesQuery: 'meshpad_queue_size{namespace!="",pod!=""}'
    resources:
      overrides:
        namespace: {resource: namespace}
        pod: {resource: pod}
    name:
      matches: ^meshpad_queue_size$
      as: meshpad_queue_size
    metricsQuery: 'sum(avg_over_time(<<.Series>>{<<.LabelMatchers>>}[1m])) by (<<.GroupBy>>)'
  # Admission control's queue: requests waiting for a place to run.
  - seriesQuery: 'meshpad_admission_waiting{namespace!="",pod!=""}'
    resources:
      overrides:
        namespace: {resource: namespace}
        pod: {resource: pod}
    name:
      matches: ^meshpad_admission_waiting$
      as: meshpad_admission_waiting
    metricsQuery: 'sum(avg_over_time(<<.Series>>{<<.LabelMatchers>>}[1m])) by (<<.GroupBy>>)'
