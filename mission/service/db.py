"""The service's record database: SQLite (one replica) or PostgreSQL (several), one small interface.

:func:`open_database` picks the backend from its argument: a ``postgresql://`` URL (setting
``TECHNOMAP_DATABASE_URL``) opens :class:`PostgresDatabase` (psycopg 3), anything else is an
SQLite file (:class:`SQLiteDatabase`, the default: ``<data>/jobs.sqlite``). Callers write
SQL once, in the subset both accept, with ``?`` placeholders; ``{seq}`` and ``{skip_locked}``
in the SQL are filled per backend (the auto-increment primary key; ``FOR UPDATE SKIP LOCKED``
in Postgres, nothing in SQLite, whose single writer needs no row locks). Times are stored as
Unix seconds in ``DOUBLE PRECISION`` columns (Postgres' ``REAL`` is 4 bytes: 2 minutes
resolution on today's epoch).

* **SQLite** (WAL mode): embedded, durable across a SIGKILL of the service, but one process
  only: :meth:`SQLiteDatabase.__init__` takes an exclusive ``flock`` on ``<file>.lock`` and a
  second service on the same file is refused in one line (the lock is released by the kernel
  when the holder dies, so a crash never leaves it stale; on a network filesystem whose
  ``flock`` is local the second replica cannot be detected: do not share the file).
  The file is created 0600 in a 0700 directory (it holds every spec); a file deleted or
  replaced under the running service is detected by its inode (``health()`` says
  ``missing``), since SQLite would go on writing to the unlinked file.
* **PostgreSQL**: one connection per process (psycopg serialises its use; every statement
  autocommits unless inside :meth:`Database.transaction`), re-opened after a broken
  connection. Schema creation takes an advisory lock, so replicas starting together do not
  race on ``CREATE TABLE IF NOT EXISTS``.

Every failed statement raises :class:`JobStoreError` with a one-line reason and leaves it in
``health()`` until a probe succeeds again.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import sqlite3
import threading
from dataclasses import dataclass
from pathlib import Path

#: the advisory lock key of schema creation/migration in Postgres (any constant)
_SCHEMA_LOCK = 0x7EC4_0A17


class JobStoreError(RuntimeError):
    """The record database refused a statement or has gone; the message says why (one line)."""


@dataclass
class Result:
    rows: list
    rowcount: int


def _is_write(sql: str) -> bool:
    """Whether a statement can change the database (not a SELECT or a PRAGMA query)."""
    word = sql.lstrip().split(None, 1)[0].upper() if sql.strip() else ""
    return word not in ("SELECT", "PRAGMA", "WITH", "EXPLAIN")


def is_postgres_url(target) -> bool:
    return isinstance(target, str) and target.split("://", 1)[0] in ("postgresql", "postgres")


def open_database(target, schema: str) -> "Database":
    """A :class:`PostgresDatabase` for a ``postgresql://`` URL, else an SQLite file at ``target``."""
    return PostgresDatabase(target, schema) if is_postgres_url(target) else SQLiteDatabase(Path(target), schema)


