# The manifest goes in, one directory per sequence comes out. ReadWriteMany: the Job's pods may
# run on several nodes at once.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: meshpad-batch-data
  labels:
    app.kubernetes.io/name: meshpad-batch
    app.kubernetes.io/component: batch
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 20Gi
