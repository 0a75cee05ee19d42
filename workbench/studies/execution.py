"""Many independent tasks (design variants, report runs): in this process, on a local Dask cluster
or on a Dask cluster at an address, each result stored the moment it arrives.

``scheduler`` is, everywhere it is accepted:

* ``None`` (the default): a local ``dask.distributed.LocalCluster`` with one single-threaded
  worker process per core; a sweep of fewer than :data:`SMALL_SWEEP` tasks, or on a machine of
  one core, runs in this process instead (starting workers would cost more than it saves);
* ``"synchronous"``: in this process, one task after the other (for debugging, and the serial
  reference that a parallel run must equal);
* ``"local"``: always a LocalCluster (``workers`` sets its size);
* ``"tcp://HOST:PORT"``: an existing cluster (``dask scheduler`` and ``dask worker``, on one
  machine or a hundred); its workers need the same workbench installed.

Results are kept in a :class:`ResultStore`, one JSON file per task named by the SHA-256 of
everything the result depends on (its key): a task whose file exists is never computed again,
so an interrupted sweep resumes where it stopped and a repeated one costs nothing. Files are
written whole or not at all (workbench.files).

Tasks are sent in batches (:func:`batch_size`) so that the scheduler's overhead per task, some
milliseconds, stays small next to a solve; a batch's results are stored as soon as it returns.
Each worker warms its numba kernels once, when it starts (:class:`WarmUp`).
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path

from ..files import write_text_atomically
from ..progress import bar, say

SMALL_SWEEP = 4
SCHEDULERS = ("synchronous", "local")


class ResultStore:
    """A folder of task results, ``<folder>/<key>.json``, written atomically."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def get(self, key: str) -> dict | None:
        p = self.path(key)
        try:
            return json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError):  # unreadable: computed again (the file is replaced whole)
            return None

    def put(self, key: str, record: dict) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        write_text_atomically(self.path(key), json.dumps(record, indent=1, sort_keys=True, default=_json_default))


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def check_scheduler(scheduler) -> None:
    from ..errors import InputError

    if scheduler is None or scheduler in SCHEDULERS:
        return
    if not isinstance(scheduler, str) or not scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
        raise InputError("scheduler", repr(scheduler), "is not 'synchronous', 'local' or a Dask scheduler address "
                         "such as tcp://10.0.0.5:8786")
    if scheduler.startswith(("tcp://", "tls://")):
        host, _, port = scheduler.split("://", 1)[1].rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise InputError("scheduler", scheduler, "is not HOST:PORT with a port number in 1-65535 "
                             "(such as tcp://10.0.0.5:8786)")


def batch_size(n_tasks: int, n_workers: int, largest: int = 8) -> int:
    """Tasks per batch: at least four batches per worker (so the load stays balanced at the end),
    at most ``largest`` tasks (so an interrupt loses little)."""
    return max(1, min(largest, math.ceil(n_tasks / max(1, 4 * n_workers))))


def warm_up() -> None:
    """Load (or compile) the DP kernels in this process: one tiny solve."""
    from ..models.cycle import DriveCycle
    from ..solvers import optimize

    cycle = DriveCycle.load("NEDC").part(0.0, 30.0)
    optimize(cycle=cycle, step_s=1.0, error_estimate=False, with_reference=False)


try:  # the plugin exists only where distributed is installed
    from distributed.diagnostics.plugin import WorkerPlugin as _WorkerPlugin
except ImportError:  # pragma: no cover - the core runs without dask
    _WorkerPlugin = object


class WarmUp(_WorkerPlugin):
    """Run :func:`warm_up` once on every worker when it starts (also on workers that join later)."""

    name = "workbench-warm-up"

    def setup(self, worker):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            # Ctrl-C in a terminal reaches the whole process group: the client stops the workers
            # (closing the cluster); a worker that raised KeyboardInterrupt itself would print pages
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        warm_up()


def _run_batch(fn, batch):
    """On a worker: ``fn(payload)`` for each (key, payload), with the time each took."""
    out = []
    for key, payload in batch:
        t0 = time.perf_counter()
        record = fn(payload)
        record.setdefault("runtime_s", time.perf_counter() - t0)
        out.append((key, record))
    return out


def _has_dask() -> bool:
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        return False
    return True


def _has_bokeh() -> bool:
    try:
        import bokeh  # noqa: F401 - Dask's dashboard needs it
    except ImportError:
        return False
    return True


