# The Dask cluster of the object-storage deployment: no volume but the TLS Secret; the
# workers reach the stores as s3:// URLs (the api passes them in every task) with the
# endpoint, CA and credentials below. Create the Secrets first (deploy/README.md,
# "Kubernetes on object storage"), install the Dask Kubernetes operator, then
#   kubectl apply -f deploy/kubernetes-s3/
apiVersion: kubernetes.dask.org/v1
kind: DaskCluster
metadata:
  name: technomap
spec:
  worker:
    replicas: 1   # the DaskAutoscaler below owns this number once it runs
    spec:
      containers:
        - name: worker
          image: technomap:latest
          imagePullPolicy: IfNotPresent
          args: ["dask", "worker", "tls://technomap-scheduler:8786", "--nthreads", "1", "--name", "$(DASK_WORKER_NAME)",
                 "--tls-ca-file", "/certs/ca.pem", "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem",
                 "--dashboard-address", "127.0.0.1:0"]
          env:
            - {name: DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION, value: "True"}
            # object storage: the stores' URLs come with the tasks; endpoint, CA and keys from here
            - {name: AWS_ENDPOINT_URL, value: "https://technomap-minio:9000"}
            - {name: AWS_CA_BUNDLE, value: /certs/ca.pem}
            - {name: AWS_DEFAULT_REGION, value: us-east-1}
            - name: AWS_ACCESS_KEY_ID
              valueFrom: {secretKeyRef: {name: technomap-s3, key: AWS_ACCESS_KEY_ID}}
            - name: AWS_SECRET_ACCESS_KEY
              valueFrom: {secretKeyRef: {name: technomap-s3, key: AWS_SECRET_ACCESS_KEY}}
          resources:
            requests: {cpu: "1", memory: 2Gi}
            limits: {memory: 4Gi}
          volumeMounts:
            - {name: tls, mountPath: /certs, readOnly: true}
      volumes:
        - name: tls
          secret: {secretName: technomap-dask-tls, defaultMode: 0400}
  scheduler:
    spec:
      containers:
        - name: scheduler
          image: technomap:latest
          imagePullPolicy: IfNotPresent
          args: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--protocol", "tls",
                 "--tls-ca-file", "/certs/ca.pem", "--tls-cert", "/certs/cert.pem", "--tls-key", "/certs/key.pem",
                 "--no-dashboard", "--dashboard-address", ":8787"]
          env:
            - {name: DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION, value: "True"}
            # The DaskAutoscaler reads GET /api/v1/adaptive_target over plain HTTP (the operator has no
            # client certificate). This HTTP server carries only that API and /health (the routes
            # below; --no-dashboard keeps bokeh's /status off it when bokeh is installed): no logs,
            # task names or metrics; networkpolicy.yaml admits 8787 from the operator's namespace only.
            - {name: DASK_DISTRIBUTED__SCHEDULER__HTTP__ROUTES, value: '["distributed.http.scheduler.api", "distributed.http.health"]'}
          volumeMounts:
            - {name: tls, mountPath: /certs, readOnly: true}
          ports:
            - {name: tcp-comm, containerPort: 8786, protocol: TCP}
            - {name: http-dashboard, containerPort: 8787, protocol: TCP}
          readinessProbe:
            tcpSocket: {port: tcp-comm}
            initialDelaySeconds: 5
            periodSeconds: 10
      volumes:
        - name: tls
          secret: {secretName: technomap-dask-tls, defaultMode: 0400}
    service:
      type: ClusterIP
      selector:
        dask.org/cluster-name: technomap
        dask.org/component: scheduler
      ports:
        - {name: tcp-comm, protocol: TCP, port: 8786, targetPort: tcp-comm}
        - {name: http-dashboard, protocol: TCP, port: 8787, targetPort: http-dashboard}
---
# Adaptive workers: every few seconds the operator asks the scheduler how many workers would
# finish the tasks it holds in ~5 s (distributed.adaptive.target-duration) and sets the
# replicas within [minimum, maximum]. The scheduler only ever holds the submission windows
# (TECHNOMAP_MAX_JOBS x TECHNOMAP_BATCH tasks, 2 x 64 by default), so that product is the
# most workers it can ask for. Bounds (deploy/README.md, "Adaptive scaling"):
#   minimum 1  - a submitted job starts at once instead of waiting for a pod to be scheduled
#                and the image pulled; an idle cluster costs one single-core pod;
#   maximum 32 - one scheduler core handled ~100-250 points/s (benchmarks/bench_scheduler.py;
#                ~1,000 tasks/s on an idle machine per dask's docs), i.e. 10-100 workers on
#                tasks of ~0.1 s; beyond that more workers wait on the scheduler. Raise it
#                (and TECHNOMAP_BATCH) for heavier tasks, e.g. campaign blocks of seconds.
apiVersion: kubernetes.dask.org/v1
kind: DaskAutoscaler
metadata:
  name: technomap
spec:
  cluster: technomap
  minimum: 1
  maximum: 32
