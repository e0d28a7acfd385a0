"""The service's settings: one typed object per process, read from ``GAMUT_*`` environment variables.

============================  ======================  ==============================================
variable                      default                 meaning
============================  ======================  ==============================================
``GAMUT_DB_URL``              ``sqlite:///gamut.db``  the catalog database (SQLAlchemy URL)
``GAMUT_STORE``               ``gamut.zarr``          the gamut's Zarr store (path or ``s3://`` URL)
``GAMUT_ENVIRONMENT``         ``embedded``            ``embedded`` (one machine) or ``deployed``
``GAMUT_API_KEY``             ``change-me``           the API's secret: required in the ``X-API-Key``
                                                      header whenever it is set to anything but the
                                                      placeholder; must be set when deployed
``GAMUT_RECIPES_DIR``         (a temporary folder)    issued recipes, their files, print jobs and
                                                      uploaded targets; shared by all workers
``GAMUT_STORE_ROOT``          ``stores/`` beside the  the folder under which ``POST /v1/sweeps``
                              gamut store             writes the stores it is given by name
``GAMUT_MAX_SWEEPS``          ``1``                   sweeps run at once over HTTP (1..64)
``GAMUT_SWEEP_WORKERS``       ``1``                   workers of one sweep started over HTTP (1..64)
``GAMUT_RATE``                ``20``                  requests per second per client address, over
                                                      the whole service (token bucket); 0: no limit
``GAMUT_RATE_BURST``          ``200``                 the bucket's size [requests]
``GAMUT_PROCESSES``           ``1``                   worker processes serving these settings; each
                                                      meters ``rate / processes`` (set by
                                                      ``gamut serve --workers N``)
``GAMUT_MAX_BODY_BYTES``      ``67108864`` (64 MiB)   the largest request body [bytes]
``GAMUT_KEEPALIVE_REQUESTS``  ``25``                  answers a keep-alive connection gets before the
                                                      answer closes it (the client reconnects; keeps
                                                      worker processes evenly loaded); 0: never
``GAMUT_TABLE_CACHE``         ``gamut-tables-UID``    where a local store's tables are decoded once
                              in the system's         and memory-mapped, one copy for all workers;
                              temporary folder        ``memory``: each process reads its own
============================  ======================  ==============================================

The defaults run the embedded mode with nothing to configure. A deployed
service refuses to start with the placeholder secret.

Rate limiting counts requests (not their cost) per client address, and each
worker process keeps its own buckets: with ``processes = N`` each process
allows ``rate / N`` requests per second and bursts of ``ceil(burst / N)``, so
the service as a whole allows about ``rate`` when the kernel spreads a
client's connections evenly over the processes (one keep-alive connection
stays on one process and gets only its share).
"""

from __future__ import annotations

import os
import tempfile
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from api.connections import DEFAULT_EVERY

#: The API key's placeholder: fine on one machine, refused when deployed.
PLACEHOLDER_API_KEY = "change-me"
#: the largest request body by default [bytes] (a MERL ``.binary`` is 35 MB)
DEFAULT_MAX_BODY_BYTES = 64 * 1024 * 1024
#: the most processes, sweeps and sweep workers one setting may ask for
MAX_PARALLEL = 64


class Settings(BaseSettings):
    """Settings of the gamut service (see the module's table).

    Parameters
    ----------
    db_url : str
        SQLAlchemy URL of the catalog database.
    store : str or None
        Path or URL of the gamut's Zarr store; ``None``: no store (matching answers 503).
    environment : {"embedded", "deployed"}
        Embedded (one machine, the defaults) or deployed (a real cluster).
    api_key : pydantic.SecretStr
        The API's secret; hidden in ``repr``. Required on every protected route when deployed, or whenever it is
        not the placeholder (:attr:`requires_key`).
    recipes_dir : str or None
        The folder of recipes, jobs and uploads; ``None``: a temporary one per process.
    store_root : pathlib.Path
        The folder under which sweeps started over HTTP write their stores (absolute); default ``stores/`` in the
        folder of ``store`` (the working directory when ``store`` is a URL or ``None``).
    max_sweeps : int
        Sweeps that may run at once over HTTP, 1..64.
    sweep_workers : int
        Workers of one sweep started over HTTP, 1..64.
    rate : float [1/s]
        Sustained requests per second per client address over the whole service, >= 0; 0 turns the limit off.
    rate_burst : int
        Requests a client may make at once, >= 1.
    processes : int
        Worker processes serving these settings, 1..64; each meters ``rate / processes`` (module notes).
    max_body_bytes : int
        The largest request body [bytes], >= 1.
    keepalive_requests : int
        Answers a keep-alive connection gets before the answer says ``Connection: close``, >= 0; 0: connections
        stay open (:mod:`api.connections`).
    table_cache : str
        Where a local store's tables are decoded once and memory-mapped, shared by the worker processes
        (:func:`api.gamut_store.load_gamut`); default ``gamut-tables-UID`` (the user's id) in the system's
        temporary folder, mode 0700;
        ``memory``: every process reads the tables into its own memory.

    Raises
    ------
    pydantic.ValidationError
        (a ``ValueError``) for an invalid value, or when ``environment`` is
        ``deployed`` and ``api_key`` is empty or the placeholder.
    """

    model_config = SettingsConfigDict(env_prefix="GAMUT_", extra="ignore")

    db_url: str = "sqlite:///gamut.db"
    store: str | None = "gamut.zarr"
    environment: Literal["embedded", "deployed"] = "embedded"
    api_key: SecretStr = SecretStr(PLACEHOLDER_API_KEY)
    recipes_dir: str | None = None
    store_root: Path = Field(default=None, validate_default=False)  # type: ignore[assignment]  # set by _defaults
    max_sweeps: int = Field(default=1, ge=1, le=MAX_PARALLEL)
    sweep_workers: int = Field(default=1, ge=1, le=MAX_PARALLEL)
    rate: float = Field(default=20.0, ge=0.0, allow_inf_nan=False)
    rate_burst: int = Field(default=200, ge=1)
    processes: int = Field(default=1, ge=1, le=MAX_PARALLEL)
    max_body_bytes: int = Field(default=DEFAULT_MAX_BODY_BYTES, ge=1)
    keepalive_requests: int = Field(default=DEFAULT_EVERY, ge=0)
    table_cache: str = ""  # set by _defaults

    @model_validator(mode="after")
    def _defaults(self) -> Settings:
        key = self.api_key.get_secret_value()
        if self.environment == "deployed" and (not key.strip() or key == PLACEHOLDER_API_KEY):
            raise ValueError(
                "refusing to run deployed with the placeholder API key: set GAMUT_API_KEY to a secret, e.g. "
                "the output of `python -c 'import secrets; print(secrets.token_urlsafe(32))'`"
            )
        if self.store_root is None:
            local = self.store is not None and "://" not in self.store
            self.store_root = (Path(self.store).parent if local else Path()) / "stores"
        self.store_root = Path(self.store_root).absolute()
        if not self.table_cache.strip():
            uid = os.getuid() if hasattr(os, "getuid") else 0
            self.table_cache = str(Path(tempfile.gettempdir()) / f"gamut-tables-{uid}")
        return self

    @property
    def requires_key(self) -> bool:
        """Whether protected routes require the ``X-API-Key`` header: deployed, or a key other than the placeholder."""
        key = self.api_key.get_secret_value()
        return self.environment == "deployed" or (bool(key.strip()) and key != PLACEHOLDER_API_KEY)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """Return the process's settings, read from the environment once.

    Returns
    -------
    Settings
        The same object on every call (``get_settings.cache_clear()`` rereads).
    """
    return Settings()
