"""What the sync and async clients share: defaults, the retry policy, request shapes and response decoding.

Retries: a request that fails to connect or times out, or is answered 429,
500, 502, 503 or 504, is sent again up to ``retries`` times, after
``backoff * 2**attempt`` seconds (capped at ``max_backoff``), or after the
``Retry-After`` the service sent, whichever is longer. Every call the
clients make is safe to repeat (matching and reading are read-only; an
upload repeated gives a second target id for the same file).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from gamut import __version__
from gamut.client.errors import RateLimitedError, error_from_response, retry_after_seconds

DEFAULT_URL = "http://127.0.0.1:8000"
DEFAULT_TIMEOUT = httpx.Timeout(30.0, connect=5.0)
RETRY_STATUSES = frozenset({429, 500, 502, 503, 504})


def default_url() -> str:
    """Return the service URL: ``GAMUT_URL``, else the embedded default ``http://127.0.0.1:8000``."""
    return os.environ.get("GAMUT_URL", DEFAULT_URL)


def default_headers(api_key: str | None) -> dict[str, str]:
    """Return the user agent, and the API key (argument, else ``GAMUT_API_KEY``) as ``X-API-Key``."""
    headers = {"User-Agent": f"gamut-sdk/{__version__}", "Accept": "application/json"}
    key = api_key if api_key is not None else os.environ.get("GAMUT_API_KEY")
    if key:
        headers["X-API-Key"] = key
    return headers


@dataclass(frozen=True)
class RetryPolicy:
    """How often and how long to wait between tries.

    Attributes
    ----------
    retries : int
        Tries after the first (0: none).
    backoff : float [s]
        The first wait; doubled each try.
    max_backoff : float [s]
        The longest wait between two tries (also caps a server's Retry-After).
    """

    retries: int = 3
    backoff: float = 0.25
    max_backoff: float = 8.0

    def delay(self, attempt: int, retry_after: float | None = None) -> float:
        """Seconds to wait before try ``attempt + 1`` (``attempt`` counts from 0)."""
        wait = self.backoff * (2.0**attempt)
        if retry_after is not None:
            wait = max(wait, retry_after)
        return min(wait, self.max_backoff)


def retryable(response: httpx.Response | None) -> bool:
    """Whether a response (None: a transport failure) is worth another try."""
    return response is None or response.status_code in RETRY_STATUSES


def wait_for(policy: RetryPolicy, attempt: int, response: httpx.Response | None) -> float:
    """Seconds to wait after ``response`` before the next try."""
    return policy.delay(attempt, retry_after_seconds(response.headers) if response is not None else None)


def decode(response: httpx.Response, *, raw: bool = False) -> Any:
    """Return the JSON of a 2xx response (its bytes exactly as sent when ``raw``); raise the typed error of any other."""
    if response.is_success:
        if not raw and response.headers.get("content-type", "").startswith("application/json"):
            return response.json()
        return response.content
    try:
        body: Any = response.json()
    except ValueError:
        body = response.text
    raise error_from_response(response.status_code, body, response.headers)


@dataclass(frozen=True)
class Predicted:
    """A match's predicted table on the gamut's grid.

    Attributes
    ----------
    wi, wo : list of [x, y, z]
        Incident and exit directions (local frame, DESIGN section 3).
    wo_solid_angle : list of float [sr]
    brdf : list of list of float [1/sr]
        Cosine-weighted bin averages (n_wi, n_wo).
    """

    wi: list[list[float]]
    wo: list[list[float]]
    wo_solid_angle: list[float]
    brdf: list[list[float]]


@dataclass(frozen=True)
class Match:
    """One ranked answer of ``match``: where in the gamut, how close, the recipe, and what limits it.

    ``params`` holds the print settings of the entry (sweep axis names, floats); every answer is an entry the printer
    makes, its own roughness (the DLP ground noise) included.
    """

    rank: int
    printer: str
    family: str
    params: dict[str, float]
    error: float
    recipe_id: str | None
    limits: list[str]
    profile: str | None = None
    metric: str | None = None
    predicted: Predicted | None = field(default=None, repr=False)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Match:
        """Build from one element of the response's ``matches``."""
        p = d.get("predicted")
        predicted = Predicted(p["wi"], p["wo"], p["wo_solid_angle"], p["brdf"]) if isinstance(p, dict) else None
        return cls(rank=int(d["rank"]), printer=d["printer"], family=d["family"], params=dict(d["params"]),
                   error=float(d["error"]), recipe_id=d.get("recipe_id"), limits=list(d.get("limits", [])),
                   profile=d.get("profile"), metric=d.get("metric"), predicted=predicted)


def match_body(target: dict[str, Any] | str, printer: str, k: int, metric: str, predicted: bool = True) -> dict[str, Any]:
    """Return the body of ``POST /v1/match``; a string target is an uploaded file's id or the CLI's compact spelling."""
    from gamut.client.targets import parse_target

    if isinstance(target, str):
        t: dict[str, Any] = parse_target(target) if ":" in target else {"target_id": target}
    else:
        t = dict(target)
    return {"target": t, "printer": printer, "k": k, "metric": metric, "predicted": predicted}


def upload_files(file: str | os.PathLike[str] | bytes, filename: str | None) -> dict[str, tuple[str, bytes, str]]:
    """Return the multipart part of ``POST /v1/targets``."""
    if isinstance(file, bytes):
        data, name = file, filename or "target.bin"
    else:
        data, name = Path(file).read_bytes(), filename or Path(file).name
    return {"file": (name, data, "application/octet-stream")}


__all__ = ["DEFAULT_TIMEOUT", "DEFAULT_URL", "Match", "Predicted", "RateLimitedError", "RetryPolicy", "decode", "default_url"]
