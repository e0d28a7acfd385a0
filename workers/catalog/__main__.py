"""``python -m workers.catalog [URL] [--revision REV]``: migrate a catalog database (see :mod:`workers.catalog.migrate`)."""

from workers.catalog.migrate import main

main()
