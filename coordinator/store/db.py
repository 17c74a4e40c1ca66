"""Opening the SQLite store: WAL, busy timeout, the schema check, migrations.

A database is only used when its Alembic revision is this code's head. A
new file is created at head; an older revision is refused with the command
that upgrades it (``duo db upgrade PATH``); an unknown (newer) revision or a
file that is not a store is refused outright. Nothing is ever changed to make
a mismatched database fit.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, create_engine, event, inspect
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

MIGRATIONS = Path(__file__).with_name("migrations")
BUSY_TIMEOUT_MS = 30_000
EXPECTED_TABLES = {"runs", "iterations", "evaluations", "checkpoints"}


class StorageError(RuntimeError):
    """Any failure of the store, with a message that says what to do."""


def _alembic_config(url: str) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", url)
    return cfg


def head_revision() -> str:
    """The schema revision this code writes and reads."""
    head = ScriptDirectory.from_config(_alembic_config("sqlite://")).get_current_head()
    assert head is not None  # the package ships at least one revision
    return head


def known_revisions() -> set[str]:
    return {
        s.revision
        for s in ScriptDirectory.from_config(_alembic_config("sqlite://")).walk_revisions()
    }


def make_engine(path: Path, readonly: bool = False) -> Engine:
    """An engine on ``path`` with WAL, a busy timeout and foreign keys on every connection.

    WAL lets the API and ``duo runs`` read while the coordinator writes;
    ``synchronous=NORMAL`` keeps committed transactions across a crash of
    the process (SIGKILL), which is the failure this store is designed for.
    """
    engine = create_engine(
        f"sqlite:///{path}", connect_args={"timeout": BUSY_TIMEOUT_MS / 1000}, future=True
    )

    @event.listens_for(engine, "connect")
    def _pragmas(dbapi_conn: sqlite3.Connection, _record: object) -> None:
        cur = dbapi_conn.cursor()
        cur.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        if not readonly:
            cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.execute("PRAGMA foreign_keys=ON")
        if readonly:
            cur.execute("PRAGMA query_only=ON")
        cur.close()

    return engine


def check_schema(engine: Engine, path: Path) -> bool:
    """Verify a database is a store at head; return False if it is empty (no tables).

    Run it on a read-only engine: it must not change a file it refuses (even
    switching the journal to WAL rewrites the header).

    Raises:
        StorageError: not a store, or at another revision (nothing is changed).
    """
    try:
        with engine.connect() as conn:
            tables = set(inspect(conn).get_table_names())
            current = MigrationContext.configure(conn).get_current_revision()
    except SQLAlchemyError as err:
        raise StorageError(f"{path} is not a readable SQLite database: {err}") from err
    head = head_revision()
    if current is None:
        if tables:
            raise StorageError(
                f"{path} is a SQLite database but not a duo run store (tables: {sorted(tables)}); "
                "refusing to touch it. Use another run_dir."
            )
        return False
    if current == head:
        missing = EXPECTED_TABLES - tables
        if missing:
            raise StorageError(
                f"{path} is at schema revision {head} but lacks tables {sorted(missing)}"
            )
        return True
    if current in known_revisions():
        raise StorageError(
            f"{path} has store schema revision {current}, this code needs {head}. "
            f"Nothing was changed. Back it up, then run: duo db upgrade {path}"
        )
    raise StorageError(
        f"{path} has store schema revision {current!r}, unknown to this code (head {head}); "
        "it was probably written by a newer version. Nothing was changed."
    )


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Apply migrations up to ``revision`` on ``engine``'s database."""
    cfg = _alembic_config(str(engine.url))
    try:
        with engine.begin() as conn:
            cfg.attributes["connection"] = conn
            command.upgrade(cfg, revision)
    except SQLAlchemyError as err:
        raise StorageError(f"migrating {engine.url.database} failed: {err}") from err


class SessionFactory:
    """The one session helper: commit on success, rollback and wrap errors otherwise."""

    def __init__(self, engine: Engine, path: Path) -> None:
        self._make = sessionmaker(engine, expire_on_commit=False)
        self._path = path

    @contextmanager
    def __call__(self) -> Iterator[Session]:
        session = self._make()
        try:
            yield session
            session.commit()
        except SQLAlchemyError as err:
            session.rollback()
            raise StorageError(f"store {self._path}: {type(err).__name__}: {err}") from err
        except BaseException:
            session.rollback()
            raise
        finally:
            session.close()
