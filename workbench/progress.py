"""Progress bars for long work (backward recursions, sweeps, comparisons, reports), quiet when
nobody watches.

A bar is drawn on stderr when stderr is a terminal; ``WORKBENCH_PROGRESS=1`` forces bars (for a
terminal that does not say it is one), ``WORKBENCH_PROGRESS=0`` silences them. In notebooks and
papermill reports stderr is no terminal, so they stay clean. Lines said while a bar is drawn go
through :func:`say`, so that they do not tear the bar. Work run in a thread beside other work that
draws its own bars runs :func:`silenced` (one bar at a time on a line).
"""

from __future__ import annotations

import os
import sys
import threading
from contextlib import contextmanager

ENV = "WORKBENCH_PROGRESS"
_thread = threading.local()


@contextmanager
def silenced():
    """Inside the block, the calling thread draws no bars (:func:`enabled` is False for it)."""
    before = getattr(_thread, "silenced", False)
    _thread.silenced = True
    try:
        yield
    finally:
        _thread.silenced = before


def enabled() -> bool:
    if getattr(_thread, "silenced", False):
        return False
    flag = os.environ.get(ENV, "").strip().lower()
    if flag in ("1", "true", "yes", "on"):
        return True
    if flag in ("0", "false", "no", "off"):
        return False
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # a closed or replaced stderr
        return False


class _Quiet:
    """What :func:`bar` gives when no bar is drawn: the same calls, doing nothing."""

    def update(self, n=1):
        pass

    def set_postfix_str(self, text):
        pass

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def bar(total: int, desc: str, unit: str = "it", leave: bool = False, delay_s: float = 0.5):
    """A tqdm bar on stderr if :func:`enabled`, else a silent stand-in; use as a context manager.
    The bar appears only once the work has taken ``delay_s``: short work draws nothing."""
    if not enabled():
        return _Quiet()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=leave, file=sys.stderr, dynamic_ncols=True, delay=delay_s)


def say(line: str) -> None:
    """Print a progress line on stderr, above any bar being drawn."""
    if enabled():
        from tqdm import tqdm

        tqdm.write(line, file=sys.stderr)
    else:
        print(line, file=sys.stderr, flush=True)
