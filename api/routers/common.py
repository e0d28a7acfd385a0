"""What several routers share: the error answers every /v1 route documents."""

from __future__ import annotations

from typing import Any

#: error answers documented on every /v1 route
ERRORS: dict[int | str, dict[str, Any]] = {422: {"description": "invalid request, naming the field"},
                                           503: {"description": "the gamut store cannot be read"}}
