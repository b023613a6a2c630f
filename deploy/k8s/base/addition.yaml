# The addition model service: new faces for a kept mesh, streamed as generated. Stateless apart
# from its weights (baked into the image at /models), so it scales out freely; the orchestrator
# balances over every pod the headless Service resolves to.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: meshpad-addition
  labels:
    app.kubernetes.io/name: meshpad-addition
    app.kubernetes.io/component: model
spec:
  replicas: 2
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: meshpad-addition
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: meshpad-addition
        app.kubernetes.io/component: model
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      # Longer than --drain-grace-secs + --drain-timeout-secs: in-flight generations finish.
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
              app.kubernetes.io/name: meshpad-addition
      containers:
        - name: addition
          image: meshpad/addition
          command: ["/usr/local/bin/meshpad-addition"]
          args:
            - --listen=0.0.0.0:50051
            - --metrics-listen=0.0.0.0:9090
            - --models=/models
            - --threads=4
            - --max-batch=32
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
              containerPort: 50051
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
              cpu: "4"
              memory: 2Gi
            limits:
              cpu: "4"
              memory: 4Gi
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
            secretName: meshpad-addition-tls
---
# Headless: DNS answers with every ready pod's address and the orchestrator balances over them
# (a ClusterIP would pin each long-lived HTTP/2 connection to one pod).
apiVersion: v1
kind: Service
metadata:
  name: meshpad-addition
  labels:
    app.kubernetes.io/name: meshpad-addition
    app.kubernetes.io/component: model
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: meshpad-addition
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
