"""The synchronous client of the gamut HTTP API."""

from __future__ import annotations

import os
import time
from types import TracebackType
from typing import Any

import httpx

from gamut.client.core import (
    DEFAULT_TIMEOUT,
    Match,
    RetryPolicy,
    decode,
    default_headers,
    default_url,
    match_body,
    retryable,
    upload_files,
    wait_for,
)
from gamut.client.errors import TransportError


class Client:
    """Talk to a gamut service over HTTP.

    Parameters
    ----------
    url : str, optional
        The service (default ``GAMUT_URL``, else ``http://127.0.0.1:8000``).
    api_key : str, optional
        Sent as ``X-API-Key`` (default ``GAMUT_API_KEY``); a deployed service wants one.
    timeout : httpx.Timeout or float [s]
        Per request (default 30 s, 5 s to connect).
    retry : RetryPolicy
        Retries on connection failures, 429 and 5xx (see :mod:`gamut.client.core`).
    transport : httpx.BaseTransport, optional
        Injected transport (tests, proxies); default a real connection pool.

    Examples
    --------
    >>> with Client("http://127.0.0.1:8000") as c:  # doctest: +SKIP
    ...     best = c.match("blinn-phong:kd=0.05,ks=0.4,m=200", printer="any", k=3)[0]
    ...     stl = c.recipe_file(best.recipe_id, "dome.stl")
    """

    def __init__(self, url: str | None = None, *, api_key: str | None = None, timeout: httpx.Timeout | float = DEFAULT_TIMEOUT,
                 retry: RetryPolicy | None = None, transport: httpx.BaseTransport | None = None) -> None:
        self.retry = retry or RetryPolicy()
        self._http = httpx.Client(base_url=url or default_url(), headers=default_headers(api_key), timeout=timeout,
                                  transport=transport)
        self._sleep = time.sleep

    def _request(self, method: str, path: str, *, raw: bool = False, **kwargs: Any) -> Any:
        attempt = 0
        while True:
            response: httpx.Response | None
            try:
                response = self._http.request(method, path, **kwargs)
            except httpx.TransportError as exc:
                response = None
                if attempt >= self.retry.retries:
                    raise TransportError(f"{method} {self._http.base_url.join(path)}: {exc}") from exc
            if response is not None and (not retryable(response) or attempt >= self.retry.retries):
                return decode(response, raw=raw)
            self._sleep(wait_for(self.retry, attempt, response))
            attempt += 1

    def health(self) -> dict[str, Any]:
        """``GET /v1/health``: status, version and the gamut's summary."""
        return dict(self._request("GET", "/v1/health"))

    def printers(self) -> list[dict[str, Any]]:
        """``GET /v1/printers``."""
        return list(self._request("GET", "/v1/printers"))

    def gamut(self) -> dict[str, Any]:
        """``GET /v1/gamut``: families, axes, ranges, counts."""
        return dict(self._request("GET", "/v1/gamut"))

    def match(self, target: dict[str, Any] | str, *, printer: str = "any", k: int = 5, metric: str = "log",
              predicted: bool = True) -> list[Match]:
        """``POST /v1/match``: the ``k`` nearest printable BRDFs to ``target``, best first.

        ``target`` is the endpoint's target object, an uploaded file's ``target_id``, or the compact spelling
        ``model:name=value,...`` (:func:`gamut.client.targets.parse_target`). ``predicted=False``: the matches
        without their predicted tables (``Match.predicted`` None; a few KB instead of MB on a 64 x 64 gamut).
        """
        out = self._request("POST", "/v1/match", json=match_body(target, printer, k, metric, predicted))
        return [Match.from_json(m) for m in out["matches"]]

    def upload_target(self, file: str | os.PathLike[str] | bytes, filename: str | None = None) -> str:
        """``POST /v1/targets``: upload a MERL ``.binary`` or RGL ``.bsdf`` file; return its ``target_id``."""
        return str(self._request("POST", "/v1/targets", files=upload_files(file, filename))["target_id"])

    def recipe(self, recipe_id: str) -> dict[str, Any]:
        """``GET /v1/recipes/{id}``."""
        return dict(self._request("GET", f"/v1/recipes/{recipe_id}"))

    def recipe_file(self, recipe_id: str, name: str) -> bytes:
        """``GET /v1/recipes/{id}/files/{name}``: the file's bytes (``dome.stl``, ``layer.png``...)."""
        return bytes(self._request("GET", f"/v1/recipes/{recipe_id}/files/{name}", raw=True))

    def sweep(self, sweep_id: int) -> dict[str, Any]:
        """``GET /v1/sweeps/{id}``: a sweep's progress."""
        return dict(self._request("GET", f"/v1/sweeps/{sweep_id}"))

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
