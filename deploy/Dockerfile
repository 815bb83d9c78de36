# One image for the api, the Dask scheduler and the Dask workers (they must share the code:
# workers unpickle mission.runner tasks and import workers.*). Build from the repo root:
#   docker build -f deploy/Dockerfile -t technomap:latest .
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 MPLBACKEND=Agg
WORKDIR /app
COPY pyproject.toml README.md ./
COPY mission ./mission
COPY workers ./workers
COPY deploy/make_certs.py ./deploy/make_certs.py
# tls: make_certs.py; s3: s3fs for stores on s3:// URLs (kubernetes-s3/); psycopg (Postgres) is a dependency
RUN pip install --no-cache-dir -e .[tls,s3]
RUN useradd --create-home --uid 1000 technomap && mkdir -p /data /certs && chown technomap /data /certs && chmod 0700 /data /certs
USER technomap
VOLUME /data
EXPOSE 8000 8786
# the api; compose/Kubernetes override the command for the scheduler and the workers
# (TLS: the scheduler is tls://; TECHNOMAP_TLS_CA_FILE/_CERT/_KEY name the client certificate)
CMD ["technomap", "serve", "--host", "0.0.0.0", "--port", "8000", "--data", "/data", "--scheduler", "tls://scheduler:8786"]
