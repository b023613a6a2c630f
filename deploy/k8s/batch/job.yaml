# One pod per shard: the pod with index I (JOB_COMPLETION_INDEX, set by Kubernetes for an
# Indexed Job) replays the sequences of shard I of MESHPAD_SHARDS, which must equal completions.
# Sequences already written under /data/out are skipped, so a retried index redoes only what
# it had not finished.
#
# meshpad batch exits 2 for bad input (the manifest or a sequence in it: retrying cannot help),
# 3 when the server is unavailable or overloaded, 1 for other failures. Exit 2 fails the index
# at once; 3 and 1 are retried up to backoffLimitPerIndex times; evicted or preempted pods
# (DisruptionTarget) are retried without counting.
apiVersion: batch/v1
kind: Job
metadata:
  name: meshpad-batch
  labels:
    app.kubernetes.io/name: meshpad-batch
    app.kubernetes.io/component: batch
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 4
  backoffLimitPerIndex: 4
  maxFailedIndexes: 2
  ttlSecondsAfterFinished: 604800
  podFailurePolicy:
    rules:
      - action: FailIndex
        onExitCodes:
          containerName: batch
          operator: In
          values: [2]
      - action: Ignore
        onPodConditions:
          - type: DisruptionTarget
            status: "True"
  template:
    metadata:
      labels:
        app.kubernetes.io/name: meshpad-batch
        app.kubernetes.io/component: batch
    spec:
      restartPolicy: Never
      automountServiceAccountToken: false
      enableServiceLinks: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: batch
          image: meshpad/cli
          command: ["/usr/local/bin/meshpad"]
          args:
            - batch
            - /data/manifest.jsonl
            - --server=https://meshpad-orchestrator:50050
            - --tls-ca=/etc/meshpad/tls/ca.crt
            - --out=/data/out
            - --concurrency=4
          env:
            - name: MESHPAD_SHARDS
              value: "8"
            - name: RUST_LOG
              value: info
            # The batch tenant's token (its line in the tenants file says batch-only).
            - name: MESHPAD_TOKEN
              valueFrom:
                secretKeyRef:
                  name: meshpad-batch-token
                  key: token
          resources:
            requests:
              cpu: 250m
              memory: 256Mi
            limits:
              cpu: "1"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /data
            - name: tmp
              mountPath: /tmp
            - name: tls
              mountPath: /etc/meshpad/tls
              readOnly: true
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: meshpad-batch-data
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
        # Only ca.crt is used: the CA that signed the orchestrator's certificate.
        - name: tls
          secret:
            secretName: meshpad-orchestrator-tls
            items:
              - key: ca.crt
                path: ca.crt
