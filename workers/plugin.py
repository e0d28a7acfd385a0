"""Set up Mitsuba once per Dask worker: a worker plugin the driver registers on whatever cluster it uses.

Loading Mitsuba (and checking the libLLVM it JIT-compiles with) takes about
a second and must not be paid per task; the plugin does it when a worker
joins, and a worker that cannot load it fails the registration with the
backend's message (how to install libLLVM 19), so a sweep stops before any
task is lost to a broken worker.

Threads. A worker runs one task at a time (``--nthreads 1``) and Dr.Jit
parallelises inside the task over ``render_threads`` threads: the
embedded LocalCluster gives each of its N workers ``cores // N`` of them; on
a real cluster the default is every core of the worker's machine.
``GAMUT_RENDER_THREADS`` in a worker's environment overrides both.
"""

from __future__ import annotations

import logging
import os
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

log = logging.getLogger(__name__)


class MitsubaSetup(WorkerPlugin):
    """Load the Mitsuba variant and size Dr.Jit's thread pool on each worker.

    Parameters
    ----------
    render_threads : int, optional
        Dr.Jit threads per worker where ``GAMUT_RENDER_THREADS`` (which wins) is not set; else all cores.
    """

    name = "gamut-mitsuba"

    def __init__(self, render_threads: int | None = None) -> None:
        self.render_threads = render_threads

    def setup(self, worker: Any) -> None:
        """Load Mitsuba and size the thread pool (called once when the worker starts or joins)."""
        import drjit as dr

        from gamut.simulate.backend import load_mitsuba

        mi = load_mitsuba()
        import gamut.simulate.kernel  # noqa: F401  (the kernel module's own set-up, once)

        threads = int(os.environ.get("GAMUT_RENDER_THREADS", "0") or 0) or self.render_threads or 0
        if threads > 0:
            dr.set_thread_count(threads)
        worker.gamut_variant = mi.variant()
        log.info("worker %s: Mitsuba %s, %s, %d threads", worker.address, mi.__version__, mi.variant(), dr.thread_count())
