"""What the routes depend on: the process's services, built once by :func:`api.app.create_app`, as FastAPI dependencies.

A route asks for what it needs by type (``settings: SettingsDep``, ``catalog: CatalogDep``, ...); FastAPI
hands it the object of the app that serves the request (``request.app.state.services``). Nothing here reads the
environment: the settings are read once per process and passed down.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Annotated, Any

from fastapi import Depends, Request

from api.matching import MatchService
from api.recipes import RecipeStore
from api.settings import Settings
from api.svbrdf import JobStore
from workers.catalog import Catalog


class LazyCatalog:
    """The app's catalog, opened on first use by whichever request thread comes first (and again after a failure)."""

    def __init__(self, settings: Settings) -> None:
        self._settings = settings
        self._lock = threading.Lock()
        self._catalog: Catalog | None = None

    def get(self) -> Catalog:
        with self._lock:
            if self._catalog is None:
                self._catalog = Catalog(self._settings.db_url, migrate=self._settings.environment == "embedded")
            return self._catalog

    def close(self) -> None:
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


def services(request: Request) -> Services:
    return request.app.state.services  # type: ignore[no-any-return]


def _settings(request: Request) -> Settings:
    return services(request).settings


def _catalog(request: Request) -> Catalog:
    return services(request).catalog.get()


def _lazy_catalog(request: Request) -> LazyCatalog:
    return services(request).catalog


def _matching(request: Request) -> MatchService:
    return services(request).matching


def _recipes(request: Request) -> RecipeStore:
    return services(request).recipes


def _jobs(request: Request) -> JobStore:
    return services(request).jobs


ServicesDep = Annotated[Services, Depends(services)]
SettingsDep = Annotated[Settings, Depends(_settings)]
CatalogDep = Annotated[Catalog, Depends(_catalog)]
LazyCatalogDep = Annotated[LazyCatalog, Depends(_lazy_catalog)]
MatchingDep = Annotated[MatchService, Depends(_matching)]
RecipesDep = Annotated[RecipeStore, Depends(_recipes)]
JobsDep = Annotated[JobStore, Depends(_jobs)]
