"""numba for the kernels: what a call would compile (said before the wait), and how many threads may
solve side by side; the cache folder and the one decorator (:func:`kernel`) come from
:mod:`workbench.models.compiled` (the models compile their physics too) and are re-exported here.

:func:`kernel` is the decorator of every kernel; :func:`announce_compilation` says "compiling the solver kernels ..." where a call needs a
kernel neither compiled in this process nor in the cache (:func:`is_ready`); :func:`threads` is
the number of solves that may run side by side now.
"""

from __future__ import annotations

import os
import time

from ..models.compiled import CACHE, CACHE_DIR, kernel  # noqa: F401 (re-exported: the one decorator)


def is_ready(dispatcher) -> bool:
    """True if calling ``dispatcher`` (a kernel) needs no compilation: it has a specialisation in
    this process, or numba's cache holds one made from the same source, by the same numba and
    Python, for this CPU (the entries numba itself would load). Reads the kernel's cache index
    only; False where the cache cannot be read."""
    if dispatcher.signatures:
        return True
    cache = getattr(dispatcher, "_cache", None)
    index_file = getattr(cache, "_cache_file", None)
    if index_file is None:  # no cache (numba's NullCache)
        return False
    try:
        codegen = dispatcher.targetctx.codegen()
        return any(key == cache._index_key(key[0], codegen) for key in index_file._load_index())
    except Exception:  # numba's private cache layout changed: assume a compilation (at worst said needlessly)
        return False


def _other_runnable() -> float:
    """The tasks other than the caller that want a core now: the runnable tasks of /proc/loadavg
    (the median of three looks 1 ms apart) less the caller; where there is no such file, the
    1-minute load average."""
    try:
        counts = []
        for look in range(3):
            if look:
                time.sleep(0.001)
            with open("/proc/loadavg") as f:
                counts.append(int(f.read().split()[3].split("/")[0]))
        return float(sorted(counts)[1] - 1)
    except (OSError, ValueError, IndexError):
        try:
            return os.getloadavg()[0]
        except (AttributeError, OSError):  # no load figure at all (Windows)
            return 0.0


def threads() -> int:
    """How many solves may run side by side in this process now (threads, the kernels releasing
    the GIL). NUMBA_NUM_THREADS if set (1, as the workers of a study set it, runs everything in
    the calling thread); else the cores this process may run on that other work leaves free at
    this moment, at least 1. A busy machine so gets one thread: two threads of one process that
    hand the GIL to each other are slower there than one, as each waits for the other to be
    scheduled (benchmarks/bench_threads.py). The kernels themselves run on one thread each."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        cores = os.cpu_count() or 1
    given = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if given:
        try:
            n = int(given)
        except ValueError:  # numba refuses it at import; here: numba's own count
            from numba import config

            n = int(config.NUMBA_NUM_THREADS)
        return max(1, min(n, cores))
    return max(1, min(cores, int(cores - _other_runnable() + 1e-9)))


# =============================================================================================
# What a solve compiles, and saying so before the wait
# =============================================================================================
# The kernels (in workbench.solvers.kernels) each method's solve calls, optimize()'s replay
# included, are its solver class's ``compiled_kernels`` (solve_kernels); here the compile time of
# each: CPU seconds of its first call on an empty cache, its callees included where it compiles
# them first, on the reference machine (2 cores, quiet, numba 0.68; benchmarks/bench_compile.py).
# Kept here, not in kernels.py: any change to that file makes numba compile every kernel again.
#: the compiled rules of the physics that the Python side calls (the power-train windows, the
#: levels, the maps): every method's problem needs them (workbench.models.battery_model,
#: drive_model, machine_model)
RULE_KERNELS = ("powers_within", "engine_torques_nm", "current_for_soc_change_a", "battery_powers_from_motor_w",
                "block_powers_from_currents_w", "co2_rates_g_per_s", "motor_currents_a", "speed_cells")
COMPILE_S = {"mixed_backward_slots": 2.5, "mixed_forward_slots": 3.0, "grid_backward_slots": 3.0, "grid_forward_slots": 0.6,
             "exact_stage_costs": 3.3, "fixed_level_steps": 0.46, "boundary_line": 1.4, "mixed_backward": 2.1,
             "mixed_forward": 2.9, "_grid_value": 0.15, "replay_soc": 0.33, "backward": 1.3, "grid_backward": 3.0,
             "grid_forward": 0.45, "powers_within": 0.86, "engine_torques_nm": 0.22, "current_for_soc_change_a": 0.16,
             "battery_powers_from_motor_w": 0.15, "block_powers_from_currents_w": 0.13, "motor_currents_a": 0.85,
             "co2_rates_g_per_s": 0.25, "speed_cells": 0.12}
# quiet machine (load 0.3-0.7), 2026-12-20 after the compiled physics of issue 21 (the least of 3
# runs; the grid's scaled from the kernels' ratio to the run before it: x 1.5); the maps' rules
# (machine_model) measured 2026-12-21 at load 2.3 and scaled by exact_stage_costs' ratio (x 0.69); the
# slots' kernels (issue 26) estimated from their size beside mixed_backward/mixed_forward, not measured
_announced: set[str] = set()


def solve_kernels(method: str) -> tuple:
    """The kernels a solve of ``method`` compiles: its class's ``compiled_kernels`` (the registry's;
    an unknown or unloadable name: none, its own solve says why)."""
    from ..errors import InputError
    from .registry import solver

    try:
        return tuple(solver(method).compiled_kernels)
    except InputError:
        return ()


def announce_compilation(methods, say) -> float:
    """Say "compiling the solver kernels (once per installation, about N s)" through ``say`` (a
    callable taking a line; None: nothing is said) if the solves of ``methods`` (names of
    workbench.solvers.METHODS) need a kernel that is neither compiled in this process nor held
    by numba's cache (:func:`is_ready`). N is the reference machine's compile time of the missing
    kernels (COMPILE_S). Said once per process for each kernel. Returns N (0.0: nothing to compile,
    already said, or ``say`` None)."""
    from ..models import battery_model, drive_model, machine_model
    from . import kernels

    if say is None:
        return 0.0
    names = sorted(({k for m in methods for k in solve_kernels(m)} | set(RULE_KERNELS)) - _announced)
    modules = (kernels, battery_model, drive_model, machine_model)
    todo = [n for n in names if not is_ready(next(getattr(m, n) for m in modules if hasattr(m, n)))]
    _announced.update(names)
    if not todo:
        return 0.0
    seconds = sum(COMPILE_S.get(n, 1.0) for n in todo)
    where = "once per installation" if CACHE else "in every process: no folder for numba's cache"
    say(f"compiling the solver kernels ({where}, about {max(1, round(seconds))} s)")
    return seconds
