"""Schema migrations of the catalog: Alembic, configured from code.

The revisions ship inside the package (``workers/catalog/migrations``), so there
is no ``alembic.ini`` to find: :func:`alembic_config` points Alembic at them
and hands it an open connection. :class:`workers.catalog.Catalog` upgrades to
``head`` when it opens a database; to do it by hand (a deployed PostgreSQL,
say)::

    python -m workers.catalog postgresql+psycopg://user:pw@host:5432/gamut
    python -m workers.catalog sqlite:///gamut.db --revision head

Upgrading is idempotent: at ``head`` it does nothing. Alembic keeps the
running migration in module globals (``alembic.context``), so migrations of
one process run one at a time (:data:`MIGRATION_LOCK`): two catalogs opened
at once by two threads (an app's recipe writer and a request of another app
in the same process) would otherwise corrupt each other's run.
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
from sqlalchemy import Connection, Engine
from sqlalchemy.exc import SQLAlchemyError

from workers.catalog.engine import create_catalog_engine, database_error, mask_url
from workers.catalog.errors import CatalogError
from workers.catalog.models import Base

#: Where the Alembic environment and its revisions live.
MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
#: Held by :func:`upgrade` and :func:`downgrade`: one migration at a time in a process.
MIGRATION_LOCK = threading.RLock()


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
    with MIGRATION_LOCK, engine.begin() as connection:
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
    with MIGRATION_LOCK, engine.begin() as connection:
        command.downgrade(alembic_config(connection), revision)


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
