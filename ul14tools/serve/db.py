"""Engines for SQLite and PostgreSQL, and the Alembic migrations run from code.

SQLite: every transaction is ``BEGIN IMMEDIATE`` (the write lock is taken at its start, so a
read-then-write transaction such as a quota check cannot interleave with another), WAL so that
readers do not wait, and a busy timeout so that writers queue instead of failing.
PostgreSQL: psycopg 3; the row locks that serialise claims and quotas are taken in jobs.py and
store.py."""
from __future__ import annotations

from pathlib import Path

from sqlalchemy import create_engine, event, inspect
from sqlalchemy.engine import Connection, Engine, make_url

MIGRATIONS = Path(__file__).with_name("migrations")
SQLITE_BUSY_TIMEOUT_S = 60


def normal_url(url: str) -> str:
    """``postgresql://`` and ``postgres://`` mean psycopg 3 here (SQLAlchemy's default driver
    for them is psycopg2, which the extra does not install)."""
    for prefix in ("postgresql://", "postgres://"):
        if url.startswith(prefix):
            return "postgresql+psycopg://" + url[len(prefix):]
    return url


def check_url(url: str) -> str:
    """A URL of a back end this server supports, or a ValueError in one line."""
    try:
        parsed = make_url(normal_url(url))
    except Exception:  # SQLAlchemy's ArgumentError: not a URL at all
        raise ValueError(f"--db {url!r} is not a database URL; give sqlite:///PATH or "
                         "postgresql://USER@HOST/DB") from None
    if parsed.get_backend_name() not in ("sqlite", "postgresql"):
        raise ValueError(f"--db {url!r}: only SQLite and PostgreSQL are supported; give sqlite:///PATH "
                         "or postgresql://USER@HOST/DB")
    return normal_url(url)


def make_engine(url: str) -> Engine:
    url = check_url(url)
    if make_url(url).get_backend_name() == "sqlite":
        engine = create_engine(url, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_S})

        @event.listens_for(engine, "connect")
        def _connect(dbapi_connection, _record):
            dbapi_connection.isolation_level = None  # the driver's own BEGIN is replaced below
            cursor = dbapi_connection.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.close()

        @event.listens_for(engine, "begin")
        def _begin(conn):
            conn.exec_driver_sql("BEGIN IMMEDIATE")

        return engine
    return create_engine(url, pool_pre_ping=True)


def alembic_config(connection: Connection):
    from alembic.config import Config

    cfg = Config()  # no alembic.ini: everything is set here
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.attributes["connection"] = connection
    return cfg


def head_revision() -> str:
    from alembic.script import ScriptDirectory

    cfg = alembic_config(None)
    return ScriptDirectory.from_config(cfg).get_current_head()


def current_revision(engine: Engine) -> str | None:
    from alembic.runtime.migration import MigrationContext

    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def tables(engine: Engine) -> list[str]:
    return sorted(inspect(engine).get_table_names())


def migrate(engine: Engine, revision: str = "head", then=None) -> None:
    """Bring the schema to ``revision``, in one transaction (PostgreSQL's DDL is transactional:
    a failed upgrade leaves the database as it was); ``then(connection)`` runs in it too (an
    import whose rows fail leaves no tables behind)."""
    from alembic import command

    with engine.begin() as conn:
        command.upgrade(alembic_config(conn), revision)
        if then is not None:
            then(conn)
