"""Engines, sessions and the schema-version check."""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Callable, TypeVar

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import InterfaceError, OperationalError
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import NullPool

from demcal.settings import Settings

MIGRATIONS_DIR = Path(__file__).resolve().parent.parent / "migrations"
UPGRADE_COMMAND = "demcal-admin upgrade"


API_THREADS = 40
"""The threads FastAPI runs synchronous routes and dependencies in (AnyIO's default limiter)."""


class SchemaOutdated(RuntimeError):
    pass


def create_database_engine(database_url: str, busy_timeout_ms: int = 30_000, pool_size: int = API_THREADS,
                           max_overflow: int = 20, pool_timeout_s: float = 30.0) -> Engine:
    url = make_url(database_url)
    if url.get_backend_name() != "sqlite":
        # The API never lets more requests hold a session than pool_size + max_overflow (service/deps.py).
        return create_engine(url, pool_pre_ping=True, pool_size=pool_size, max_overflow=max_overflow,
                             pool_timeout=pool_timeout_s)
    connect_args = {"timeout": busy_timeout_ms / 1000.0, "check_same_thread": False}
    if url.database in (None, "", ":memory:"):
        engine = create_engine(url, poolclass=NullPool, connect_args=connect_args)
    else:
        Path(str(url.database)).parent.mkdir(parents=True, exist_ok=True)
        # Connections are kept, as on PostgreSQL: opening one and setting its pragmas was a tenth of a status
        # poll's CPU (docs/load_test.md, the profile). The API never lets more requests hold a session than
        # pool_size + max_overflow (service/deps.py), so threads cannot starve waiting for one.
        engine = create_engine(url, pool_size=pool_size, max_overflow=max_overflow, pool_timeout=pool_timeout_s,
                               connect_args=connect_args)

    @event.listens_for(engine, "connect")
    def _sqlite_pragmas(dbapi_connection, _record):
        # WAL lets the API read while a worker writes; the busy timeout makes
        # a writer wait for another instead of failing at once.
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    return engine


def engine_from_settings(settings: Settings) -> Engine:
    return create_database_engine(settings.database_url, settings.sqlite_busy_timeout_ms, settings.database_pool_size,
                                  settings.database_max_overflow, settings.database_pool_timeout_s)


def create_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


def _alembic_config(database_url: str) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    config.set_main_option("sqlalchemy.url", database_url.replace("%", "%%"))
    return config


def upgrade_database(database_url: str) -> None:
    command.upgrade(_alembic_config(database_url), "head")


def head_revision() -> str:
    head = ScriptDirectory.from_config(_alembic_config("sqlite://")).get_current_head()
    if head is None:
        raise RuntimeError("the migrations folder holds no revision")
    return head


def check_schema(engine: Engine) -> None:
    """Refuse to run on a database that is empty or not at the latest migration."""
    with engine.connect() as connection:
        current = MigrationContext.configure(connection).get_current_revision()
    head = head_revision()
    if current != head:
        state = "empty" if current is None else f"at revision {current}"
        raise SchemaOutdated(
            f"the database {engine.url.render_as_string(hide_password=True)} is {state}, "
            f"demcal needs revision {head}: run `{UPGRADE_COMMAND}` (with the same DEMCAL_DATABASE_URL) to migrate it"
        )


def database_health(engine: Engine) -> tuple[dict, str | None]:
    """Which database the engine uses (its password hidden), and why it does not answer (None when it does)."""
    described = {"backend": engine.url.get_backend_name(), "url": engine.url.render_as_string(hide_password=True)}
    try:
        with engine.connect() as connection:
            connection.execute(text("SELECT 1"))
    except OperationalError as error:
        return described, str(error.orig)[:300]
    return described, None


T = TypeVar("T")

DATABASE_UNAVAILABLE = (OperationalError, InterfaceError)
"""What a database that does not answer raises: down, restarting, its connection cut, or (SQLite) locked."""


def retry_while_unavailable(action: Callable[[], T], patience_s: float, what: str,
                            wait: Callable[[float], object] | None = None) -> T:
    """`action()`, tried again while the database is unavailable, waiting 0.5, 1, 2, then 5 s between tries, for
    up to `patience_s` in all; then the last error is raised. `action` must be one transaction: a failed try has
    written nothing."""
    deadline, delay = time.monotonic() + patience_s, 0.5
    while True:
        try:
            return action()
        except DATABASE_UNAVAILABLE as error:
            if time.monotonic() + delay > deadline:
                raise
            first_line = str(error).splitlines()[0] if str(error) else type(error).__name__
            logging.getLogger("demcal.storage").warning("%s: the database is unavailable (%s); trying again in "
                                                        "%.1f s", what, first_line, delay)
            (wait or time.sleep)(delay)
            delay = min(2 * delay, 5.0)
