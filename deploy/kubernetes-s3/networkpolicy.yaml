# Who may reach what (deploy/README.md, "Network boundary"): the scheduler's TLS port only
# from the api and the workers; its plain-HTTP autoscaling API (8787: /api/v1/adaptive_target
# and /health, nothing else) only from the Dask operator's namespace; MinIO from the api, the
# workers and the bucket Job; Postgres from the api only. The api's port is left to your
# Ingress. Needs a CNI that enforces NetworkPolicy (Calico, Cilium, ...).
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: technomap-scheduler
spec:
  podSelector:
    matchLabels: {dask.org/cluster-name: technomap, dask.org/component: scheduler}
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector: {matchLabels: {app.kubernetes.io/name: technomap-api}}
        - podSelector: {matchLabels: {dask.org/cluster-name: technomap, dask.org/component: worker}}
      ports: [{port: 8786, protocol: TCP}]
    - from:
        - namespaceSelector: {matchLabels: {kubernetes.io/metadata.name: dask-operator}}
      ports: [{port: 8787, protocol: TCP}]
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: technomap-workers
spec:
  podSelector:
    matchLabels: {dask.org/cluster-name: technomap, dask.org/component: worker}
  policyTypes: [Ingress]
  ingress:
    - from:   # the scheduler, the api (gathers results) and other workers (dependencies), TLS
        - podSelector: {matchLabels: {app.kubernetes.io/name: technomap-api}}
        - podSelector: {matchLabels: {dask.org/cluster-name: technomap}}
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: technomap-minio
spec:
  podSelector:
    matchLabels: {app.kubernetes.io/name: technomap-minio}
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector: {matchLabels: {app.kubernetes.io/name: technomap-api}}
        - podSelector: {matchLabels: {dask.org/cluster-name: technomap, dask.org/component: worker}}
        - podSelector: {matchLabels: {app.kubernetes.io/name: technomap-minio-bucket}}
      ports: [{port: 9000, protocol: TCP}]
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: technomap-postgres
spec:
  podSelector:
    matchLabels: {app.kubernetes.io/name: technomap-postgres}
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector: {matchLabels: {app.kubernetes.io/name: technomap-api}}
      ports: [{port: 5432, protocol: TCP}]
