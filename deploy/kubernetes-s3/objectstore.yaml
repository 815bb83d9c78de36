# A self-contained S3 endpoint for the cluster: MinIO, one pod with its own ReadWriteOnce
# volume (no shared filesystem anywhere; with a cloud bucket skip this file and point
# AWS_ENDPOINT_URL in api.yaml and daskcluster.yaml at it). HTTPS only, with the cluster's
# certificate (make_certs.py --host technomap-minio); the console listens on loopback only.
# The Job creates the bucket "technomap" and the application's key pair (technomap-s3) with
# MinIO's readwrite policy, using the root credentials of technomap-minio-root.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: technomap-minio
  labels: {app.kubernetes.io/name: technomap-minio}
spec:
  serviceName: technomap-minio
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: technomap-minio}
  template:
    metadata:
      labels: {app.kubernetes.io/name: technomap-minio}
    spec:
      containers:
        - name: minio
          image: quay.io/minio/minio:latest
          args: ["server", "/data", "--address", ":9000", "--console-address", "127.0.0.1:9001", "--certs-dir", "/certs"]
          env:
            - name: MINIO_ROOT_USER
              valueFrom: {secretKeyRef: {name: technomap-minio-root, key: user}}
            - name: MINIO_ROOT_PASSWORD
              valueFrom: {secretKeyRef: {name: technomap-minio-root, key: password}}
          ports:
            - {name: s3, containerPort: 9000}
          readinessProbe:
            httpGet: {path: /minio/health/ready, port: s3, scheme: HTTPS}
            periodSeconds: 10
          livenessProbe:
            httpGet: {path: /minio/health/live, port: s3, scheme: HTTPS}
            initialDelaySeconds: 20
            periodSeconds: 30
          volumeMounts:
            - {name: data, mountPath: /data}
            - {name: tls, mountPath: /certs, readOnly: true}
      volumes:
        - name: tls   # MinIO's layout: public.crt, private.key, CAs/
          secret:
            secretName: technomap-dask-tls
            defaultMode: 0400
            items:
              - {key: cert.pem, path: public.crt}
              - {key: key.pem, path: private.key}
              - {key: ca.pem, path: CAs/ca.pem}
  volumeClaimTemplates:
    - metadata: {name: data}
      spec:
        accessModes: [ReadWriteOnce]   # one pod writes it; nothing else mounts it
        resources:
          requests: {storage: 100Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: technomap-minio
spec:
  type: ClusterIP
  selector: {app.kubernetes.io/name: technomap-minio}
  ports:
    - {name: s3, port: 9000, targetPort: s3}
---
apiVersion: batch/v1
kind: Job
metadata:
  name: technomap-minio-bucket
spec:
  backoffLimit: 10   # retried until MinIO is ready
  template:
    metadata:
      labels: {app.kubernetes.io/name: technomap-minio-bucket}
    spec:
      restartPolicy: OnFailure
      containers:
        - name: mc
          image: quay.io/minio/mc:latest
          command: ["/bin/sh", "-ec"]
          args:
            - |
              mc() { command mc --config-dir /tmp/mc "$@"; }
              mc alias set tm https://technomap-minio:9000 "$MINIO_ROOT_USER" "$MINIO_ROOT_PASSWORD"
              mc mb --ignore-existing tm/technomap
              mc admin user add tm "$AWS_ACCESS_KEY_ID" "$AWS_SECRET_ACCESS_KEY"
              mc admin user info tm "$AWS_ACCESS_KEY_ID" | grep -q readwrite || mc admin policy attach tm readwrite --user "$AWS_ACCESS_KEY_ID"
          env:
            - name: MINIO_ROOT_USER
              valueFrom: {secretKeyRef: {name: technomap-minio-root, key: user}}
            - name: MINIO_ROOT_PASSWORD
              valueFrom: {secretKeyRef: {name: technomap-minio-root, key: password}}
            - name: AWS_ACCESS_KEY_ID
              valueFrom: {secretKeyRef: {name: technomap-s3, key: AWS_ACCESS_KEY_ID}}
            - name: AWS_SECRET_ACCESS_KEY
              valueFrom: {secretKeyRef: {name: technomap-s3, key: AWS_SECRET_ACCESS_KEY}}
          volumeMounts:
            - {name: mc, mountPath: /tmp/mc}
            - {name: ca, mountPath: /tmp/mc/certs/CAs, readOnly: true}   # mc trusts the cluster's CA
      volumes:
        - {name: mc, emptyDir: {}}
        - name: ca
          secret:
            secretName: technomap-dask-tls
            items: [{key: ca.pem, path: ca.pem}]
