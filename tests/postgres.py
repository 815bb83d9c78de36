"""A private PostgreSQL server for the tests: ``initdb`` + ``pg_ctl`` in a temporary folder on a free loopback port.

Debian's ``postgresql`` package provides the binaries (``/usr/lib/postgresql/<major>/bin``);
the server refuses to run as root, so as root it runs as the ``postgres`` user the package
creates. ``.ci/run`` starts one with ``python tests/postgres.py start DIR`` and exports the
``TECHNOMAP_TEST_DATABASE_URL`` it prints; without that variable the ``postgres`` fixture
starts its own, or skips when no server can be started (fails instead when
``TECHNOMAP_REQUIRE_POSTGRES`` is set, as in CI). No tests live here.
"""
from __future__ import annotations

import glob
import os
import pwd
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

URL_VAR = "TECHNOMAP_TEST_DATABASE_URL"
#: the server log of that server (so a test that finds the server gone can show why it went)
LOG_VAR = "TECHNOMAP_TEST_DATABASE_LOG"


def pg_bin() -> Path | None:
    """The newest installed ``/usr/lib/postgresql/<major>/bin`` with ``initdb``, or one on PATH."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(Path(p).parts[-3]))
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    return Path(initdb).parent if initdb else None


def _as_server_user() -> list[str]:
    if os.geteuid() != 0:
        return []
    pwd.getpwnam("postgres")  # KeyError: the package's user is missing
    return ["runuser", "-u", "postgres", "--"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PrivatePostgres:
    """One throwaway cluster; :attr:`url` connects as the superuser ``postgres`` (trust auth, loopback only)."""

    def __init__(self, workdir: Path):
        self.bin = pg_bin()
        if self.bin is None:
            raise RuntimeError("no PostgreSQL server binaries (apt-get install -y postgresql)")
        self.dir = Path(workdir).resolve() / "pg"
        self.port = _free_port()
        self.url = f"postgresql://postgres@127.0.0.1:{self.port}/postgres"
        self.prefix = _as_server_user()

    def _run(self, *cmd: str) -> None:
        r = subprocess.run([*self.prefix, *cmd], capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            raise RuntimeError(f"{Path(cmd[0]).name} failed ({r.returncode}): {(r.stderr or r.stdout).strip()[-800:]}")

    def start(self) -> "PrivatePostgres":
        self.dir.mkdir(parents=True, exist_ok=False)
        if self.prefix:
            shutil.chown(self.dir, "postgres", "postgres")
            for parent in self.dir.parents:  # the server user must reach its folder
                if parent == Path("/"):
                    break
                parent.chmod(parent.stat().st_mode | 0o001)
        self._run(str(self.bin / "initdb"), "-D", str(self.dir / "data"), "-U", "postgres", "-A", "trust",
                  "--no-sync", "-E", "UTF8")
        opts = f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200"
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.dir / "data"), "-o", opts, "-l", str(self.dir / "log"),
                  "-w", "-t", "60", "start")
        return self

    def stop(self) -> None:
        try:
            self._run(str(self.bin / "pg_ctl"), "-D", str(self.dir / "data"), "-m", "immediate", "-w", "stop")
        except RuntimeError:
            pass


def fresh_database(admin_url: str) -> tuple[str, callable]:
    """A new empty database on the server of ``admin_url``: ``(url, drop)``."""
    import uuid

    import psycopg

    name = f"technomap_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(admin_url, autocommit=True) as c:
        c.execute(f"CREATE DATABASE {name}")

    def drop():
        with psycopg.connect(admin_url, autocommit=True) as c:
            c.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")

    return admin_url.rsplit("/", 1)[0] + "/" + name, drop


def log_tail(path, lines: int = 15) -> str:
    """The last lines of a server log, for a failure message ('' when it cannot be read)."""
    try:
        return "\n".join(Path(path).read_text(errors="replace").splitlines()[-lines:])
    except (OSError, TypeError):
        return ""


def wait_ready(url: str, timeout: float = 30) -> None:
    import psycopg

    deadline = time.monotonic() + timeout
    while True:
        try:
            psycopg.connect(url, connect_timeout=5).close()
            return
        except psycopg.OperationalError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.3)


if __name__ == "__main__":  # python tests/postgres.py start DIR | stop DIR
    action, workdir = sys.argv[1], Path(sys.argv[2])
    if action == "start":
        pg = PrivatePostgres(workdir).start()
        wait_ready(pg.url)
        print(f"export {URL_VAR}={pg.url}")
        print(f"export {LOG_VAR}={pg.dir / 'log'}")
    else:
        pg = PrivatePostgres.__new__(PrivatePostgres)
        pg.bin, pg.dir, pg.prefix = pg_bin(), Path(workdir).resolve() / "pg", _as_server_user()
        pg.stop()
