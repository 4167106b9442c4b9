"""Alembic environment: migrations run on the connection the service hands over."""

from alembic import context
from sqlalchemy import create_engine

from service.models import Base

target_metadata = Base.metadata
config = context.config


def run():
    conn = config.attributes.get("connection")
    if conn is None:
        engine = create_engine(config.get_main_option("sqlalchemy.url"))
        with engine.connect() as conn:
            _migrate(conn)
    else:
        _migrate(conn)


def _migrate(conn):
    context.configure(connection=conn, target_metadata=target_metadata,
                      render_as_batch=conn.dialect.name == "sqlite")
    with context.begin_transaction():
        context.run_migrations()
    if conn.in_transaction():
        conn.commit()


run()
