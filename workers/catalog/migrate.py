"""Schema migrations of the catalog: Alembic, configured from code.

The revisions ship inside the package (``workers/catalog/migrations``), so there
is no ``alembic.ini`` to find: :func:`alembic_config` points Alembic at them
and hands it an open connection. :class:`workers.catalog.Catalog` upgrades to
``head`` when it opens a database; to do it by hand (a deployed PostgreSQL,
say)::

    python -m workers.catalog postgresql+psycopg://user:pw@host:5432/gamut
    python -m workers.catalog sqlite:///gamut.db --revision head

Upgrading is idempotent: at ``head`` it does nothing. Migrations run one
at a time, also across processes (two services, or a service and a sweep
driver, opening a new catalog at once): on PostgreSQL the migration's
transaction first takes the advisory lock :data:`ADVISORY_LOCK_KEY`
(``pg_advisory_xact_lock``, released at commit or rollback); on SQLite it
begins with ``BEGIN IMMEDIATE``, which holds the database's write lock for
the whole migration. The second migration waits, then finds the schema at
``head`` and does nothing. Alembic also keeps the running migration in
module globals (``alembic.context``), so migrations of one process run one
at a time (:data:`MIGRATION_LOCK`) as well.
"""

from __future__ import annotations

import argparse
import os
import threading
from pathlib import Path

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.config import Config
from alembic.migration import MigrationContext
from alembic.util import CommandError
from sqlalchemy import Connection, Engine, text
from sqlalchemy.exc import SQLAlchemyError

from workers.catalog.engine import create_catalog_engine, database_error, mask_url, writer
from workers.catalog.errors import CatalogError
from workers.catalog.models import Base

#: Where the Alembic environment and its revisions live.
MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
#: Held by :func:`upgrade` and :func:`downgrade`: one migration at a time in a process.
MIGRATION_LOCK = threading.RLock()
#: The PostgreSQL advisory lock (a 64-bit key) a migration holds: the first 8 bytes of sha256("gamut catalog migration").
ADVISORY_LOCK_KEY = 0x46A0_FBDD_D28F_E87C


def alembic_config(connection: Connection | None = None, *, engine: Engine | None = None) -> Config:
    """Return an Alembic configuration for the catalog, without an ini file.

    Parameters
    ----------
    connection : sqlalchemy.Connection, optional
        The connection the migrations run on (inside its transaction, which the
        caller commits).
    engine : sqlalchemy.Engine, optional
        Used when no connection is given: the environment opens and commits a
        transaction of its own.

    Returns
    -------
    alembic.config.Config
        For :mod:`alembic.command` (``upgrade``, ``downgrade``, ``check``, ``current``...).
    """
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    if connection is not None:
        config.attributes["connection"] = connection
    if engine is not None:
        config.attributes["engine"] = engine
    return config


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Migrate a catalog database to a revision, in one transaction.

    Parameters
    ----------
    engine : sqlalchemy.Engine
        The catalog's engine (see :func:`workers.catalog.engine.create_catalog_engine`).
    revision : str
        The target revision; ``head`` (the default) is the newest.
    """
    with MIGRATION_LOCK, writer(engine).begin() as connection:
        _lock_migrations(connection)
        command.upgrade(alembic_config(connection), revision)


def downgrade(engine: Engine, revision: str) -> None:
    """Migrate a catalog database back to a revision (``base``: no catalog tables), in one transaction.

    Parameters
    ----------
    engine : sqlalchemy.Engine
        The catalog's engine.
    revision : str
        The target revision.
    """
    with MIGRATION_LOCK, writer(engine).begin() as connection:
        _lock_migrations(connection)
        command.downgrade(alembic_config(connection), revision)


def _lock_migrations(connection: Connection) -> None:
    """Hold the migration lock of the module docstring until ``connection``'s transaction ends."""
    if connection.dialect.name == "postgresql":
        connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": ADVISORY_LOCK_KEY})
    # SQLite: the transaction began with BEGIN IMMEDIATE (writer), which already holds the write lock


def current_revision(engine: Engine) -> str | None:
    """Return the revision a catalog database is at (``None`` for one never migrated).

    Parameters
    ----------
    engine : sqlalchemy.Engine
        The catalog's engine.

    Returns
    -------
    str or None
        The revision id.
    """
    with engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


def schema_differences(engine: Engine) -> list[object]:
    """Compare a database's schema with the models' (Alembic autogenerate's diff).

    Parameters
    ----------
    engine : sqlalchemy.Engine
        The catalog's engine.

    Returns
    -------
    list
        Alembic's list of differences (tables, columns, types, nullability,
        indexes, unique constraints, foreign keys); empty when the database
        matches :data:`workers.catalog.models.Base.metadata`. CHECK constraints are
        not compared by Alembic.
    """
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        return list(compare_metadata(context, Base.metadata))


def main(argv: list[str] | None = None) -> None:
    """Migrate the catalog database named on the command line (``python -m workers.catalog``)."""
    parser = argparse.ArgumentParser(prog="python -m workers.catalog", description="Migrate the gamut catalog database.")
    parser.add_argument("url", nargs="?", default=os.environ.get("GAMUT_DB_URL", "sqlite:///gamut.db"),
                        help="database URL (default $GAMUT_DB_URL, else sqlite:///gamut.db)")
    parser.add_argument("--revision", default="head", help="target revision (default head)")
    args = parser.parse_args(argv)
    try:
        engine = create_catalog_engine(args.url)
        try:
            upgrade(engine, args.revision)
            revision = current_revision(engine)
        except SQLAlchemyError as exc:
            raise database_error(exc, args.url, f"migrate to {args.revision}") from exc
        except CommandError as exc:
            raise CatalogError(f"cannot migrate {mask_url(args.url)} to {args.revision}: {exc}") from exc
        finally:
            engine.dispose()
    except CatalogError as exc:
        parser.exit(1, f"error: {exc}\n")
    print(f"{mask_url(args.url)}: at revision {revision}")