def open_client(scheduler, workers: int | None):
    """A dask.distributed Client (and the LocalCluster it owns, or None)."""
    from ..errors import InputError

    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise InputError("scheduler", repr(scheduler or "local"), "needs Dask: pip install 'hev-workbench[studies]' "
                         "(or use scheduler='synchronous')") from None
    if scheduler in (None, "local"):
        cores = os.cpu_count() or 1
        n = workers or cores
        if n > 8 * cores:
            raise InputError("--workers", str(n), f"is more than 8 worker processes per core ({cores} cores here); "
                             "a local cluster gains nothing beyond one per core")
        dashboard = ":0" if _has_bokeh() else None  # any free port
        # one thread per worker process, and one numba thread: the parallelism is the workers'
        import dask

        # Dask's sampling profiler interrupts a busy worker every 10 ms; the DP needs no profile
        import multiprocessing.process

        if getattr(multiprocessing.process.current_process(), "_inheriting", False):
            raise InputError("scheduler", "local", "a script started a local Dask cluster while it was being imported by a "
                             "worker process: put the sweep under 'if __name__ == \"__main__\":' (or use scheduler='synchronous')")
        try:
            with dask.config.set({"distributed.worker.profile.enabled": False}):
                cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=dashboard,
                                       silence_logs=logging.ERROR, env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
        except RuntimeError as e:  # a worker process could not start: most often a script without the main guard
            raise InputError("scheduler", "local", f"the local Dask cluster did not start ({str(e).splitlines()[0]}); in a "
                             "script, put the sweep under 'if __name__ == \"__main__\":' (worker processes import the "
                             "script again), or use scheduler='synchronous'") from None
        return Client(cluster), cluster
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError, ValueError) as e:  # ValueError: an address Dask cannot parse (a port that is no number)
        raise InputError("scheduler", scheduler, f"cannot connect: {e}") from None
    return client, None


def run_tasks(fn, tasks: list, store: ResultStore | None = None, scheduler=None, workers: int | None = None,
              desc: str = "tasks", keep=lambda record: True, progress=True, stats: dict | None = None,
              on_result=None, largest_batch: int = 8) -> dict:
    """``{key: fn(payload)}`` for ``tasks`` = [(key, payload), ...]: the stored ones read back, the
    others computed (see the module's documentation for ``scheduler``) and stored as they arrive
    when ``keep(record)``. ``fn`` must be importable on the workers (a module-level function).
    ``stats`` (a dict) receives how many were stored, computed, the workers and the wall time;
    ``on_result(key, record)`` is called in this process as each result arrives (and its return
    value is kept instead of the record). ``largest_batch``: at most this many tasks go to a worker
    at once (1 for a few long tasks given longest first, so that the order holds)."""
    check_scheduler(scheduler)
    t0 = time.perf_counter()
    results, pending, queued = {}, [], set()
    for key, payload in tasks:
        record = store.get(key) if store is not None else None
        if record is not None:
            results[key] = dict(record, from_store=True)
        elif key not in queued:
            queued.add(key)
            pending.append((key, payload))
    info = {"tasks": len(tasks), "from_store": len(results), "computed": len(pending), "workers": 0,
            "scheduler": "synchronous", "dashboard": None}
    say_ = say if progress else (lambda line: None)

    def arrived(key, record):
        if on_result is not None:
            record = on_result(key, record)
        record = dict(record, from_store=False)
        if store is not None and keep(record):
            store.put(key, {k: v for k, v in record.items() if k != "from_store"})
        results[key] = record

    one_core = workers == 1 or (workers is None and (os.cpu_count() or 1) == 1)  # a cluster of one worker only adds its start
    local = scheduler == "synchronous" or (scheduler is None and (len(pending) < SMALL_SWEEP or one_core))
    if scheduler is None and not local and not _has_dask():
        say_(f"{desc}: Dask is not installed, so the tasks run in this process "
             "(pip install 'hev-workbench[studies]' for parallel workers)")
        local = True
    with bar(len(pending), desc, unit="task", delay_s=0.0 if pending else 0.5) as shown:
        if not pending:
            pass
        elif local:
            info["workers"] = 1
            for key, payload in pending:
                (key, record), = _run_batch(fn, [(key, payload)])
                arrived(key, record)
                shown.update()
        else:
            client, cluster = open_client(scheduler, workers)
            futures = []
            try:
                from dask.distributed import as_completed

                info["scheduler"] = "local" if cluster is not None else str(scheduler)
                try:
                    info["dashboard"] = client.dashboard_link if (cluster is None or _has_bokeh()) else None
                except Exception:  # noqa: BLE001 - no dashboard: no link
                    info["dashboard"] = None
                if cluster is None:
                    client.wait_for_workers(1, timeout=60)
                n_workers = len(client.scheduler_info()["workers"])
                info["workers"] = n_workers
                say_(f"{desc}: {len(pending)} task(s) on {n_workers} Dask worker(s) ({info['scheduler']})"
                     + (f"; dashboard {info['dashboard']}" if info["dashboard"] else ""))
                client.register_plugin(WarmUp(), name=WarmUp.name)
                size = batch_size(len(pending), n_workers, largest_batch)
                batches = [pending[i:i + size] for i in range(0, len(pending), size)]
                futures = [client.submit(_run_batch, fn, b, pure=False) for b in batches]
                batch_of = {f.key: b for f, b in zip(futures, batches)}
                for future in as_completed(futures):
                    batch = batch_of[future.key]
                    try:
                        done = future.result()
                    except Exception as e:  # noqa: BLE001 - a worker died: the batch fails, the sweep goes on
                        done = [(key, {"status": "failed", "reason": f"{type(e).__name__}: {e}"}) for key, _ in batch]
                    for key, record in done:
                        arrived(key, record)
                    shown.update(len(done))
            finally:
                for f in futures:
                    f.cancel()
                client.close()
                if cluster is not None:
                    cluster.close()
    info["wall_s"] = time.perf_counter() - t0
    if stats is not None:
        stats.update(info)
    return results
