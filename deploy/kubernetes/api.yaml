# The api: one replica (jobs.sqlite is single-writer; see mission/service/jobs.py for the
# Postgres swap that allows more), the shared volume, the token from a Secret:
#   kubectl create secret generic technomap-token --from-literal=token="$(python -c 'import secrets; print(secrets.token_urlsafe(32))')"
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: technomap-data
spec:
  accessModes: [ReadWriteMany]   # the workers write the stores, the api reads them
  resources:
    requests: {storage: 50Gi}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: technomap-api
  labels: {app.kubernetes.io/name: technomap-api}
spec:
  replicas: 1
  strategy: {type: Recreate}   # never two pods writing one jobs.sqlite
  selector:
    matchLabels: {app.kubernetes.io/name: technomap-api}
  template:
    metadata:
      labels: {app.kubernetes.io/name: technomap-api}
    spec:
      containers:
        - name: api
          image: technomap:latest
          imagePullPolicy: IfNotPresent
          args: ["technomap", "serve", "--host", "0.0.0.0", "--port", "8000", "--data", "/data", "--scheduler", "tls://technomap-scheduler:8786"]
          env:
            - {name: TECHNOMAP_TOKEN_FILE, value: /run/secrets/technomap/token}
            - {name: TECHNOMAP_TLS_CA_FILE, value: /certs/ca.pem}
            - {name: TECHNOMAP_TLS_CERT, value: /certs/cert.pem}
            - {name: TECHNOMAP_TLS_KEY, value: /certs/key.pem}
          ports:
            - {name: http, containerPort: 8000}
          readinessProbe:
            httpGet: {path: /health, port: http}
            periodSeconds: 10
          livenessProbe:
            httpGet: {path: /health, port: http}
            initialDelaySeconds: 30
            periodSeconds: 30
          volumeMounts:
            - {name: data, mountPath: /data}
            - {name: token, mountPath: /run/secrets/technomap, readOnly: true}
            - {name: tls, mountPath: /certs, readOnly: true}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: technomap-data}
        - name: token
          secret: {secretName: technomap-token, defaultMode: 0400}
        - name: tls
          secret: {secretName: technomap-dask-tls, defaultMode: 0400}
---
apiVersion: v1
kind: Service
metadata:
  name: technomap-api
spec:
  type: ClusterIP
  selector: {app.kubernetes.io/name: technomap-api}
  ports:
    - {name: http, port: 8000, targetPort: http}
