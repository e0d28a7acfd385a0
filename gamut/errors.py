"""The exception hierarchy of gamut.

Every error the library raises on purpose derives from :class:`GamutError`.
Errors about a caller's input are also :class:`ValueError`, so generic code
that expects ``ValueError`` for bad arguments keeps working. Messages say what
was wrong and what to do next.
"""

from __future__ import annotations


class GamutError(Exception):
    """Root of every error gamut raises on purpose."""


class InvalidParameterError(GamutError, ValueError):
    """A parameter is outside its valid range.

    Parameters
    ----------
    name : str
        The parameter's name as the caller spelt it (a CLI option such as
        ``--m`` or a keyword such as ``m``).
    message : str
        What is wrong with it and what would be valid.
    """

    def __init__(self, name: str, message: str) -> None:
        self.name = name
        self.message = message
        super().__init__(f"{name}: {message}")


class SolverError(GamutError):
    """A numerical solver failed to reach its tolerance."""


class GeometryError(GamutError):
    """A geometric construction is degenerate (empty or unbounded polytope...)."""


class BackendError(GamutError):
    """The ray-tracing backend (Mitsuba 3 / Dr.Jit) is missing or cannot run; the message says how to fix it."""
