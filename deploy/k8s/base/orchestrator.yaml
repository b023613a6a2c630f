# The orchestrator: the public meshpad.v1.Orchestrator API. Owns no state between calls; it
# reaches the model services through their headless Services and balances over their pods.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: meshpad-orchestrator
  labels:
    app.kubernetes.io/name: meshpad-orchestrator
    app.kubernetes.io/component: api
spec:
  replicas: 2
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: meshpad-orchestrator
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: meshpad-orchestrator
        app.kubernetes.io/component: api
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      # Longer than --drain-grace-secs + --drain-timeout-secs.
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
              app.kubernetes.io/name: meshpad-orchestrator
      containers:
        - name: orchestrator
          image: meshpad/orchestrator
          command: ["/usr/local/bin/meshpad-orchestrator"]
          args:
            - --listen=0.0.0.0:50050
            - --metrics-listen=0.0.0.0:9090
            # Headless Services: every ready pod's address is used.
            - --addition=https://meshpad-addition:50051
            - --deletion=https://meshpad-deletion:50052
            # The library baked into the image: its items are generation candidates and the
            # shipped reranking reads its shapes. A studio's own library: mount it and point
            # --library at its file (deploy/README.md).
            - --library=/models/library/library.safetensors
            # To the model services: verify them against the internal CA and present the
            # orchestrator's certificate (mutual TLS).
            - --tls-ca=/etc/meshpad/tls/ca.crt
            - --tls-client-cert=/etc/meshpad/tls/tls.crt
            - --tls-client-key=/etc/meshpad/tls/tls.key
            # To clients: TLS with the same certificate; a bearer token from the tenants file
            # or a certificate of the client CA names the tenant.
            - --tls-cert=/etc/meshpad/tls/tls.crt
            - --tls-key=/etc/meshpad/tls/tls.key
            - --tls-client-ca=/etc/meshpad/client-ca/ca.crt
            - --tenants=/etc/meshpad/tenants/tenants
            - --interactive-reserve=8
            - --health-listen=0.0.0.0:8081
            - --max-concurrent=32
            - --max-queue=128
            - --log-format=json
            - --drain-grace-secs=5
            - --drain-timeout-secs=60
          ports:
            - name: grpc
              containerPort: 50050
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
              cpu: "1"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
          # Serving once both model services serve; not ready while either is down.
          # Kubernetes' gRPC probes speak no TLS: the plain-text health port.
          readinessProbe:
            grpc:
              port: 8081
            periodSeconds: 5
            failureThreshold: 1
            timeoutSeconds: 2
          # Its health follows the model services', so a gRPC liveness probe would restart it
          # whenever they are down, which cures nothing: liveness only asks that it accepts
          # connections.
          livenessProbe:
            tcpSocket:
              port: 50050
            periodSeconds: 10
            failureThreshold: 3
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
            - name: client-ca
              mountPath: /etc/meshpad/client-ca
              readOnly: true
            # A directory mount, not subPath: the kubelet swaps a changed Secret in and the
            # orchestrator reads the file again (revoking a token needs no restart).
            - name: tenants
              mountPath: /etc/meshpad/tenants
              readOnly: true
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
        - name: tls
          secret:
            secretName: meshpad-orchestrator-tls
        # ca.crt: the CA of the clients' certificates (may be the same as the internal CA).
        - name: client-ca
          secret:
            secretName: meshpad-client-ca
            # Only the CA's certificate: its key stays where client certificates are signed.
            items:
              - key: ca.crt
                path: ca.crt
        # tenants: token hashes and tenants' limits (docs/operations.md).
        - name: tenants
          secret:
            secretName: meshpad-tenants
---
apiVersion: v1
kind: Service
metadata:
  name: meshpad-orchestrator
  labels:
    app.kubernetes.io/name: meshpad-orchestrator
    app.kubernetes.io/component: api
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: meshpad-orchestrator
  ports:
    - name: grpc
      port: 50050
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
