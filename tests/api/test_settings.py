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
