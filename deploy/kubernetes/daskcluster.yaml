# A Dask cluster run by the Dask Kubernetes operator (https://kubernetes.dask.org):
#   helm install --repo https://helm.dask.org --create-namespace -n dask-operator dask-operator dask-kubernetes-operator
#   kubectl apply -f deploy/kubernetes/
# The operator creates the Service "technomap-scheduler" (port 8786) the workers and the api use.
# TLS only (require-encryption; the plain-HTTP health/metrics servers listen on loopback only): create the cluster's CA and certificate once, as a Secret:
#   python deploy/make_certs.py certs --host technomap-scheduler && kubectl create secret generic technomap-dask-tls --from-file=certs/
apiVersion: kubernetes.dask.org/v1
kind: DaskCluster
metadata:
  name: technomap
spec:
  worker:
    replicas: 2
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
          resources:
            requests: {cpu: "1", memory: 2Gi}
            limits: {memory: 4Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
            - {name: tls, mountPath: /certs, readOnly: true}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: technomap-data}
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
                 "--dashboard-address", "127.0.0.1:8787"]
          env:
            - {name: DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION, value: "True"}
          volumeMounts:
            - {name: tls, mountPath: /certs, readOnly: true}
          ports:
            - {name: tcp-comm, containerPort: 8786, protocol: TCP}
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
