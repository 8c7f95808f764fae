"""The optional numba JIT: availability and the on-disk kernel cache.

Compiled kernels (``*/kernels.py``: the ROM rates in ``rom/kernels.py``, the fixed step in
``sim/kernels.py``) are module-level ``@njit(cache=True)`` functions that take the model's data as
arguments, so one compiled build serves every model and numba keeps it on disk. Numba invalidates a
cached function when *its own* source file changes, not when a function it calls (in another file)
does; so the cache lives in a directory keyed by the package version, the numba version and a hash
of every kernel source file (:func:`kernel_cache_dir`): another version or an edited kernel never
reuses a stale build, and the first run after installation compiles once (about 10 s) and says so.
Numba writes cache files through a temporary name and a rename, so two processes that compile at
once are safe. ``HSV_ROM_SIM_NO_JIT=1`` (or no numba) turns all of it off: the numpy paths serve.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
from functools import lru_cache
from pathlib import Path
from typing import Iterator

__all__ = ["jit_available", "kernel_cache_dir", "kernel_cache", "kernel_sources", "kernel_hash", "cache_root",
           "cache_is_warm"]

_PKG = Path(__file__).resolve().parent.parent


def jit_available() -> bool:
    """True when numba imports and the JIT is not disabled by HSV_ROM_SIM_NO_JIT."""
    if os.environ.get("HSV_ROM_SIM_NO_JIT", "") not in ("", "0"):
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def kernel_sources() -> list[Path]:
    """Every source file holding compiled kernels or the records they take
    (``hsv_rom_sim/**/kernels.py``, ``**/records.py``), sorted."""
    return sorted([*_PKG.glob("**/kernels.py"), *_PKG.glob("**/records.py")])


def kernel_hash() -> str:
    """16 hex digits of a hash over :func:`kernel_sources` (names and contents)."""
    h = hashlib.sha256()
    for p in kernel_sources():
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:16]


def cache_root() -> Path:
    """``<cache>/hsv_rom_sim``: ``<cache>`` is NUMBA_CACHE_DIR when set, else $XDG_CACHE_HOME, else
    ~/.cache (numba's kernels and the ahead-of-time build, util/aot.py, live under it)."""
    root = os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("XDG_CACHE_HOME") or \
        os.path.join(os.path.expanduser("~"), ".cache")
    return Path(root) / "hsv_rom_sim"


@lru_cache(maxsize=1)
def kernel_cache_dir() -> Path:
    """``<cache>/hsv_rom_sim/numba/<package version>-<numba version>-<hash of the kernels>``
    (:func:`cache_root`, :func:`kernel_hash`)."""
    import numba
    from .version import package_version
    return cache_root() / "numba" / f"{package_version()}-numba{numba.__version__}-{kernel_hash()}"


@contextlib.contextmanager
def kernel_cache() -> Iterator[Path]:
    """Decorate kernels inside this block: their numba cache is :func:`kernel_cache_dir`.

    numba picks a function's cache directory when it is decorated (``numba.config.CACHE_DIR``);
    the setting is restored afterwards, so other numba users in the process are not affected.
    """
    from numba import config
    # numba.config creates its settings at import (globals() from the environment): no stub
    # declares CACHE_DIR, so mypy cannot see this documented NUMBA_CACHE_DIR setting
    d = kernel_cache_dir()
    old = config.CACHE_DIR  # type: ignore[attr-defined]
    try:
        d.mkdir(parents=True, exist_ok=True)
        config.CACHE_DIR = str(d)  # type: ignore[attr-defined]
    except OSError:                   # not writable: numba falls back to its own locations
        pass
    try:
        yield d
    finally:
        config.CACHE_DIR = old  # type: ignore[attr-defined]


def cache_is_warm() -> bool:
    """True if the kernel cache directory holds compiled kernels already (no compile needed)."""
    try:
        d = kernel_cache_dir()
    except ImportError:
        return False
    return d.is_dir() and any(d.rglob("*.nbi"))
