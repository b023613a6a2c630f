# The certificates the base manifests mount, made by cert-manager (https://cert-manager.io,
# installed in the cluster): apply this file before an overlay,
#
#   kubectl apply -f deploy/k8s/cert-manager/certificates.yaml
#
# It is no kustomization on purpose: the overlays render without cert-manager's CRDs, and a
# cluster that makes its certificates another way only has to provide Secrets of the same
# names holding tls.crt, tls.key and ca.crt. cert-manager renews each certificate before it
# expires and rewrites its Secret; the kubelet swaps the new files in, and a rollout restart
# (docs/operations.md) makes the services read them.
#
# A self-signed root makes two CAs: the internal one (the services' certificates; the model
# services accept only callers it signed) and the clients' one (certificates of tenants that
# authenticate by mutual TLS; the subject's common name is the tenant).
apiVersion: cert-manager.io/v1
kind: Issuer
metadata:
  name: meshpad-selfsigned
  namespace: meshpad
spec:
  selfSigned: {}
---
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: meshpad-internal-ca
  namespace: meshpad
spec:
  isCA: true
  commonName: meshpad-internal-ca
  secretName: meshpad-internal-ca
  duration: 87600h
  privateKey:
    algorithm: ECDSA
    size: 256
  issuerRef:
    name: meshpad-selfsigned
    kind: Issuer
---
apiVersion: cert-manager.io/v1
kind: Issuer
metadata:
  name: meshpad-internal
  namespace: meshpad
spec:
  ca:
    secretName: meshpad-internal-ca
---
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: meshpad-client-ca
  namespace: meshpad
spec:
  isCA: true
  commonName: meshpad-client-ca
  secretName: meshpad-client-ca
  duration: 87600h
  privateKey:
    algorithm: ECDSA
    size: 256
  issuerRef:
    name: meshpad-selfsigned
    kind: Issuer
---
apiVersion: cert-manager.io/v1
kind: Issuer
metadata:
  name: meshpad-clients
  namespace: meshpad
spec:
  ca:
    secretName: meshpad-client-ca
---
# The orchestrator's: the server certificate clients verify, and the client certificate it
# presents to the model services.
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: meshpad-orchestrator-tls
  namespace: meshpad
spec:
  secretName: meshpad-orchestrator-tls
  commonName: meshpad-orchestrator
  dnsNames:
    - meshpad-orchestrator
    - meshpad-orchestrator.meshpad
    - meshpad-orchestrator.meshpad.svc
  usages:
    - server auth
    - client auth
  duration: 2160h
  renewBefore: 360h
  issuerRef:
    name: meshpad-internal
    kind: Issuer
---
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: meshpad-addition-tls
  namespace: meshpad
spec:
  secretName: meshpad-addition-tls
  commonName: meshpad-addition
  dnsNames:
    - meshpad-addition
    - meshpad-addition.meshpad
    - meshpad-addition.meshpad.svc
  usages:
    - server auth
  duration: 2160h
  renewBefore: 360h
  issuerRef:
    name: meshpad-internal
    kind: Issuer
---
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: meshpad-deletion-tls
  namespace: meshpad
spec:
  secretName: meshpad-deletion-tls
  commonName: meshpad-deletion
  dnsNames:
    - meshpad-deletion
    - meshpad-deletion.meshpad
    - meshpad-deletion.meshpad.svc
  usages:
    - server auth
  duration: 2160h
  renewBefore: 360h
  issuerRef:
    name: meshpad-internal
    kind: Issuer
---
# An example tenant that authenticates by certificate: the render farm (its tenant is the
# common name). Its Secret goes to the farm's machines, not to the orchestrator.
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: meshpad-tenant-render-farm
  namespace: meshpad
spec:
  secretName: meshpad-tenant-render-farm
  commonName: render-farm
  usages:
    - client auth
  duration: 2160h
  renewBefore: 360h
  issuerRef:
    name: meshpad-clients
    kind: Issuer
