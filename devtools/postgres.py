"""A real PostgreSQL server for the test session and the soak (bench/soak.py): its own cluster in a temporary
folder, on a loopback port.

The server binaries (`initdb`, `pg_ctl`) come from PATH or Debian's `postgresql`
package (/usr/lib/postgresql/N/bin). PostgreSQL refuses to run as root, so under
root the cluster belongs to `nobody` and the binaries run through
`setpriv --reuid` (util-linux). Each test gets a database of its own, empty or
copied from a template database (`CREATE DATABASE … TEMPLATE`, a file copy on the
server: milliseconds, where running the migrations takes seconds).

The server is the test session's child (not daemonized by `pg_ctl`) with a
parent-death signal, so a session killed from outside takes it along instead of
leaving it running.
"""

from __future__ import annotations

import glob
import os
import shutil
import signal
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

from devtools.processes import free_port

USER = "demcal"


def server_binaries() -> Path | None:
    found = shutil.which("pg_ctl")
    if found:
        return Path(found).parent
    versions = sorted(glob.glob("/usr/lib/postgresql/*/bin/pg_ctl"))
    return Path(versions[-1]).parent if versions else None


class PostgresServer:
    def __init__(self) -> None:
        binaries = server_binaries()
        if binaries is None:
            raise RuntimeError("PostgreSQL's server binaries are missing: apt-get install postgresql")
        self.binaries = binaries
        self.directory = Path(tempfile.mkdtemp(prefix="demcal-postgres-"))
        self.data = self.directory / "data"
        self.port = free_port()
        self._as_owner: list[str] = []
        if os.geteuid() == 0:
            self._as_owner = ["--reuid=nobody", "--regid=nogroup", "--clear-groups"]
            os.chown(self.directory, 65534, 65534)
        subprocess.run(self._command("initdb", "-D", str(self.data), "-U", USER, "--auth=trust", "--no-sync",
                                     "-E", "UTF8"), check=True, capture_output=True, cwd=self.directory)
        self._log = open(self.directory / "server.log", "wb")
        self._server = self._start()
        self._wait_until_ready()

    def _start(self) -> subprocess.Popen:
        # Durability off: a test cluster is thrown away; listening on loopback only, the socket in its own folder.
        return subprocess.Popen(
            self._command("postgres", "-D", str(self.data), "-p", str(self.port), "-c", "listen_addresses=127.0.0.1",
                          "-k", str(self.directory), "-c", "fsync=off", "-c", "synchronous_commit=off",
                          "-c", "full_page_writes=off", "-c", "max_connections=300"),
            stdout=self._log, stderr=subprocess.STDOUT, cwd=self.directory)

    def restart(self, down_s: float = 0.0) -> None:
        """A fast shutdown (open connections are cut, running transactions rolled back), `down_s` seconds with no
        server, and the same cluster started again on the same port: what a database restart looks like to its
        clients (the soak, bench/soak.py)."""
        self._server.send_signal(signal.SIGINT)
        self._server.wait(timeout=60)
        time.sleep(down_s)
        self._server = self._start()
        self._wait_until_ready()

    def _command(self, program: str, *arguments: str) -> list[str]:
        return ["setpriv", *self._as_owner, "--pdeathsig", "KILL", "--", str(self.binaries / program), *arguments]

    def _wait_until_ready(self, timeout_s: float = 60.0) -> None:
        import psycopg

        deadline = time.monotonic() + timeout_s
        while True:
            if self._server.poll() is not None:
                raise RuntimeError(f"PostgreSQL exited at start: {(self.directory / 'server.log').read_text()}")
            try:
                psycopg.connect(f"host=127.0.0.1 port={self.port} user={USER} dbname=postgres", connect_timeout=2
                                ).close()
                return
            except psycopg.OperationalError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    def new_database_url(self, template: str | None = None) -> str:
        """A fresh database's SQLAlchemy URL: empty, or a copy of the database named `template`."""
        return self.create_database(f"test_{uuid.uuid4().hex[:16]}", template)

    def create_database(self, name: str, template: str | None = None) -> str:
        """Creates the database `name`, empty or a copy of `template` (which must have no open connection:
        PostgreSQL refuses to copy a database in use), and returns its SQLAlchemy URL."""
        import psycopg

        copy_of = f' TEMPLATE "{template}"' if template else ""
        with psycopg.connect(f"host=127.0.0.1 port={self.port} user={USER} dbname=postgres",
                             autocommit=True) as connection:
            connection.execute(f'CREATE DATABASE "{name}"{copy_of}')
        return f"postgresql+psycopg://{USER}@127.0.0.1:{self.port}/{name}"

    def stop(self) -> None:
        self._server.send_signal(signal.SIGQUIT)  # PostgreSQL's immediate shutdown
        self._server.wait(timeout=60)
        self._log.close()
        shutil.rmtree(self.directory, ignore_errors=True)
