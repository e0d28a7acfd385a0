"""What several routers share: the error answers the /v1 routes document (:func:`api.errors.responses`)."""

from __future__ import annotations

from typing import Any

from api.errors import responses

#: error answers documented on every route that matches against the gamut or validates a body
ERRORS: dict[int | str, dict[str, Any]] = responses(422, 503, _503="the gamut store cannot be read")
