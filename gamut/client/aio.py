"""The asynchronous client of the gamut HTTP API (the same calls as :class:`gamut.client.Client`, awaited)."""

from __future__ import annotations

import asyncio
import os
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


class AsyncClient:
    """Talk to a gamut service over HTTP, asynchronously.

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
    transport : httpx.AsyncBaseTransport, optional
        Injected transport (tests, proxies); default a real connection pool.

    Examples
    --------
    >>> async with AsyncClient("http://127.0.0.1:8000") as c:  # doctest: +SKIP
    ...     best = (await c.match("blinn-phong:kd=0.05,ks=0.4,m=200", k=3))[0]
    """

    def __init__(self, url: str | None = None, *, api_key: str | None = None, timeout: httpx.Timeout | float = DEFAULT_TIMEOUT,
                 retry: RetryPolicy | None = None, transport: httpx.AsyncBaseTransport | None = None) -> None:
        self.retry = retry or RetryPolicy()
        self._http = httpx.AsyncClient(base_url=url or default_url(), headers=default_headers(api_key), timeout=timeout,
                                  transport=transport)
        self._sleep = asyncio.sleep

    async def _request(self, method: str, path: str, *, raw: bool = False, **kwargs: Any) -> Any:
        attempt = 0
        while True:
            response: httpx.Response | None
            try:
                response = await self._http.request(method, path, **kwargs)
            except httpx.TransportError as exc:
                response = None
                if attempt >= self.retry.retries:
                    raise TransportError(f"{method} {self._http.base_url.join(path)}: {exc}") from exc
            if response is not None and (not retryable(response) or attempt >= self.retry.retries):
                return decode(response, raw=raw)
            await self._sleep(wait_for(self.retry, attempt, response))
            attempt += 1

    async def health(self) -> dict[str, Any]:
        """``GET /v1/health``: status, version and the gamut's summary."""
        return dict(await self._request("GET", "/v1/health"))

    async def printers(self) -> list[dict[str, Any]]:
        """``GET /v1/printers``."""
        return list(await self._request("GET", "/v1/printers"))

    async def gamut(self) -> dict[str, Any]:
        """``GET /v1/gamut``: families, axes, ranges, counts."""
        return dict(await self._request("GET", "/v1/gamut"))

    async def match(self, target: dict[str, Any] | str, *, printer: str = "any", k: int = 5, metric: str = "log",
              predicted: bool = True) -> list[Match]:
        """``POST /v1/match``: the ``k`` nearest printable BRDFs to ``target``, best first.

        ``target`` is the endpoint's target object, an uploaded file's ``target_id``, or the compact spelling
        ``model:name=value,...`` (:func:`gamut.client.targets.parse_target`). ``predicted=False``: the matches
        without their predicted tables (``Match.predicted`` None; a few KB instead of MB on a 64 x 64 gamut).
        """
        out = await self._request("POST", "/v1/match", json=match_body(target, printer, k, metric, predicted))
        return [Match.from_json(m) for m in out["matches"]]

    async def upload_target(self, file: str | os.PathLike[str] | bytes, filename: str | None = None) -> str:
        """``POST /v1/targets``: upload a MERL ``.binary`` or RGL ``.bsdf`` file; return its ``target_id``."""
        out = await self._request("POST", "/v1/targets", files=upload_files(file, filename))
        return str(out["target_id"])

    async def recipe(self, recipe_id: str) -> dict[str, Any]:
        """``GET /v1/recipes/{id}``."""
        return dict(await self._request("GET", f"/v1/recipes/{recipe_id}"))

    async def recipe_file(self, recipe_id: str, name: str) -> bytes:
        """``GET /v1/recipes/{id}/files/{name}``: the file's bytes (``dome.stl``, ``layer.png``...)."""
        return bytes(await self._request("GET", f"/v1/recipes/{recipe_id}/files/{name}", raw=True))

    async def sweep(self, sweep_id: int) -> dict[str, Any]:
        """``GET /v1/sweeps/{id}``: a sweep's progress."""
        return dict(await self._request("GET", f"/v1/sweeps/{sweep_id}"))

    async def aclose(self) -> None:
        """Close the connection pool."""
        await self._http.aclose()

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        await self.aclose()
