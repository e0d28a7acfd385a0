"""Load Mitsuba 3 with a working Dr.Jit backend (DESIGN section 6).

Mitsuba's LLVM variant (``llvm_ad_rgb``) JIT-compiles its kernels with the
system's libLLVM, which must be version 16 or newer: Debian's libLLVM 14 and
15 load but crash the first kernel. Before Mitsuba is imported we therefore
look for a suitable library ourselves and point ``DRJIT_LIBLLVM_PATH`` at it;
where there is none, :class:`~gamut.errors.BackendError` says how to install
one. ``cuda_ad_rgb`` is used instead where a CUDA device answers (or when the
caller or ``GAMUT_MITSUBA_VARIANT`` asks for it).
"""

from __future__ import annotations

import glob
import logging
import os
import re
from types import ModuleType
from typing import Any

from gamut.errors import BackendError

log = logging.getLogger(__name__)

MIN_LLVM = 16
CPU_VARIANT = "llvm_ad_rgb"
GPU_VARIANT = "cuda_ad_rgb"
INSTALL_HINT = (
    "install libLLVM 16 or newer (Debian/Ubuntu: apt-get install -y libllvm19) "
    "or set DRJIT_LIBLLVM_PATH=/path/to/libLLVM-19.so"
)
_SEARCH = ("/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib64", "/usr/lib", "/usr/local/lib",
           "/opt/homebrew/opt/llvm/lib")

_state: dict[str, Any] = {}


def _llvm_version(path: str) -> int | None:
    """Major version encoded in a libLLVM file name (``libLLVM-19.so``, ``libLLVM.so.19.1``), or None."""
    m = re.search(r"libLLVM[-.](?:so\.)?(\d+)", os.path.basename(path))
    return int(m.group(1)) if m else None


def find_libllvm() -> tuple[str | None, list[str]]:
    """Return (the newest libLLVM >= 16 on this system or None, every libLLVM seen)."""
    seen: list[str] = []
    for folder in _SEARCH:
        seen += sorted(glob.glob(os.path.join(folder, "libLLVM*.so*")))
        seen += sorted(glob.glob(os.path.join(folder, "llvm-*", "lib", "libLLVM*.so*")))
    good = [(v, p) for p in seen if (v := _llvm_version(p)) is not None and v >= MIN_LLVM]
    return (max(good)[1] if good else None), seen


def configure_libllvm() -> str | None:
    """Make sure Dr.Jit will load a libLLVM >= 16; return its path (None when a CUDA variant needs none).

    Raises
    ------
    BackendError
        If ``DRJIT_LIBLLVM_PATH`` names a missing or too old library, or no
        suitable library is installed.
    """
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env:
        if not os.path.exists(env):
            raise BackendError(f"DRJIT_LIBLLVM_PATH={env} does not exist: {INSTALL_HINT}")
        v = _llvm_version(env)
        if v is not None and v < MIN_LLVM:
            raise BackendError(f"DRJIT_LIBLLVM_PATH={env} is libLLVM {v}, which crashes Mitsuba: {INSTALL_HINT}")
        return env
    path, seen = find_libllvm()
    if path is None:
        found = ", ".join(os.path.basename(s) for s in seen) or "none"
        raise BackendError(f"no libLLVM >= {MIN_LLVM} found (found: {found}); Mitsuba's CPU variant needs one: {INSTALL_HINT}")
    os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


def load_mitsuba(variant: str | None = None) -> ModuleType:
    """Import Mitsuba with ``variant`` set (default: ``GAMUT_MITSUBA_VARIANT``, else ``llvm_ad_rgb``).

    The first call fixes the variant for the process; later calls asking for
    another one raise.

    Raises
    ------
    BackendError
        Mitsuba is not installed, libLLVM is missing or too old, or the
        variant is not available.
    """
    if "mi" in _state:
        if variant is not None and _state["variant"] != variant:
            raise BackendError(f"Mitsuba already runs variant {_state['variant']} in this process; cannot switch to {variant}")
        return _state["mi"]
    want = variant or os.environ.get("GAMUT_MITSUBA_VARIANT") or (GPU_VARIANT if _has_cuda_device() else CPU_VARIANT)
    if want.startswith("llvm"):
        configure_libllvm()
    try:
        import mitsuba as mi
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise BackendError("Mitsuba 3 is not installed: pip install 'gamut[simulate]'") from exc
    try:
        mi.set_variant(want)
    except (ImportError, AttributeError, ValueError, RuntimeError) as exc:
        if variant is None and want == GPU_VARIANT:  # auto-detected GPU that does not work: fall back to the CPU
            log.warning("cuda_ad_rgb failed (%s); falling back to %s", exc, CPU_VARIANT)
            configure_libllvm()
            mi.set_variant(CPU_VARIANT)
            _state.update(mi=mi, variant=CPU_VARIANT)
            return mi
        raise BackendError(f"Mitsuba variant {want} is not available ({exc}); use {CPU_VARIANT} on a CPU") from exc
    _state.update(mi=mi, variant=want)
    log.info("Mitsuba %s, variant %s, libLLVM %s", mi.__version__, want, os.environ.get("DRJIT_LIBLLVM_PATH"))
    return mi


def _has_cuda_device() -> bool:
    """Return True where an NVIDIA device node exists (the CUDA variant is then tried first)."""
    return os.path.exists("/dev/nvidia0") or os.path.exists("/dev/nvidiactl")


