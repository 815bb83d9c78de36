# Scheduler, two workers and the api on one host, sharing the "data" volume at /data
# (workers write the campaign stores, the api reads them and keeps jobs.sqlite).
#   echo "$(python -c 'import secrets; print(secrets.token_urlsafe(32))')" > deploy/token.txt
#   docker compose -f deploy/docker-compose.yml up --build
# The api listens on 127.0.0.1:8000 of the host; the token is required (it binds 0.0.0.0 inside).
x-image: &image
  image: technomap:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile

services:
  scheduler:
    <<: *image
    command: dask scheduler --host 0.0.0.0 --port 8786
  worker-1:
    <<: *image
    command: dask worker tcp://scheduler:8786 --nthreads 1 --name worker-1
    volumes: [data:/data]
    depends_on: [scheduler]
  worker-2:
    <<: *image
    command: dask worker tcp://scheduler:8786 --nthreads 1 --name worker-2
    volumes: [data:/data]
    depends_on: [scheduler]
  api:
    <<: *image
    command: technomap serve --host 0.0.0.0 --port 8000 --data /data --scheduler tcp://scheduler:8786
    environment:
      TECHNOMAP_TOKEN_FILE: /run/secrets/technomap_token
    secrets: [technomap_token]
    volumes: [data:/data]
    ports: ["127.0.0.1:8000:8000"]
    depends_on: [scheduler, worker-1, worker-2]
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health')"]
      interval: 30s

volumes:
  data: {}

secrets:
  technomap_token:
    file: ./token.txt
