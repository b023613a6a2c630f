# The deletion model service: per-vertex deletion probabilities for a mesh. Stateless apart
# from its weights (baked into the image at /models), so it scales out freely; the orchestrator
# balances over every pod the headless Service resolves to.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: meshpad-deletion
  labels:
    app.kubernetes.io/name: meshpad-deletion
    app.kubernetes.io/component: model
spec:
  replicas: 2
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: meshpad-deletion
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: meshpad-deletion
        app.kubernetes.io/component: model
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      # Longer than --drain-grace-secs + --drain-timeout-secs: in-flight requests finish.
      terminationGracePeriodSeconds: 90
      automountServiceAccountToken: false
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: meshpad-deletion
      containers:
        - name: deletion
          image: meshpad/deletion
          command: ["/usr/local/bin/meshpad-deletion"]
          args:
            - --listen=0.0.0.0:50052
            - --metrics-listen=0.0.0.0:9090
            - --models=/models
            - --threads=2
            - --max-concurrent=8
            - --max-queue=32
            - --log-format=json
            - --drain-grace-secs=10
            - --drain-timeout-secs=60
            # Mutual TLS: only callers with a certificate of the internal CA (the
            # orchestrator) are served; see docs/operations.md.
            - --tls-cert=/etc/meshpad/tls/tls.crt
            - --tls-key=/etc/meshpad/tls/tls.key
            - --tls-client-ca=/etc/meshpad/tls/ca.crt
            - --health-listen=0.0.0.0:8081
          ports:
            - name: grpc
              containerPort: 50052
              protocol: TCP
            - name: metrics
              containerPort: 9090
              protocol: TCP
            - name: health
              containerPort: 8081
              protocol: TCP
          env:
            - name: RUST_LOG
              value: info
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 2Gi
          # NOT_SERVING until the weights are loaded and warmed up: up to 5 minutes.
          # Kubernetes' gRPC probes speak no TLS: they ask the plain-text health port
          # (--health-listen), which serves grpc.health.v1 and nothing else.
          startupProbe:
            grpc:
              port: 8081
            periodSeconds: 5
            failureThreshold: 60
          readinessProbe:
            grpc:
              port: 8081
            periodSeconds: 5
            failureThreshold: 1
            timeoutSeconds: 2
          livenessProbe:
            grpc:
              port: 8081
            periodSeconds: 10
            failureThreshold: 6
            timeoutSeconds: 5
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
            - name: tls
              mountPath: /etc/meshpad/tls
              readOnly: true
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
        # tls.crt, tls.key and ca.crt, as cert-manager writes them (deploy/k8s/cert-manager).
        - name: tls
          secret:
            secretName: meshpad-deletion-tls
---
# Headless: DNS answers with every ready pod's address and the orchestrator balances over them
# (a ClusterIP would pin each long-lived HTTP/2 connection to one pod).
apiVersion: v1
kind: Service
metadata:
  name: meshpad-deletion
  labels:
    app.kubernetes.io/name: meshpad-deletion
    app.kubernetes.io/component: model
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: meshpad-deletion
  ports:
    - name: grpc
      port: 50052
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
