"""``python -m api.catalog [URL] [--revision REV]``: migrate a catalog database (see :mod:`api.catalog.migrate`)."""

from api.catalog.migrate import main

main()
