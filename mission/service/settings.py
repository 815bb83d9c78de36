"""Service settings: environment variables ``TECHNOMAP_*``, overridden by ``technomap serve`` options.

The bearer token comes from ``TECHNOMAP_TOKEN`` or from the file named by
``TECHNOMAP_TOKEN_FILE`` (e.g. a Docker or Kubernetes secret). Binding anything but a loopback
address without a token is refused: constructing :class:`Settings` raises. A token file that
others may write is refused; one that group or others may read is accepted with a warning
(Docker and Kubernetes secrets are often 0644 — mount them 0400).

``allowed_hosts`` is the ``Host`` header allow-list (DNS rebinding): by default only the
loopback names when the service binds loopback, any host otherwise (then the token guards).
"""
from __future__ import annotations

import ipaddress
import logging
import os
import stat
from pathlib import Path

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

#: tokens shorter than this are refused (a guessable token is no protection)
MIN_TOKEN_CHARS = 16


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback IP addresses (127.0.0.0/8, ::1)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class Settings(BaseSettings):
    """Configuration of one service process (immutable once the app is built)."""

    model_config = SettingsConfigDict(env_prefix="TECHNOMAP_", extra="ignore", frozen=True)

    host: str = Field("127.0.0.1", description="address to bind; anything but loopback needs a token")
    port: int = Field(8000, ge=0, le=65535, description="TCP port")
    data: Path | str = Field(Path("technomap-data"), description="data root: a directory, or an fsspec URL such as "
                             "s3://bucket/prefix (object storage: settings from TECHNOMAP_S3_*/AWS_*); holds "
                             "jobs/<id>/campaign.zarr (and jobs.sqlite when local)")
    records: Path | None = Field(None, description="directory of jobs.sqlite/studies.sqlite when the data root is a "
                                                   "URL and no database_url is set [default: ./technomap-records]")
    scheduler: str | None = Field(None, description="Dask scheduler address (default: an embedded LocalCluster)")
    n_workers: int = Field(2, ge=1, le=64, description="workers of the embedded LocalCluster")
    token: SecretStr | None = Field(None, description="bearer token (env TECHNOMAP_TOKEN)")
    token_file: Path | None = Field(None, description="file holding the bearer token (env TECHNOMAP_TOKEN_FILE)")
    max_jobs: int = Field(2, ge=1, le=64, description="jobs running at once (more wait in the queue)")
    max_queued: int = Field(1000, ge=1, description="jobs waiting at once; more get 429")
    batch: int = Field(64, ge=1, le=4096, description="blocks in flight per job on the scheduler")
    max_request_bytes: int = Field(1_000_000, ge=1024, description="largest request body [bytes]; more get 413")
    max_pixels: int = Field(500_000_000, ge=1, description="largest campaign, blocks x samples x channels; more get 413")
    max_blocks: int = Field(2000, ge=1, description="most blocks (nights) per campaign; more get 413")
    plan_seconds: float = Field(10.0, gt=0, le=3600, allow_inf_nan=False,
                                description="planning budget of one submission [s]; a campaign that takes longer "
                                            "to plan gets 413 (env TECHNOMAP_PLAN_SECONDS; a 400-night campaign "
                                            "plans in about 3 s on an idle core)")
    database_url: SecretStr | None = Field(None, description="job records in PostgreSQL, postgresql://USER@HOST:PORT/DB "
                                       "(env TECHNOMAP_DATABASE_URL; default: SQLite at <data>/jobs.sqlite, one replica "
                                       "only); needed for several API replicas")
    replica: str | None = Field(None, min_length=1, max_length=200,
                                description="this replica's name, the owner of the jobs it runs (env "
                                            "TECHNOMAP_REPLICA; default host:port; keep it across restarts)")
    lease_seconds: float = Field(30.0, ge=1, le=3600, allow_inf_nan=False,
                                 description="with PostgreSQL: a replica that has not renewed its running jobs "
                                             "for this long is taken as dead and its jobs run elsewhere [s]")
    tls_ca_file: Path | None = Field(None, description="CA certificate of the Dask cluster's TLS (env TECHNOMAP_TLS_CA_FILE)")
    tls_cert: Path | None = Field(None, description="this client's certificate for the Dask scheduler (TECHNOMAP_TLS_CERT)")
    tls_key: Path | None = Field(None, description="this client's private key for the Dask scheduler (TECHNOMAP_TLS_KEY)")
    allowed_hosts: str | None = Field(None, description="comma-separated Host header allow-list (default: the "
                                                        "loopback names when binding loopback, else any)")
    header_seconds: float = Field(10.0, gt=0, le=3600, allow_inf_nan=False,
                                  description="a connection must send each request's headers within this many "
                                              "seconds, or it is closed (slow clients; mission/service/timeouts.py)")
    body_seconds: float = Field(60.0, gt=0, le=3600, allow_inf_nan=False,
                                description="a request body must arrive completely within this many seconds of "
                                            "its first read, or the request gets 408")
    keep_alive_seconds: float = Field(5.0, gt=0, le=3600, allow_inf_nan=False,
                                      description="an idle keep-alive connection is closed after this many seconds")

    @model_validator(mode="after")
    def _token(self):
        if self.token is None and self.token_file is not None:
            _check_token_file(Path(self.token_file))
            try:
                text = Path(self.token_file).read_text().strip()
            except OSError as exc:
                raise ValueError(f"token_file: cannot read {self.token_file}: {exc.strerror}") from None
            if not text:
                raise ValueError(f"token_file: {self.token_file} is empty")
            object.__setattr__(self, "token", SecretStr(text))
        if self.token is not None and len(self.token.get_secret_value()) < MIN_TOKEN_CHARS:
            raise ValueError(f"token: shorter than {MIN_TOKEN_CHARS} characters; use e.g. "
                             "`python -c 'import secrets; print(secrets.token_urlsafe(32))'`")
        if self.token is None and not is_loopback(self.host):
            raise ValueError(f"host: binding {self.host} exposes the service beyond this machine; set a bearer "
                             "token in TECHNOMAP_TOKEN or TECHNOMAP_TOKEN_FILE, or bind 127.0.0.1")
        return self

    @model_validator(mode="after")
    def _database(self):
        from .db import is_postgres_url

        if self.database_url is not None and not is_postgres_url(self.database_url.get_secret_value()):
            raise ValueError("database_url: expected postgresql://USER[:PASSWORD]@HOST[:PORT]/DATABASE "
                             "(unset it to keep the SQLite job records under the data root)")
        return self

    @property
    def job_database(self):
        """What :class:`.jobs.JobStore` opens: the Postgres URL, or ``<data>/jobs.sqlite``."""
        return self.database_url.get_secret_value() if self.database_url else self.records_dir / "jobs.sqlite"

    @property
    def records_dir(self) -> Path:
        """Where the SQLite record files live: the data root, or ``records`` when the data root is a URL."""
        if self.records is not None:
            return Path(self.records).expanduser().resolve()
        return Path("technomap-records").resolve() if self.data_remote else self.data_root

    @property
    def replica_name(self) -> str:
        """``replica``, or ``host:port`` of this process (stable across restarts of the same replica)."""
        import socket

        return self.replica or f"{socket.gethostname()}:{self.port}"

    @property
    def tls(self) -> tuple | None:
        """``(ca, cert, key)`` for :func:`mission.cluster.dask_client`, or None (not configured)."""
        files = (self.tls_ca_file, self.tls_cert, self.tls_key)
        return tuple(str(f) if f else None for f in files) if any(files) else None

    @property
    def trusted_hosts(self) -> list[str]:
        """The Host header allow-list (names without port)."""
        if self.allowed_hosts:
            return [h.strip() for h in self.allowed_hosts.split(",") if h.strip()]
        if is_loopback(self.host):
            return ["127.0.0.1", "localhost", "::1", "[::1]", self.host]
        return ["*"]

    @property
    def token_value(self) -> str | None:
        return self.token.get_secret_value() if self.token is not None else None

    @property
    def data_remote(self) -> bool:
        """True when the data root is an fsspec URL (object storage), not a directory."""
        from workers.storage import is_remote

        return isinstance(self.data, str) and is_remote(self.data)

    @property
    def data_root(self):
        """The data root: an absolute, resolved path (every download must stay under it), or the
        URL (``s3://bucket/prefix``, no trailing slash) when :attr:`data_remote`."""
        if self.data_remote:
            return str(self.data).rstrip("/")
        from workers.storage import normalize

        return Path(normalize(str(self.data))).expanduser().resolve()


def _check_token_file(path: Path) -> None:
    """Refuse a token file others may write; warn when group or others may read it."""
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return  # the read below reports it
    if mode & 0o022:
        raise ValueError(f"token_file: {path} is writable by group or others (mode {mode:04o}); "
                         f"run `chmod 600 {path}`")
    if mode & 0o044:
        logging.getLogger("technomap.service").warning(
            "token_file: %s is readable by group or others (mode %04o); run `chmod 600 %s`", path, mode, path)
