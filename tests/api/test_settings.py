"""Settings: GAMUT_* environment variables, safe embedded defaults, no deployment with the placeholder secret."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from api.settings import PLACEHOLDER_API_KEY, Settings, get_settings


@pytest.fixture(autouse=True)
def _clean_environment(monkeypatch):
    for name in ("GAMUT_DB_URL", "GAMUT_STORE", "GAMUT_ENVIRONMENT", "GAMUT_API_KEY"):
        monkeypatch.delenv(name, raising=False)
    get_settings.cache_clear()
    yield
    get_settings.cache_clear()


def test_embedded_defaults():
    s = Settings()
    assert (s.db_url, s.store, s.environment) == ("sqlite:///gamut.db", "gamut.zarr", "embedded")
    assert s.api_key.get_secret_value() == PLACEHOLDER_API_KEY


def test_env_prefix(monkeypatch):
    monkeypatch.setenv("GAMUT_DB_URL", "postgresql+psycopg://gamut:pw@db:5432/gamut")
    monkeypatch.setenv("GAMUT_STORE", "s3://bucket/gamut.zarr")
    monkeypatch.setenv("GAMUT_ENVIRONMENT", "deployed")
    monkeypatch.setenv("GAMUT_API_KEY", "k3y-from-the-vault")
    monkeypatch.setenv("DB_URL", "sqlite:///unprefixed.db")  # not ours
    s = Settings()
    assert s.db_url == "postgresql+psycopg://gamut:pw@db:5432/gamut"
    assert (s.store, s.environment) == ("s3://bucket/gamut.zarr", "deployed")
    assert s.api_key.get_secret_value() == "k3y-from-the-vault"
    assert "k3y-from-the-vault" not in repr(s)


@pytest.mark.parametrize("key", [PLACEHOLDER_API_KEY, "", "   "])
def test_deployed_with_the_placeholder_secret_is_refused(key):
    with pytest.raises(ValidationError, match="GAMUT_API_KEY"):
        Settings(environment="deployed", api_key=key)


def test_deployed_from_the_environment_without_a_key_is_refused(monkeypatch):
    monkeypatch.setenv("GAMUT_ENVIRONMENT", "deployed")
    with pytest.raises(ValueError, match="placeholder API key"):
        get_settings()


def test_unknown_environment_is_refused():
    with pytest.raises(ValidationError, match="environment"):
        Settings(environment="production")


def test_get_settings_is_one_object_per_process(monkeypatch):
    monkeypatch.setenv("GAMUT_STORE", "first.zarr")
    first = get_settings()
    monkeypatch.setenv("GAMUT_STORE", "second.zarr")
    assert get_settings() is first
    assert first.store == "first.zarr"


# -- one settings object per process: what create_app and gamut serve take from it ------------------------------


def test_sweep_fields_defaults_and_bounds(monkeypatch, tmp_path):
    s = Settings(store=str(tmp_path / "gamut.zarr"))
    assert s.store_root == tmp_path / "stores" and s.store_root.is_absolute()
    assert (s.max_sweeps, s.sweep_workers) == (1, 1)
    assert Settings(store="s3://bucket/gamut.zarr").store_root.name == "stores"
    monkeypatch.setenv("GAMUT_STORE_ROOT", str(tmp_path / "elsewhere"))
    monkeypatch.setenv("GAMUT_SWEEP_WORKERS", "8")
    s = Settings()
    assert (s.store_root, s.sweep_workers) == (tmp_path / "elsewhere", 8)
    for field, value in (("sweep_workers", 0), ("sweep_workers", 65), ("max_sweeps", 0), ("processes", 0)):
        with pytest.raises(ValidationError, match=field):
            Settings(**{field: value})


def test_uvicorn_app_takes_the_rate_limit_from_the_environment(monkeypatch, tmp_path):
    """``uvicorn api.app:app`` builds the app from the process's settings: GAMUT_RATE and GAMUT_RATE_BURST apply."""
    import importlib

    import api.app
    from tests.api.test_app import serve

    monkeypatch.setenv("GAMUT_DB_URL", f"sqlite:///{tmp_path / 'c.db'}")
    monkeypatch.setenv("GAMUT_RATE", "0.001")
    monkeypatch.setenv("GAMUT_RATE_BURST", "2")
    monkeypatch.delitem(api.app.__dict__, "app", raising=False)
    importlib.reload(api.app)  # as a fresh process imports it
    with serve(api.app.app) as client:
        assert [client.get("/v1/sweeps").status_code for _ in range(3)] == [200, 200, 429]
    monkeypatch.delitem(api.app.__dict__, "app", raising=False)


def test_the_rate_is_divided_among_the_processes():
    from api.app import process_rate

    limit = process_rate(Settings(rate=30.0, rate_burst=5, processes=2))
    assert limit is not None and (limit.per_second, limit.burst) == (15.0, 3)
    assert process_rate(Settings(rate=0.0)) is None


def test_serve_hands_its_settings_to_the_workers_without_the_environment(monkeypatch, tmp_path):
    """The worker factory is bound to the settings object (pickled by spawn); os.environ is left as it was."""
    import os
    import pickle

    from api.cli import uvicorn_config

    monkeypatch.setenv("GAMUT_RATE", "99")
    settings = Settings(db_url=f"sqlite:///{tmp_path / 'c.db'}", store=None, rate=4.0, processes=2, api_key="s3cret")
    before = dict(os.environ)
    config = uvicorn_config(settings, host="127.0.0.1", port=8000, workers=2)
    worker_app = pickle.loads(pickle.dumps(config.app))()  # noqa: S301 - what a spawned worker builds
    assert dict(os.environ) == before
    given = worker_app.state.services.settings
    assert given == settings and given.api_key.get_secret_value() == "s3cret"
    assert config.workers == 2 and config.factory
