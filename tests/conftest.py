"""Test-session settings shared by every test process (and the services they start as subprocesses)."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

# the services' memory-mapped table copies (api.gamut_store) go to a folder of this test process, removed at its
# end, instead of the system's gamut-tables folder
if "GAMUT_TABLE_CACHE" not in os.environ:
    _tables = tempfile.mkdtemp(prefix="gamut-test-tables-")
    os.environ["GAMUT_TABLE_CACHE"] = _tables
    atexit.register(shutil.rmtree, _tables, ignore_errors=True)
