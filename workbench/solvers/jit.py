"""numba's cache, placed where it can be written.

numba caches compiled kernels next to the source file (inside ``site-packages`` for an installed
package) or in a user-wide folder, and fails at import ("cannot cache function ... no locator
available") where neither is writable. Here the cache goes to, in this order:

1. ``NUMBA_CACHE_DIR`` if the user set it (numba's own setting);
2. the user cache folder ``$XDG_CACHE_HOME/workbench/numba`` (``~/.cache/workbench/numba``);
3. nowhere: the kernels compile in every process, with one warning.

Import this module before any kernel is decorated.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path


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
    folder = Path(base) / "workbench" / "numba"
    return str(folder) if _writable(folder) else None


CACHE_DIR = _choose_cache_dir()
CACHE = CACHE_DIR is not None

if CACHE:
    from numba.core import config as _numba_config

    _numba_config.CACHE_DIR = CACHE_DIR
else:
    warnings.warn("workbench: no writable folder for numba's cache (set NUMBA_CACHE_DIR to one); the kernels are "
                  "compiled in every process, which adds a few seconds to the first optimisation", RuntimeWarning,
                  stacklevel=2)
