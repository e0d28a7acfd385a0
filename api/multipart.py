"""Split a ``multipart/form-data`` body into its named parts (python-multipart is not a dependency).

The bodies are small and already bounded by :mod:`api.guards`, so the parts
are split in memory at the boundary; each part's ``Content-Disposition``
gives its ``name`` and, for a file, its ``filename``.
"""

from __future__ import annotations


def is_multipart(content_type: str) -> bool:
    """Whether the ``Content-Type`` is ``multipart/form-data``."""
    return content_type.partition(";")[0].strip().lower() == "multipart/form-data"


def boundary(content_type: str) -> str:
    """Return the ``boundary`` parameter of a ``Content-Type`` ('' where there is none)."""
    params = dict(p.strip().split("=", 1) for p in content_type.partition(";")[2].split(";") if "=" in p)
    return params.get("boundary", "").strip('"')


def parts(body: bytes, boundary_text: str) -> list[tuple[dict[str, str], bytes]]:
    """Return the ``(Content-Disposition parameters, data)`` of every part between the boundaries, in order."""
    out: list[tuple[dict[str, str], bytes]] = []
    for part in body.split(b"--" + boundary_text.encode("latin-1"))[1:]:
        if part.startswith(b"--"):
            break
        head, sep, data = part.partition(b"\r\n\r\n")
        disposition = [h for h in head.decode("latin-1").split("\r\n") if h.lower().startswith("content-disposition")]
        if not sep or not disposition:
            continue
        fields = {k.strip(): v.strip().strip('"') for k, _, v in (p.partition("=") for p in disposition[0].split(";")[1:])}
        out.append((fields, data.removesuffix(b"\r\n")))
    return out
