"""api.downloads.Download: a job's or recipe's file deleted between its route and the send is an answer, not a 500.

The responses are driven as ASGI apps with a recorded ``send`` (the server's side of the exchange).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import anyio
import pytest
from fastapi.responses import FileResponse

from api.downloads import Download
from api.errors import error_response


def send_through(response: Any, method: str = "GET", on_start: Any = None) -> tuple[int, dict[str, str], bytes]:
    """Run ``response`` as an ASGI app for one request; return its status, headers and body (``on_start()`` is called
    when the headers are sent, before the body)."""
    messages: list[dict[str, Any]] = []
    scope = {"type": "http", "method": method, "headers": [], "path": "/", "query_string": b"", "extensions": {}}

    async def receive() -> dict[str, Any]:  # a client that waits for the whole answer (no disconnect)
        await anyio.sleep_forever()
        raise AssertionError("unreachable")

    async def send(message: dict[str, Any]) -> None:
        messages.append(message)
        if message["type"] == "http.response.start" and on_start is not None:
            on_start()

    anyio.run(response, scope, receive, send)
    start = next(m for m in messages if m["type"] == "http.response.start")
    headers = {k.decode(): v.decode() for k, v in start["headers"]}
    return start["status"], headers, b"".join(m.get("body", b"") for m in messages if m["type"] == "http.response.body")


def gone() -> Any:
    return error_response(404, "job j_1 expired while its file was asked for")


@pytest.mark.parametrize("method", ["GET", "HEAD"])
def test_a_file_deleted_before_the_send_is_answered_missing(tmp_path: Path, method: str) -> None:
    path = tmp_path / "layer.png"
    path.write_bytes(b"\x89PNG" + bytes(100))
    response = Download(path, media_type="image/png", filename="layer.png", missing=gone)
    path.unlink()  # newer jobs pushed this one out after the route found the file
    status, headers, body = send_through(response, method)
    assert status == 404 and headers["content-type"] == "application/json"
    assert json.loads(body)["error"]["message"] == "job j_1 expired while its file was asked for"
    with pytest.raises(RuntimeError, match="does not exist"):  # what Starlette's FileResponse does there: a 500
        send_through(FileResponse(path, media_type="image/png", filename="layer.png"), method)


def test_a_file_present_is_sent_whole_and_deleting_it_after_the_open_changes_nothing(tmp_path: Path) -> None:
    path = tmp_path / "dome.stl"
    data = bytes(range(256)) * 1000
    path.write_bytes(data)
    status, headers, body = send_through(Download(path, media_type="model/stl", filename="dome.stl", missing=gone))
    assert (status, body) == (200, data)
    # deleted once the response has started (the file is open): the whole file still
    status, _, body = send_through(Download(path, media_type="model/stl", filename="dome.stl", missing=gone),
                                   on_start=path.unlink)
    assert (status, body) == (200, data) and not path.exists()
    path.write_bytes(data)
    assert headers["content-length"] == str(len(data)) and 'filename="dome.stl"' in headers["content-disposition"]
    status, headers, body = send_through(Download(path, media_type="model/stl", filename="dome.stl", missing=gone), "HEAD")
    assert (status, body, headers["content-length"]) == (200, b"", str(len(data)))
