# Only orchestrator pods reach the model services' gRPC ports; Prometheus (in the namespace
# labelled kubernetes.io/metadata.name=monitoring) reaches every metrics port. The orchestrator's
# gRPC port is the public API and open to any client in the cluster.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: meshpad-addition
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: meshpad-addition
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: meshpad-orchestrator
      ports:
        - port: 50051
          protocol: TCP
    - from:
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: monitoring
      ports:
        - port: metrics
          protocol: TCP
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: meshpad-deletion
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: meshpad-deletion
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: meshpad-orchestrator
      ports:
        - port: 50052
          protocol: TCP
    - from:
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: monitoring
      ports:
        - port: metrics
          protocol: TCP
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: meshpad-orchestrator
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: meshpad-orchestrator
  policyTypes: [Ingress]
  ingress:
    - ports:
        - port: grpc
          protocol: TCP
    - from:
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: monitoring
      ports:
        - port: metrics
          protocol: TCP
