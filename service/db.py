"""Database engines. SQLite: WAL, a busy timeout, and BEGIN IMMEDIATE for writes, so a
write transaction takes the lock up front instead of failing halfway ("database is
locked"); PostgreSQL: plain transactions (claims use FOR UPDATE SKIP LOCKED)."""

from contextlib import contextmanager
from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import create_engine, event
from sqlalchemy.engine import Engine

MIGRATIONS = Path(__file__).resolve().parent / "migrations"
MIGRATION_LOCK = 7_246_001  # pg_advisory_lock key for schema upgrades


class Database:
    """One engine, with `write()` and `read()` transactions as connections. On SQLite a
    statement waits up to busy_timeout_s for a lock before "database is locked"."""

    def __init__(self, url: str, busy_timeout_s: float = 60.0):
        self.url = url
        self.is_sqlite = url.startswith("sqlite")
        if self.is_sqlite:
            self.engine = create_engine(url, connect_args={"timeout": busy_timeout_s,
                                                           "check_same_thread": False},
                                        pool_size=8, max_overflow=16)
            _sqlite_setup(self.engine, busy_timeout_s)
        else:
            self.engine = create_engine(url, pool_pre_ping=True, pool_size=10,
                                        max_overflow=20)

    @contextmanager
    def write(self):
        with self.engine.connect() as conn:
            conn.info["immediate"] = True
            try:
                with conn.begin():
                    yield conn
            finally:
                conn.info["immediate"] = False

    @contextmanager
    def read(self):
        with self.engine.connect() as conn:
            with conn.begin():
                yield conn

    def upgrade(self):
        """Bring the schema to the newest migration (Alembic). Several processes may
        start at once (service, workers): migrations are serialized by an advisory lock
        on PostgreSQL and by BEGIN IMMEDIATE on SQLite, so the later ones find the
        schema current."""
        cfg = Config()
        cfg.set_main_option("script_location", str(MIGRATIONS))
        cfg.set_main_option("sqlalchemy.url", self.url.replace("%", "%%"))
        with self.engine.connect() as conn:
            if self.is_sqlite:
                conn.info["immediate"] = True
            else:
                conn.exec_driver_sql(f"SELECT pg_advisory_lock({MIGRATION_LOCK})")
                conn.commit()
            try:
                cfg.attributes["connection"] = conn
                command.upgrade(cfg, "head")
            finally:
                if self.is_sqlite:
                    conn.info["immediate"] = False
                else:
                    conn.rollback()
                    conn.exec_driver_sql(f"SELECT pg_advisory_unlock({MIGRATION_LOCK})")
                    conn.commit()

    def dispose(self):
        self.engine.dispose()


def _sqlite_setup(engine: Engine, busy_timeout_s: float):
    @event.listens_for(engine, "connect")
    def _connect(dbapi_conn, _record):
        dbapi_conn.isolation_level = None  # the driver must not BEGIN by itself
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute(f"PRAGMA busy_timeout={int(busy_timeout_s * 1000)}")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.close()

    @event.listens_for(engine, "begin")
    def _begin(conn):
        conn.exec_driver_sql("BEGIN IMMEDIATE" if conn.info.get("immediate") else "BEGIN")
