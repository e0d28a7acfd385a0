"""The catalog's database connection: URL parsing, password masking and the engine.

SQLite is the embedded default (one file next to the Zarr store, nothing to
start); PostgreSQL is the deployed one. Only the URL differs:

==============================================  =================================
URL                                             database
==============================================  =================================
``sqlite:///gamut.db``                          file ``gamut.db`` (relative path)
``sqlite:////var/lib/gamut/gamut.db``           absolute path
``postgresql+psycopg://user:pw@host:5432/db``   PostgreSQL through psycopg 3
``postgresql://user:pw@host:5432/db``           the same (psycopg 3 is implied)
==============================================  =================================

SQLite connections are set up for one writing process (the sweep driver) and
any number of readers (the API): foreign keys on (SQLite leaves them off by
default), write-ahead logging for file databases so that readers never block
the writer, a 30 s busy timeout, and transactions that begin at ``BEGIN``
rather than at the first write, so a transaction's reads and writes are one
unit (the pysqlite driver otherwise defers ``BEGIN`` to the first write).

A transaction that will write begins with ``BEGIN IMMEDIATE``: it takes
SQLite's write lock at once, waiting up to the busy timeout for it. A
deferred transaction that reads and then writes cannot wait: when another
connection wrote meanwhile, SQLite refuses its write at once ("database is
locked", whatever the timeout). Writers say so with the execution option
:data:`WRITE_OPTION` (:func:`writer`); readers keep a plain ``BEGIN`` and,
under write-ahead logging, never wait for a writer.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, NoSuchModuleError

from workers.catalog.errors import CatalogError

#: How long a SQLite connection waits for another process's write lock [s].
SQLITE_BUSY_TIMEOUT_S = 30.0
#: How long a PostgreSQL connection attempt may take before it fails [s].
POSTGRES_CONNECT_TIMEOUT_S = 10

#: The execution option that marks a connection's transactions as writes (``BEGIN IMMEDIATE`` on SQLite).
WRITE_OPTION = "gamut_catalog_write"

_URL_HELP = "use e.g. sqlite:///gamut.db or postgresql+psycopg://user:password@host:5432/gamut (setting GAMUT_DB_URL)"
_PASSWORD_IN_TEXT = re.compile(r"(?P<head>[a-zA-Z][a-zA-Z0-9+.\-]*://[^:/@\s]*:)[^@\s]*(?P<tail>@)")


def mask_url(url: str | URL) -> str:
    """Return a database URL with its password replaced by ``***``.

    Parameters
    ----------
    url : str or sqlalchemy.engine.URL
        The URL, parsed or not. Text that does not parse as a URL is masked by
        pattern (anything between ``user:`` and ``@``).

    Returns
    -------
    str
        The URL, safe to log or to show in an error message.
    """
    if isinstance(url, URL):
        return url.render_as_string(hide_password=True)
    try:
        return make_url(url).render_as_string(hide_password=True)
    except (ArgumentError, ValueError):
        return _PASSWORD_IN_TEXT.sub(r"\g<head>***\g<tail>", url)


def parse_url(url: str) -> URL:
    """Parse a catalog URL, choosing psycopg 3 for a bare ``postgresql://``.

    Parameters
    ----------
    url : str
        A SQLAlchemy database URL (see the module's table).

    Returns
    -------
    sqlalchemy.engine.URL
        The parsed URL.

    Raises
    ------
    CatalogError
        If the text is not a database URL.
    """
    try:
        parsed = make_url(url)
    except (ArgumentError, ValueError) as exc:
        raise CatalogError(f"malformed catalog database URL {mask_url(url)!r} ({exc}); {_URL_HELP}") from None
    if parsed.drivername in ("postgresql", "postgres"):
        parsed = parsed.set(drivername="postgresql+psycopg")
    return parsed


def create_catalog_engine(url: str) -> Engine:
    """Create the engine for a catalog URL, with the connection settings of the module docstring.

    No connection is opened here: an unreachable server shows up at the first
    query.

    Parameters
    ----------
    url : str
        A SQLAlchemy database URL (see the module's table).

    Returns
    -------
    sqlalchemy.Engine
        The engine; the caller disposes of it.

    Raises
    ------
    CatalogError
        If the URL is malformed or names a database SQLAlchemy has no driver for.
    """
    parsed = parse_url(url)
    backend = parsed.get_backend_name()
    kwargs: dict[str, Any] = {}
    if backend == "sqlite":
        kwargs["connect_args"] = {"check_same_thread": False, "timeout": SQLITE_BUSY_TIMEOUT_S}
        if parsed.database not in (None, "", ":memory:") and not str(parsed.database).startswith("file:"):
            folder = Path(str(parsed.database)).parent
            try:
                folder.mkdir(parents=True, exist_ok=True)  # the embedded default makes its folder
            except OSError as exc:
                raise CatalogError(f"cannot create the folder {folder} of the catalog {mask_url(parsed)!r}: "
                                   f"{exc.strerror or exc}; {_URL_HELP}") from None
    elif backend == "postgresql":
        kwargs["connect_args"] = {"connect_timeout": POSTGRES_CONNECT_TIMEOUT_S}
        kwargs["pool_pre_ping"] = True
    try:
        engine = create_engine(parsed, **kwargs)
    except (ArgumentError, NoSuchModuleError, ImportError) as exc:
        raise CatalogError(f"cannot use catalog database URL {mask_url(parsed)!r} ({exc}); {_URL_HELP}") from None
    if backend == "sqlite":
        _configure_sqlite(engine, in_memory=parsed.database in (None, "", ":memory:"))
    return engine


def _configure_sqlite(engine: Engine, *, in_memory: bool) -> None:
    """Install the SQLite connection hooks of the module docstring on an engine."""

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        # autocommit at the driver level, so that the "begin" hook below decides where transactions start
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        try:
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute(f"PRAGMA busy_timeout={int(SQLITE_BUSY_TIMEOUT_S * 1000)}")
            if not in_memory:
                cursor.execute("PRAGMA journal_mode=WAL")
                # in WAL mode, NORMAL syncs at checkpoints, not at every commit: a crash of the program loses
                # nothing and the file cannot be corrupted; a power cut may lose the last commits
                cursor.execute("PRAGMA synchronous=NORMAL")
        finally:
            cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Any) -> None:
        write = connection.get_execution_options().get(WRITE_OPTION, False)
        connection.exec_driver_sql("BEGIN IMMEDIATE" if write else "BEGIN")


def writer(engine: Engine) -> Engine:
    """Return ``engine`` for transactions that write: on SQLite they begin with ``BEGIN IMMEDIATE``.

    Parameters
    ----------
    engine : sqlalchemy.Engine
        A catalog engine (:func:`create_catalog_engine`).

    Returns
    -------
    sqlalchemy.Engine
        The same engine and pool with :data:`WRITE_OPTION` set; on other backends the option does nothing.
    """
    return engine.execution_options(**{WRITE_OPTION: True})


def database_error(exc: BaseException, url: str, doing: str) -> CatalogError:
    """Return a :class:`CatalogError` for a driver error, naming the (masked) URL and what to check.

    Parameters
    ----------
    exc : BaseException
        The error SQLAlchemy raised (its driver's message is kept, first line only).
    url : str
        The catalog URL, masked or not.
    doing : str
        What the catalog was doing ("open the catalog", "create sweep 'x'"...).

    Returns
    -------
    CatalogError
        To be raised ``from exc``.
    """
    try:
        sqlite = make_url(url).get_backend_name() == "sqlite"
    except (ArgumentError, ValueError):
        sqlite = False
    if sqlite:
        advice = "check that the file's directory exists and is writable, and that the file is a gamut catalog"
    else:
        advice = "check that the database server is running and reachable and that the URL (GAMUT_DB_URL) names it"
    return CatalogError(
        f"cannot {doing}: catalog database {mask_url(url)} failed ({driver_message(exc)}); {advice}; "
        "a missing table means an unmigrated schema (python -m workers.catalog URL)"
    )


def driver_message(exc: BaseException) -> str:
    """Return the first line of the database driver's message behind a SQLAlchemy error.

    Parameters
    ----------
    exc : BaseException
        A SQLAlchemy error (its ``orig`` is the driver's) or any exception.

    Returns
    -------
    str
        The message's first line, without SQLAlchemy's SQL echo.
    """
    orig = getattr(exc, "orig", None) or exc
    return (str(orig).strip().splitlines() or [type(orig).__name__])[0]
