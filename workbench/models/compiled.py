"""numba for every compiled function of the package: the cache placed where it can be written,
and the one decorator (:func:`kernel`).

The compiled physics (:mod:`.battery_model`, :mod:`.drive_model`) and the solvers' kernels
(:mod:`workbench.solvers.kernels`) are decorated here, in the lowest layer that compiles, so that
the models need no import from the solvers. :mod:`workbench.solvers.jit` re-exports the names.

numba caches compiled kernels next to the source file (inside ``site-packages`` for an installed
package) or in a user-wide folder, and fails at import ("cannot cache function ... no locator
available") where neither is writable. Here the cache goes to, in this order:

1. ``NUMBA_CACHE_DIR`` if the user set it (numba's own setting);
2. the user cache folder ``$XDG_CACHE_HOME/workbench/numba/<source key>`` (``~/.cache/workbench/numba/...``,
   a folder per content of the package's sources: :func:`source_key`);
3. nowhere: the kernels compile in every process, with one warning.

Import this module before any kernel is decorated (every module that decorates one imports it).
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path

import numpy as np


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
        return True
    except OSError:
        return False


def _choose_cache_dir() -> str | None:
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return user if _writable(Path(user)) else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    folder = Path(base) / "workbench" / "numba" / source_key()
    return str(folder) if _writable(folder) else None


def source_key() -> str:
    """16 hex digits of the SHA-256 of the package's Python sources and numba's version: the
    user-wide cache's subfolder. numba keys its cache by a source file's path and time stamp, and
    unpickles an index before it compares them: after an upgrade that removed a type a cached
    kernel took (a NamedTuple bundle), loading the old index raised AttributeError instead of
    compiling again. A folder per content never holds another version's index."""
    import hashlib

    import numba

    digest = hashlib.sha256(numba.__version__.encode())
    package = Path(__file__).resolve().parent.parent
    for path in sorted(package.rglob("*.py")):
        digest.update(str(path.relative_to(package)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


CACHE_DIR = _choose_cache_dir()
CACHE = CACHE_DIR is not None

if CACHE:
    from numba.core import config as _numba_config

    _numba_config.CACHE_DIR = CACHE_DIR
else:
    warnings.warn("workbench: no writable folder for numba's cache (set NUMBA_CACHE_DIR to one); the kernels are "
                  "compiled in every process, which adds a few seconds to the first optimisation", RuntimeWarning,
                  stacklevel=3)


def kernel(function=None, *, inline: bool = False):
    """numba's ``njit`` with the options every compiled function of the package takes.

    * ``cache``: compiled once per installation (see :data:`CACHE_DIR`);
    * ``nogil``: a kernel releases the GIL, so that solves can run side by side in threads;
    * ``error_model="numpy"``: division follows IEEE (inf or NaN on a zero divisor, which the
      solvers' validation excludes) instead of a test and a ZeroDivisionError around every
      division: the mixed method's backward recursion runs 30-45 % faster, with the same numbers;
    * no ``parallel``: compiling numba's parallel loops took more than half of the first call's
      compile time, and its OpenMP threads spin on a busy machine (benchmarks/README.md);
    * ``inline=True``: numba inlines the function into every caller. Only for helpers that take
      the large groups of arrays (KernelWindows, MotorRows, ...) inside the hot loops: called,
      they make those loops 3-7 times slower. Helpers of a few numbers and arrays are called
      (as fast, measured), which compiles each once instead of once per call site.

    Use as ``@kernel`` or ``@kernel(inline=True)``.
    """
    from numba import njit

    options = dict(cache=CACHE, nogil=True, error_model="numpy")
    if inline:
        options["inline"] = "always"
    decorate = njit(**options)
    return decorate if function is None else decorate(function)


@kernel
def interp(x, xp, fp):
    """np.interp at one point, with numba's arithmetic for it (numpy's ``arr_interp``): the
    interval xp[j] <= x < xp[j+1] (the last such j), slope times the distance from xp[j] plus
    fp[j]; fp at the ends outside; NaN for NaN; a table of one point gives its value. Bit for bit
    np.interp in a kernel (tested), in a tenth of its compile time (numba's takes 2-3 s)."""
    n = xp.shape[0]
    if n == 1:
        return fp[0]
    if np.isnan(x):
        return x
    if x > xp[n - 1]:
        return fp[n - 1]
    if x < xp[0]:
        return fp[0]
    lo, hi = 0, n  # bisection for the last j with xp[j] <= x
    while lo < hi:
        mid = (lo + hi) >> 1
        if x >= xp[mid]:
            lo = mid + 1
        else:
            hi = mid
    j = lo - 1
    if j == n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    y = slope * (x - xp[j]) + fp[j]
    if np.isnan(y):  # NaN from one side (an infinite fp): try the other
        y = slope * (x - xp[j + 1]) + fp[j + 1]
        if np.isnan(y) and fp[j] == fp[j + 1]:
            y = fp[j]
    return y


@kernel
def interp_row(x, y, n, xq):
    """Linear interpolation on increasing x[0:n] (duplicates allowed); NaN outside and for NaN."""
    if not (x[0] <= xq <= x[n - 1]):  # NaN as well (every comparison with it is false)
        return np.nan
    for j in range(n - 1):
        if xq <= x[j + 1] and x[j + 1] > x[j]:
            return y[j] + (xq - x[j]) * (y[j + 1] - y[j]) / (x[j + 1] - x[j])
    return y[n - 1]