class Database:
    """What the job and study records need of a database (see the module notes)."""

    dialect = ""
    seq = ""
    skip_locked = ""
    #: a backend shared by several service processes (jobs need owners and leases)
    shared = False

    def __init__(self):
        self._lock = threading.RLock()
        self._error: str | None = None
        self._tx = threading.local()

    def _sql(self, sql: str) -> str:
        return sql.replace("{seq}", self.seq).replace("{skip_locked}", self.skip_locked)

    def execute(self, sql: str, args=()) -> Result:
        """Run one statement; a failure raises :class:`JobStoreError` and is remembered for health."""
        with self._lock:
            self._check()
            try:
                rows, n = self._run(self._sql(sql), tuple(args))
            except JobStoreError:
                raise
            except Exception as exc:  # noqa: BLE001 - every driver error becomes one line
                self._error = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"
                raise JobStoreError(f"job store: cannot write {self.where}: {self._error}") from None
            if _is_write(sql) and n != 0:  # only a write that changed something proves the store writable:
                # reads, and updates matching no row, succeed on a read-only file
                if getattr(self._tx, "active", False):
                    self._tx.changed = True
                else:
                    self._error = None
            return Result(rows, n)

    @contextlib.contextmanager
    def transaction(self):
        """Statements inside run in one transaction (committed at the end, rolled back on error)."""
        with self._lock:
            self._check()
            self._tx.active, self._tx.changed = True, False
            try:
                with self._begin():
                    yield self
                if self._tx.changed:
                    self._error = None  # a committed transaction that wrote
            except JobStoreError:
                raise
            except Exception as exc:
                if self._is_driver_error(exc):
                    self._error = f"{type(exc).__name__}: {exc}"
                    raise JobStoreError(f"job store: cannot write {self.where}: {self._error}") from None
                raise
            finally:
                self._tx.active = False

    def health(self) -> dict:
        """``{"status": "ok" | "unwritable" | "missing" | "unreachable", "error": ...}``."""
        if self._error is not None:
            try:
                self.probe()
            except JobStoreError:
                return {"status": self.failed_status, "error": self._error}
            self._error = None
        return {"status": "ok", "error": None}

    failed_status = "unwritable"
    where = ""

    def _check(self) -> None:
        pass

    def _is_driver_error(self, exc) -> bool:
        return False

    def add_columns(self, table: str, columns: dict[str, str]) -> None:
        """Add the columns an older database lacks (``{name: declaration}``)."""
        have = self.columns(table)
        for name, decl in columns.items():
            if name not in have:
                self.execute(f"ALTER TABLE {table} ADD COLUMN {name} {decl}")


class SQLiteDatabase(Database):
    """One SQLite file in WAL mode, used by one service process (module notes)."""

    dialect, seq = "sqlite", "INTEGER PRIMARY KEY AUTOINCREMENT"

    def __init__(self, path: Path, schema: str):
        super().__init__()
        self.path = self.where = Path(path)
        self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        self._lockfd = _single_writer(self.path)
        old = os.umask(0o077)  # the db and its -wal/-shm files: owner only
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=30)
            self._db.execute("PRAGMA user_version").fetchone()  # create the file now, under this umask
        finally:
            os.umask(old)
        os.chmod(self.path, 0o600)
        self._inode = self._file_id()
        self._db.row_factory = sqlite3.Row
        mode = self._db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        if mode.lower() != "wal":
            raise RuntimeError(f"jobs: {self.path} cannot use WAL mode (got {mode}); put the data root on a local disk")
        self._db.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: durable across a process kill
        self._db.executescript(self._sql(schema))

    def close(self) -> None:
        with self._lock:
            self._db.close()
            _release(self.path, self._lockfd)

    def _file_id(self):
        try:
            st = os.stat(self.path)
        except OSError:
            return None
        return (st.st_dev, st.st_ino)

    def _check(self) -> None:
        if self._file_id() != self._inode:
            self._error = f"{self.path} was deleted or replaced while the service ran"
            raise JobStoreError(f"job store: {self._error}")

    def _run(self, sql, args):
        cur = self._db.execute(sql, args)
        return cur.fetchall(), cur.rowcount

    def _is_driver_error(self, exc) -> bool:
        return isinstance(exc, sqlite3.Error)

    @contextlib.contextmanager
    def _begin(self):
        self._db.execute("BEGIN IMMEDIATE")  # the write lock now: no other writer between our read and write
        try:
            yield
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    def columns(self, table: str) -> set[str]:
        return {r["name"] for r in self.execute(f"PRAGMA table_info({table})").rows}

    def health(self) -> dict:
        if self._file_id() != self._inode:
            return {"status": "missing", "error": f"{self.path} was deleted or replaced while the service ran; "
                                                  "restart the service to rebuild the job records from the job folders"}
        return super().health()

    def probe(self) -> None:  # no-op writes: they succeed again once the file/disk is writable
        self.execute("CREATE TABLE IF NOT EXISTS probe (x INTEGER)")
        self.execute("DROP TABLE probe")


