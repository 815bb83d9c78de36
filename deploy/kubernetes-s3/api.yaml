# The api on object storage: no volume but the Secrets, so it can run more than one replica.
# Job records live in PostgreSQL (TECHNOMAP_DATABASE_URL from the Secret technomap-db: the
# in-cluster postgres.yaml or any external server), stores and products under the data root
# --data s3://technomap/data (MinIO from objectstore.yaml, or any S3 endpoint: change
# AWS_ENDPOINT_URL and drop AWS_CA_BUNDLE for a public one).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: technomap-api
  labels: {app.kubernetes.io/name: technomap-api}
spec:
  replicas: 2   # any number: every replica reads and writes the same Postgres and bucket
  strategy: {type: RollingUpdate, rollingUpdate: {maxUnavailable: 0, maxSurge: 1}}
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
          args: ["technomap", "serve", "--host", "0.0.0.0", "--port", "8000", "--data", "s3://technomap/data",
                 "--scheduler", "tls://technomap-scheduler:8786"]
          env:
            - {name: TECHNOMAP_TOKEN_FILE, value: /run/secrets/technomap/token}
            - {name: TECHNOMAP_TLS_CA_FILE, value: /certs/ca.pem}
            - {name: TECHNOMAP_TLS_CERT, value: /certs/cert.pem}
            - {name: TECHNOMAP_TLS_KEY, value: /certs/key.pem}
            - name: TECHNOMAP_DATABASE_URL   # postgresql://...?sslmode=verify-full&sslrootcert=/certs/ca.pem
              valueFrom: {secretKeyRef: {name: technomap-db, key: url}}
            - {name: AWS_ENDPOINT_URL, value: "https://technomap-minio:9000"}
            - {name: AWS_CA_BUNDLE, value: /certs/ca.pem}
            - {name: AWS_DEFAULT_REGION, value: us-east-1}
            - name: AWS_ACCESS_KEY_ID
              valueFrom: {secretKeyRef: {name: technomap-s3, key: AWS_ACCESS_KEY_ID}}
            - name: AWS_SECRET_ACCESS_KEY
              valueFrom: {secretKeyRef: {name: technomap-s3, key: AWS_SECRET_ACCESS_KEY}}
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
            - {name: token, mountPath: /run/secrets/technomap, readOnly: true}
            - {name: tls, mountPath: /certs, readOnly: true}
      volumes:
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
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: technomap-api
spec:
  minAvailable: 1
  selector:
    matchLabels: {app.kubernetes.io/name: technomap-api}
