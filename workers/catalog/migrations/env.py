"""Alembic environment of the gamut catalog.

Alembic is configured from code (:func:`workers.catalog.migrate.alembic_config`),
not from an ``alembic.ini``: the caller passes an open connection (or an
engine) through ``config.attributes``. Works for ``upgrade``/``downgrade``,
for autogenerate (``alembic.command.check``, ``revision --autogenerate``) and,
given ``sqlalchemy.url``, for offline SQL scripts. SQLite gets
``render_as_batch`` (it cannot ALTER most things, so changes rebuild tables).
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection, Engine

from workers.catalog.engine import create_catalog_engine
from workers.catalog.models import Base

target_metadata = Base.metadata


def _run_on(connection: Connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=connection.dialect.name == "sqlite",
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    """Run the migrations on the connection or engine the caller passed in ``config.attributes``."""
    config = context.config
    connection: Connection | None = config.attributes.get("connection")
    if connection is not None:
        _run_on(connection)
        return
    engine: Engine | None = config.attributes.get("engine")
    owned = engine is None
    if engine is None:
        engine = create_catalog_engine(config.get_main_option("sqlalchemy.url") or "sqlite:///gamut.db")
    try:
        with engine.begin() as conn:
            _run_on(conn)
    finally:
        if owned:
            engine.dispose()


def run_migrations_offline() -> None:
    """Write the migrations as SQL for ``sqlalchemy.url`` (``alembic upgrade --sql``)."""
    context.configure(
        url=context.config.get_main_option("sqlalchemy.url"),
        target_metadata=target_metadata,
        literal_binds=True,
        dialect_opts={"paramstyle": "named"},
    )
    with context.begin_transaction():
        context.run_migrations()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
