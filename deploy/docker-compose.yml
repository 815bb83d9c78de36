# Scheduler, two workers and the api on one host, sharing the "data" volume at /data
# (workers write the campaign stores, the api reads them and keeps jobs.sqlite).
#   echo "$(python -c 'import secrets; print(secrets.token_urlsafe(32))')" > deploy/token.txt
#   docker compose -f deploy/docker-compose.yml up --build
# The api listens on 127.0.0.1:8000 of the host; the token is required (it binds 0.0.0.0 inside).
# The Dask cluster speaks TLS only (require-encryption): the "certs" service writes a private CA
# and a certificate into the "certs" volume once; scheduler, workers and api present it, and
# nothing without a certificate from that CA can reach the scheduler (deploy/README.md). Their
# HTTP servers (health, metrics, logs: plain HTTP) listen on loopback only (--dashboard-address).
x-image: &image
  image: technomap:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile

x-tls-env: &tls-env
  DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION: "True"

services:
  certs:
    <<: *image
    command: python deploy/make_certs.py /certs --host scheduler
    volumes: [certs:/certs]
  scheduler:
    <<: *image
    command: dask scheduler --host 0.0.0.0 --port 8786 --protocol tls --tls-ca-file /certs/ca.pem --tls-cert /certs/cert.pem --tls-key /certs/key.pem --dashboard-address 127.0.0.1:8787
    environment: *tls-env
    volumes: ["certs:/certs:ro"]
    depends_on:
      certs: {condition: service_completed_successfully}
  worker-1:
    <<: *image
    command: dask worker tls://scheduler:8786 --nthreads 1 --name worker-1 --tls-ca-file /certs/ca.pem --tls-cert /certs/cert.pem --tls-key /certs/key.pem --dashboard-address 127.0.0.1:0
    environment: *tls-env
    volumes: [data:/data, "certs:/certs:ro"]
    depends_on: [scheduler]
  worker-2:
    <<: *image
    command: dask worker tls://scheduler:8786 --nthreads 1 --name worker-2 --tls-ca-file /certs/ca.pem --tls-cert /certs/cert.pem --tls-key /certs/key.pem --dashboard-address 127.0.0.1:0
    environment: *tls-env
    volumes: [data:/data, "certs:/certs:ro"]
    depends_on: [scheduler]
  api:
    <<: *image
    command: technomap serve --host 0.0.0.0 --port 8000 --data /data --scheduler tls://scheduler:8786
    environment:
      <<: *tls-env
      TECHNOMAP_TOKEN_FILE: /run/secrets/technomap_token
      TECHNOMAP_TLS_CA_FILE: /certs/ca.pem
      TECHNOMAP_TLS_CERT: /certs/cert.pem
      TECHNOMAP_TLS_KEY: /certs/key.pem
    secrets: [technomap_token]
    volumes: [data:/data, "certs:/certs:ro"]
    ports: ["127.0.0.1:8000:8000"]
    depends_on: [scheduler, worker-1, worker-2]
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health')"]
      interval: 30s

volumes:
  data: {}
  certs: {}

secrets:
  technomap_token:
    file: ./token.txt
