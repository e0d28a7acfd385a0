"""What the routes depend on: the process's services, built once by :func:`api.app.create_app`, as FastAPI dependencies.

A route asks for what it needs by type (``settings: SettingsDep``, ``catalog: CatalogDep``, ...); FastAPI
hands it the object of the app that serves the request (``request.app.state.services``). Nothing here reads the
environment: the settings are read once per process and passed down. The dependencies are coroutines, so FastAPI
calls them on the event loop rather than handing each to a worker thread; only :data:`CatalogDep` (whose first
call opens and may migrate the database) runs in a thread.

The API key is a security scheme (:data:`api_key_header`, the ``X-API-Key`` header, in the OpenAPI schema):
:func:`require_api_key` guards every route but the health routes and the documentation, and enforces it where
``settings.requires_key`` (deployed, or a key other than the placeholder set).
"""

from __future__ import annotations

import hmac
import threading
from dataclasses import dataclass, field
from typing import Annotated, Any

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader

from api.errors import ApiError
from api.matching import MatchService
from api.recipes import RecipeStore
from api.settings import Settings
from api.svbrdf import JobStore
from workers.catalog import Catalog

#: the header that carries the API key
API_KEY_HEADER = "X-API-Key"

api_key_header = APIKeyHeader(name=API_KEY_HEADER, scheme_name="ApiKey", auto_error=False,
                              description="The service's secret (GAMUT_API_KEY); required when the service sets one.")


class LazyCatalog:
    """The app's catalog, opened on first use by whichever request thread comes first (and again after a failure)."""

    def __init__(self, settings: Settings) -> None:
        self._settings = settings
        self._lock = threading.Lock()
        self._catalog: Catalog | None = None

    def get(self) -> Catalog:
        """Return the catalog, opening it (and migrating it when embedded) at the first call."""
        with self._lock:
            if self._catalog is None:
                self._catalog = Catalog(self._settings.db_url, migrate=self._settings.environment == "embedded")
            return self._catalog

    def close(self) -> None:
        """Close the catalog's connections, if it was opened."""
        with self._lock:
            if self._catalog is not None:
                self._catalog.dispose()
                self._catalog = None


@dataclass
class Services:
    """Everything one app serves from: its settings, catalog, matcher, recipes and print jobs."""

    settings: Settings
    catalog: LazyCatalog
    matching: MatchService
    recipes: RecipeStore
    jobs: JobStore
    #: per gamut object (its id): the provenance of its profiles, once every printer's is known
    provenance: dict[int, list[Any]] = field(default_factory=dict)


def _of(request: Request) -> Services:
    return request.app.state.services


async def services(request: Request) -> Services:
    """Return the services of the app serving ``request``."""
    return _of(request)


async def _settings(request: Request) -> Settings:
    return _of(request).settings


def _catalog(request: Request) -> Catalog:
    return _of(request).catalog.get()


async def _lazy_catalog(request: Request) -> LazyCatalog:
    return _of(request).catalog


async def _matching(request: Request) -> MatchService:
    return _of(request).matching


async def _recipes(request: Request) -> RecipeStore:
    return _of(request).recipes


async def _jobs(request: Request) -> JobStore:
    return _of(request).jobs


ServicesDep = Annotated[Services, Depends(services)]
SettingsDep = Annotated[Settings, Depends(_settings)]
CatalogDep = Annotated[Catalog, Depends(_catalog)]
LazyCatalogDep = Annotated[LazyCatalog, Depends(_lazy_catalog)]
MatchingDep = Annotated[MatchService, Depends(_matching)]
RecipesDep = Annotated[RecipeStore, Depends(_recipes)]
JobsDep = Annotated[JobStore, Depends(_jobs)]


def key_is_valid(settings: Settings, given: str | None) -> bool:
    """Whether ``given`` opens the protected routes: always when no key is required, else the key itself."""
    if not settings.requires_key:
        return True
    return given is not None and hmac.compare_digest(given.encode(), settings.api_key.get_secret_value().encode())


async def require_api_key(settings: SettingsDep, given: Annotated[str | None, Security(api_key_header)]) -> None:
    """Answer 401 (``WWW-Authenticate: ApiKey``) unless the ``X-API-Key`` header holds the key, where one is required."""
    if key_is_valid(settings, given):
        return
    message = ("missing API key: send it in the X-API-Key header" if given is None
               else "wrong API key in the X-API-Key header")
    raise ApiError(401, message, headers={"WWW-Authenticate": "ApiKey"})


async def api_key_given(settings: SettingsDep, given: Annotated[str | None, Security(api_key_header)]) -> bool:
    """Whether the request carries a valid key (or none is required); for the open routes that say more with one."""
    return key_is_valid(settings, given)


ApiKeyDep = Depends(require_api_key)
KeyGivenDep = Annotated[bool, Depends(api_key_given)]
