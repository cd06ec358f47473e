"""A throwaway PostgreSQL server for slow tests: initdb a cluster in a temp folder, start it on a free
127.0.0.1 port, create a database, yield its SQLAlchemy URL, then stop it and remove the folder.

``postgres_server()`` is the context manager; ``postgres_url`` the pytest fixture (it skips, naming why,
when no PostgreSQL binaries or no psycopg driver can be had). The binaries are found under
``$PG_BIN``, ``/usr/lib/postgresql/<version>/bin`` or on PATH; when none is there, we are root and
apt-get exists, Debian's ``postgresql`` package is installed. PostgreSQL refuses to run as root, so as
root the cluster belongs to the ``postgres`` user (``runuser -u postgres``).
"""

from __future__ import annotations

import os
import pwd
import secrets
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import pytest

DB_NAME = "survey"
DB_USER = "survey"
START_TIMEOUT_S = 60


class PostgresUnavailable(RuntimeError):
    """No PostgreSQL server can be started here (the message says why)."""


@dataclass(frozen=True)
class PostgresServer:
    """A running throwaway server."""

    url: str  # postgresql+psycopg://survey:<password>@127.0.0.1:<port>/survey
    port: int
    root: Path  # temp folder holding data/, the socket and the log
    bin_dir: Path

    @property
    def log(self) -> Path:
        return self.root / "postgres.log"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def find_pg_bin() -> Path | None:
    """The folder holding initdb/pg_ctl/postgres, or None."""
    candidates = []
    if os.environ.get("PG_BIN"):
        candidates.append(Path(os.environ["PG_BIN"]))
    versions = sorted(Path("/usr/lib/postgresql").glob("*/bin"),
                      key=lambda p: int(p.parent.name) if p.parent.name.isdigit() else 0, reverse=True)
    candidates.extend(versions)
    which = shutil.which("pg_ctl")
    if which:
        candidates.append(Path(which).resolve().parent)
    for c in candidates:
        if all((c / exe).is_file() for exe in ("initdb", "pg_ctl", "postgres")):
            return c
    return None


def ensure_pg_bin(*, install: bool = True) -> Path:
    """The PostgreSQL binaries, installing Debian's ``postgresql`` (as root, with apt-get) if missing."""
    found = find_pg_bin()
    if found is not None:
        return found
    if not install:
        raise PostgresUnavailable("no PostgreSQL binaries (initdb, pg_ctl, postgres) found")
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        raise PostgresUnavailable("no PostgreSQL binaries, and cannot install them (needs root and apt-get)")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    cmd = ["apt-get", "install", "-y", "-qq", "--no-install-recommends", "postgresql"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    if r.returncode != 0:  # a stale package list: update it once and try again
        subprocess.run(["apt-get", "update", "-qq"], env=env, capture_output=True, timeout=600)
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    found = find_pg_bin()
    if found is None:
        tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["?"]
        raise PostgresUnavailable(f"apt-get install postgresql failed: {tail[0]}")
    return found


def _as_owner(cmd: list[str]) -> list[str]:
    """``cmd`` run as the postgres user when we are root (PostgreSQL refuses to run as root)."""
    if os.geteuid() != 0:
        return cmd
    runuser = shutil.which("runuser")
    if runuser:
        return [runuser, "-u", "postgres", "--", *cmd]
    return ["su", "postgres", "-s", "/bin/sh", "-c", " ".join(map(_quote, cmd))]


def _quote(s: str) -> str:
    import shlex

    return shlex.quote(s)


def _run(cmd: list[str], *, timeout: float, what: str) -> None:
    r = subprocess.run(_as_owner(cmd), capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise PostgresUnavailable(f"{what} failed (exit {r.returncode}): {(r.stderr or r.stdout).strip()[-800:]}")


def _stop(bin_dir: Path, data: Path) -> None:
    """Stop the server in ``data`` (fast, then immediate, then SIGKILL of its postmaster)."""
    if not (data / "postmaster.pid").exists():
        return
    for mode in ("fast", "immediate"):
        r = subprocess.run(_as_owner([str(bin_dir / "pg_ctl"), "-D", str(data), "-m", mode, "-w", "-t", "20", "stop"]),
                           capture_output=True, text=True, timeout=60)
        if r.returncode == 0:
            return
    try:
        pid = int((data / "postmaster.pid").read_text().split()[0])
        os.kill(pid, signal.SIGKILL)
        time.sleep(1)
    except (OSError, ValueError, IndexError):
        pass


@contextmanager
def postgres_server(dbname: str = DB_NAME, *, install: bool = True) -> Iterator[PostgresServer]:
    """Start a throwaway PostgreSQL server with database ``dbname``; stop it and remove its files after.

    The superuser ``survey`` has a random password (scram-sha-256 on TCP), so the URL carries a
    password, as a hosted survey's does. Raises PostgresUnavailable when no server can be had.
    """
    try:
        import psycopg  # the driver the URL names
    except ImportError:
        raise PostgresUnavailable("the psycopg driver is not installed (pip install -e '.[postgres]')") from None
    bin_dir = ensure_pg_bin(install=install)
    root = Path(tempfile.mkdtemp(prefix="claysculpt-pg-"))
    data = root / "data"
    password = secrets.token_hex(12)
    try:
        if os.geteuid() == 0:
            try:
                pw = pwd.getpwnam("postgres")
            except KeyError:
                raise PostgresUnavailable("running as root but there is no 'postgres' user to own the cluster") from None
            os.chown(root, pw.pw_uid, pw.pw_gid)
        root.chmod(0o700)
        pwfile = root / "pw"
        pwfile.write_text(password + "\n")
        if os.geteuid() == 0:
            os.chown(pwfile, pw.pw_uid, pw.pw_gid)
        _run([str(bin_dir / "initdb"), "-D", str(data), "-U", DB_USER, "--pwfile", str(pwfile), "-A", "scram-sha-256",
              "-E", "UTF8", "--locale", "C", "--no-sync"], timeout=120, what="initdb")
        pwfile.unlink()
        port = _free_port()
        opts = (f"-p {port} -c listen_addresses=127.0.0.1 -c unix_socket_directories={root} "
                "-c max_connections=200 -c fsync=off -c full_page_writes=off")
        log = root / "postgres.log"
        try:
            _run([str(bin_dir / "pg_ctl"), "-D", str(data), "-l", str(log), "-o", opts, "-w", "-t", str(START_TIMEOUT_S),
                  "start"], timeout=START_TIMEOUT_S + 30, what="pg_ctl start")
        except PostgresUnavailable as e:
            tail = log.read_text(errors="replace")[-800:] if log.exists() else ""
            raise PostgresUnavailable(f"{e}\n{tail}") from None
        with psycopg.connect(host="127.0.0.1", port=port, user=DB_USER, password=password, dbname="postgres",
                             autocommit=True, connect_timeout=10) as conn:
            conn.execute(f'CREATE DATABASE "{dbname}"')
        url = f"postgresql+psycopg://{DB_USER}:{password}@127.0.0.1:{port}/{dbname}"
        yield PostgresServer(url=url, port=port, root=root, bin_dir=bin_dir)
    finally:
        try:
            _stop(bin_dir, data)
        finally:
            shutil.rmtree(root, ignore_errors=True)


@pytest.fixture
def postgres_url() -> Iterator[str]:
    """The URL of a fresh PostgreSQL database on a throwaway server (skips, saying why, when none can run)."""
    with ExitStack() as stack:
        try:
            server = stack.enter_context(postgres_server())
        except PostgresUnavailable as e:
            pytest.skip(f"no PostgreSQL server: {e}")
        yield server.url
