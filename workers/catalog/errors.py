"""The catalog's exceptions.

Both derive from :class:`gamut.errors.GamutError`, the project's one exception
root. Messages name the database by its URL with the password masked, and say
what to do next.
"""

from __future__ import annotations

from gamut.errors import GamutError


class CatalogError(GamutError):
    """The catalog database refused an operation or cannot be reached.

    Also raised for a value the catalog does not accept (an unknown status, a
    malformed URL); the message names the value and what would be valid.
    """


class NotFoundError(CatalogError, KeyError):
    """A sweep (or one of its shards) that the catalog does not hold.

    Also a :class:`KeyError`, so code that looks things up by key can catch it
    as one. Unlike a plain ``KeyError``, ``str()`` gives the message unquoted.
    """

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""