#: the SQLite files this process holds the single-writer lock of: ``{path: (fd, users)}``
_HELD: dict[str, list] = {}
_HELD_LOCK = threading.Lock()


def _single_writer(path: Path) -> int:
    """Take (or share, within this process) the exclusive lock of ``<path>.lock``; refuse if another process has it."""
    key = str(Path(path).resolve())
    with _HELD_LOCK:
        if key in _HELD:
            _HELD[key][1] += 1
            return _HELD[key][0]
        fd = os.open(f"{path}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise RuntimeError(f"jobs: {path} is in use by another technomap service; SQLite job records serve one "
                               "replica only: stop the other one, give this one its own --data, or set "
                               "TECHNOMAP_DATABASE_URL=postgresql://... for several replicas") from None
        _HELD[key] = [fd, 1]
        return fd


def _release(path: Path, fd: int) -> None:
    key = str(Path(path).resolve())
    with _HELD_LOCK:
        entry = _HELD.get(key)
        if entry is None or entry[0] != fd:
            return
        entry[1] -= 1
        if entry[1] == 0:
            del _HELD[key]
            os.close(fd)  # closing the last descriptor releases the flock


def check_single_replica(path) -> None:
    """Raise ``RuntimeError`` (one line) when another process serves the SQLite file ``path``.

    Called by ``technomap serve`` before uvicorn starts; the lock stays held by this process.
    """
    _single_writer(Path(path))


class PostgresDatabase(Database):
    """PostgreSQL through psycopg 3, shared by any number of service replicas (module notes)."""

    dialect, seq, skip_locked, shared = "postgres", "BIGSERIAL PRIMARY KEY", "FOR UPDATE SKIP LOCKED", True
    failed_status = "unreachable"

    def __init__(self, url: str, schema: str):
        super().__init__()
        import psycopg

        self._psycopg = psycopg
        self.url = url
        self.where = _redacted(url)
        self._conn = None
        try:
            with self.transaction():
                self._run("SELECT pg_advisory_xact_lock(%s)", (_SCHEMA_LOCK,))
                for statement in filter(str.strip, self._sql(schema).split(";")):
                    self._run(statement, ())
        except JobStoreError as exc:
            raise RuntimeError(f"database_url: cannot use {self.where}: {self._error}") from exc

    def _connect(self):
        from psycopg.rows import dict_row

        if self._conn is None or self._conn.closed or self._conn.broken:
            try:
                self._conn = self._psycopg.connect(self.url, autocommit=True, row_factory=dict_row, connect_timeout=10,
                                                   application_name="technomap")
            except self._psycopg.Error as exc:
                self._error = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"
                raise JobStoreError(f"job store: cannot reach {self.where}: {self._error}") from None
        return self._conn

    def close(self) -> None:
        with self._lock:
            if self._conn is not None:
                self._conn.close()

    def _run(self, sql, args):
        cur = self._connect().execute(sql.replace("?", "%s"), args)
        rows = cur.fetchall() if cur.description is not None else []
        return rows, cur.rowcount

    def _is_driver_error(self, exc) -> bool:
        return isinstance(exc, self._psycopg.Error)

    @contextlib.contextmanager
    def _begin(self):
        with self._connect().transaction():
            yield

    def columns(self, table: str) -> set[str]:
        rows = self.execute("SELECT column_name FROM information_schema.columns WHERE table_name=? "
                            "AND table_schema=current_schema()", (table,)).rows
        return {r["column_name"] for r in rows}

    def probe(self) -> None:
        self.execute("SELECT 1")


def _redacted(url: str) -> str:
    """The URL without its password (for messages and logs)."""
    from urllib.parse import urlsplit, urlunsplit

    parts = urlsplit(url)
    if parts.password is None:
        return url
    netloc = parts.netloc.rsplit("@", 1)
    return urlunsplit(parts._replace(netloc=f"{parts.username}:***@{netloc[-1]}"))
