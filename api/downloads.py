"""File downloads that survive their file being deleted between the route and the send.

A job's files (``/v1/jobs``) and a built recipe's (``/v1/recipes``) are
deleted when newer ones push them out of their folder, possibly while a
request for one is between its route, which found the file, and Starlette's
``FileResponse``, which opens it only when the response is sent: a
``FileNotFoundError`` there was a 500. :class:`Download` is that
``FileResponse`` (ranges, ``HEAD``, ``Content-Disposition``), answering
``missing`` instead when the file is gone before the response has started.
Once opened, the file is read from its descriptor, so deleting it then
changes nothing.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from fastapi.responses import FileResponse
from starlette.responses import Response
from starlette.types import Message, Receive, Scope, Send


class Download(FileResponse):
    """A ``FileResponse`` for ``path`` that answers ``missing()`` where the file is gone when it is sent."""

    def __init__(self, path: Path, *, media_type: str, filename: str, missing: Callable[[], Response]) -> None:
        super().__init__(path, media_type=media_type, filename=filename)
        self.missing = missing

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Send the file, or ``missing()`` where it is gone before anything was sent."""
        started = False

        async def tracked(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await super().__call__(scope, receive, tracked)
        except (FileNotFoundError, RuntimeError):  # Starlette raises RuntimeError for a file it cannot find
            if started or os.path.exists(self.path):  # another failure, or one after the answer began: not ours
                raise
            await self.missing()(scope, receive, send)
