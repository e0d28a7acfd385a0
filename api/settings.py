"""The service's settings: one typed object per process, read from ``GAMUT_*`` environment variables.

=====================  ======================  ==============================================
variable               default                 meaning
=====================  ======================  ==============================================
``GAMUT_DB_URL``       ``sqlite:///gamut.db``  the catalog database (SQLAlchemy URL)
``GAMUT_STORE``        ``gamut.zarr``          the gamut's Zarr store (path or ``s3://`` URL)
``GAMUT_ENVIRONMENT``  ``embedded``            ``embedded`` (one machine) or ``deployed``
``GAMUT_API_KEY``      ``change-me``           the API's secret; must be set when deployed
``GAMUT_RECIPES_DIR``  (a temporary folder)    issued recipes, their files, print jobs and
                                               uploaded targets; shared by all workers
``GAMUT_RATE``         ``20``                  requests per second per client address and
                                               worker process (token bucket); 0: no limit
``GAMUT_RATE_BURST``   ``200``                 the bucket's size [requests]
``GAMUT_KEEPALIVE_``   ``25``                  answers a keep-alive connection gets before it
``REQUESTS``                                   is closed (api.connections); 0: never
=====================  ======================  ==============================================

The defaults run the embedded mode with nothing to configure. A deployed
service refuses to start with the placeholder secret.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Literal

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from api.connections import DEFAULT_EVERY

#: The API key's placeholder: fine on one machine, refused when deployed.
PLACEHOLDER_API_KEY = "change-me"


class Settings(BaseSettings):
    """Settings of the gamut service (see the module's table).

    Parameters
    ----------
    db_url : str
        SQLAlchemy URL of the catalog database.
    store : str
        Path or URL of the gamut's Zarr store.
    environment : {"embedded", "deployed"}
        Embedded (one machine, the defaults) or deployed (a real cluster).
    api_key : pydantic.SecretStr
        The API's secret; hidden in ``repr``.
    recipes_dir : str or None
        The folder of recipes, jobs and uploads; ``None``: a temporary one per process.
    rate : float [1/s]
        Sustained requests per second per client address (and worker process), >= 0; 0 turns the limit off.
    rate_burst : int
        Requests a client may make at once, >= 1.
    keepalive_requests : int
        Requests a keep-alive connection serves before the answer closes it, >= 0 (default 25); 0: never
        (:mod:`api.connections`: keeps ``--workers N`` balanced).

    Raises
    ------
    pydantic.ValidationError
        (a ``ValueError``) for an invalid value, or when ``environment`` is
        ``deployed`` and ``api_key`` is empty or the placeholder.
    """

    model_config = SettingsConfigDict(env_prefix="GAMUT_", extra="ignore")

    db_url: str = "sqlite:///gamut.db"
    store: str = "gamut.zarr"
    environment: Literal["embedded", "deployed"] = "embedded"
    api_key: SecretStr = SecretStr(PLACEHOLDER_API_KEY)
    recipes_dir: str | None = None
    rate: float = Field(default=20.0, ge=0.0, allow_inf_nan=False)
    rate_burst: int = Field(default=200, ge=1)
    keepalive_requests: int = Field(default=DEFAULT_EVERY, ge=0)

    @model_validator(mode="after")
    def _refuse_placeholder_secret(self) -> Settings:
        key = self.api_key.get_secret_value()
        if self.environment == "deployed" and (not key.strip() or key == PLACEHOLDER_API_KEY):
            raise ValueError(
                "refusing to run deployed with the placeholder API key: set GAMUT_API_KEY to a secret, e.g. "
                "the output of `python -c 'import secrets; print(secrets.token_urlsafe(32))'`"
            )
        return self


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """Return the process's settings, read from the environment once.

    Returns
    -------
    Settings
        The same object on every call (``get_settings.cache_clear()`` rereads).
    """
    return Settings()
