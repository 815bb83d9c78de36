# Job records for more than one api replica: PostgreSQL, one pod with its own ReadWriteOnce
# volume. Skip this file to use an external server: only the Secret technomap-db (key "url",
# read by the api as TECHNOMAP_DATABASE_URL) names it. TLS only: the server presents the
# cluster's certificate (make_certs.py --host technomap-postgres), pg_hba.conf admits TCP
# clients with "hostssl" and a password only (no "host" line, so a plaintext session is refused),
# and the api's URL asks for sslmode=verify-full against the cluster's CA.
apiVersion: v1
kind: ConfigMap
metadata:
  name: technomap-postgres-hba
data:
  pg_hba.conf: |
    local   all  all                trust
    hostssl all  all  0.0.0.0/0     scram-sha-256
    hostssl all  all  ::/0          scram-sha-256
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: technomap-postgres
  labels: {app.kubernetes.io/name: technomap-postgres}
spec:
  serviceName: technomap-postgres
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: technomap-postgres}
  template:
    metadata:
      labels: {app.kubernetes.io/name: technomap-postgres}
    spec:
      securityContext: {fsGroup: 999}   # the image's postgres group may read the key (0440, root-owned)
      containers:
        - name: postgres
          image: postgres:16
          args: ["-c", "ssl=on", "-c", "ssl_cert_file=/certs/cert.pem", "-c", "ssl_key_file=/certs/key.pem",
                 "-c", "ssl_ca_file=/certs/ca.pem", "-c", "hba_file=/etc/technomap/pg_hba.conf",
                 "-c", "password_encryption=scram-sha-256"]
          env:
            - {name: POSTGRES_USER, value: technomap}
            - {name: POSTGRES_DB, value: technomap}
            - {name: PGDATA, value: /var/lib/postgresql/data/pgdata}
            - name: POSTGRES_PASSWORD
              valueFrom: {secretKeyRef: {name: technomap-db, key: password}}
          ports:
            - {name: postgres, containerPort: 5432}
          readinessProbe:
            exec: {command: ["pg_isready", "-U", "technomap", "-h", "127.0.0.1"]}
            periodSeconds: 10
          volumeMounts:
            - {name: data, mountPath: /var/lib/postgresql/data}
            - {name: tls, mountPath: /certs, readOnly: true}
            - {name: hba, mountPath: /etc/technomap, readOnly: true}
      volumes:
        - name: tls
          secret: {secretName: technomap-dask-tls, defaultMode: 0440}
        - name: hba
          configMap: {name: technomap-postgres-hba}
  volumeClaimTemplates:
    - metadata: {name: data}
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 10Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: technomap-postgres
spec:
  type: ClusterIP
  selector: {app.kubernetes.io/name: technomap-postgres}
  ports:
    - {name: postgres, port: 5432, targetPort: postgres}
