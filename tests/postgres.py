"""A real PostgreSQL server for the test session: its own cluster in a temporary folder, on a loopback port.

The server binaries (`initdb`, `pg_ctl`) come from PATH or Debian's `postgresql`
package (/usr/lib/postgresql/N/bin). PostgreSQL refuses to run as root, so under
root the cluster belongs to `nobody` and the binaries run through
`setpriv --reuid` (util-linux). Each test gets a database of its own.
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import tempfile
import uuid
from pathlib import Path

from tests.processes import free_port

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
            self._as_owner = ["setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups", "--"]
            os.chown(self.directory, 65534, 65534)
        self._run("initdb", "-D", str(self.data), "-U", USER, "--auth=trust", "--no-sync", "-E", "UTF8")
        # Durability off: a test cluster is thrown away; listening on loopback only, the socket in its own folder.
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.directory / "server.log"), "-w", "-o",
                  f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.directory} -c fsync=off "
                  "-c synchronous_commit=off -c full_page_writes=off -c max_connections=300", "start")

    def _run(self, program: str, *arguments: str) -> None:
        subprocess.run([*self._as_owner, str(self.binaries / program), *arguments], check=True,
                       capture_output=True, cwd=self.directory)

    def new_database_url(self) -> str:
        """A fresh, empty database's SQLAlchemy URL."""
        import psycopg

        name = f"test_{uuid.uuid4().hex[:16]}"
        with psycopg.connect(f"host=127.0.0.1 port={self.port} user={USER} dbname=postgres",
                             autocommit=True) as connection:
            connection.execute(f'CREATE DATABASE "{name}"')
        return f"postgresql+psycopg://{USER}@127.0.0.1:{self.port}/{name}"

    def stop(self) -> None:
        self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop")
        shutil.rmtree(self.directory, ignore_errors=True)
