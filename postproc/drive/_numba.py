"""How the drive's scalar functions reach the compiled kernels.

``@jitable`` (numba's ``register_jitable``) leaves a function an ordinary Python function
for Python callers (the virtual CNC, the baselines) and lets numba compile it into any
``@njit`` kernel that calls it (:mod:`postproc.nmpfp.kernels`): one source for both.

:func:`compiled` is the one way a kernel is compiled. numba's on-disk cache keys a kernel
on its own file only, so an edit of a drive function it inlines would not reach a cached
kernel: the cache therefore lives in a folder named by a hash of the drive's sources and of
the kernel's own file (under ``$NUMBA_CACHE_DIR``, else ``$XDG_CACHE_HOME/postproc/numba``,
else ``~/.cache/postproc/numba``), and any edit of either starts a fresh one.

The kernel's own file is in the name too because numba, when its file changes, reuses the
data file names of the stale entries and writes the new index before the new data: a
process loading in between (pytest-xdist workers, ``--jobs`` pools start together) would get
the old code. In a folder of its own version a kernel only ever meets entries written from
the same sources (tests/drive/test_kernel_cache.py runs two processes compiling at once).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Callable, Iterable

try:
    from numba.extending import register_jitable as jitable
except ImportError:  # pragma: no cover - numba is a declared dependency
    def jitable(fn):
        return fn

__all__ = ["compiled", "jitable", "kernel_cache_dir", "source_key"]

_DRIVE = Path(__file__).resolve().parent


def source_key(paths: Iterable[Path]) -> str:
    """A short hash of the files' names and contents (order-independent)."""
    h = hashlib.sha256()
    for p in sorted(Path(q) for q in paths):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def kernel_cache_dir(kernel_file: Path | None = None) -> Path:
    """Where a kernel defined in ``kernel_file`` is cached: one folder per version of the
    drive's sources and of that file (the drive's sources alone without it)."""
    base = os.environ.get("NUMBA_CACHE_DIR")
    if not base:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        base = str(Path(xdg) / "postproc" / "numba")
    files = set(_DRIVE.glob("*.py")) | ({Path(kernel_file).resolve()} if kernel_file else set())
    return Path(base) / f"drive-{source_key(files)}"


def compiled(fn: Callable) -> Callable:
    """``fn`` compiled by numba (nogil, cached in :func:`kernel_cache_dir`); ``fn`` itself
    where numba is missing."""
    try:
        import numba
        from numba.core import config
    except ImportError:  # pragma: no cover - numba is a declared dependency
        return fn
    # numba reads its cache folder when the dispatcher is made: point it at ours for this
    # kernel only and leave the setting as it was for anybody else's.
    old = config.CACHE_DIR
    config.CACHE_DIR = str(kernel_cache_dir(Path(fn.__code__.co_filename)))
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    finally:
        config.CACHE_DIR = old
