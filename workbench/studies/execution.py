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

Tasks may come from a generator (a sweep builds its variants as they are sent): they are taken
as workers become free, so the first task starts at once and only a few batches are held at a
time. They are sent in batches (:func:`batch_size`) so that the scheduler's overhead per task,
some milliseconds, stays small next to a solve; a batch's results are stored as soon as it
returns. Each worker warms its numba kernels once, when it starts (:class:`WarmUp`).

What can go wrong with a cluster is one line (:class:`ClusterError`, the CLI's exit code 2), with
what was kept: an address that is no scheduler or cannot be reached (checked before any work:
``check_scheduler(..., reach=True)``), a scheduler without workers, a cluster that lost its last
worker, a scheduler that stopped. A worker that dies while others go on costs only its batch (a
row marked failed, computed again by the next run). Ctrl-C while a local cluster starts takes
effect once it has started, so that it is shut down whole (no half-started worker processes).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import math
import os
import signal
import socket
import threading
import time
from pathlib import Path

from ..errors import InputError, WorkbenchError
from ..files import write_text_atomically
from ..progress import bar, enabled as bar_enabled, say

SMALL_SWEEP = 4
SCHEDULERS = ("synchronous", "local")
ADDRESS_PREFIXES = ("tcp://", "tls://", "inproc://", "ws://", "wss://")
REACH_TIMEOUT_S = 10.0   # an address that does not answer in this time is refused before any work
WORKER_WAIT_S = 60.0     # a cluster without a worker for this long is an error, not an endless wait
POLL_S = 2.0             # how often a waiting run looks at its cluster


class ClusterError(WorkbenchError):
    """The Dask cluster failed as a whole (no worker, a lost scheduler): the message says what
    happened, what was kept and what to do."""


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

    def count(self) -> int:
        """The stored results (an upper figure of what a resumed study need not compute again)."""
        try:
            return sum(1 for _ in self.folder.glob("*.json"))
        except OSError:
            return 0


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def check_scheduler(scheduler, reach: bool = False) -> None:
    """InputError unless ``scheduler`` is None, 'synchronous', 'local' or a Dask address; with
    ``reach``, a tcp:// or tls:// address must also accept a connection (within REACH_TIMEOUT_S),
    so that a wrong address is refused before any work and not after it."""
    if scheduler is None or scheduler in SCHEDULERS:
        return
    if not isinstance(scheduler, str) or not scheduler.startswith(ADDRESS_PREFIXES):
        raise InputError("scheduler", repr(scheduler), "is not 'synchronous', 'local' or a Dask scheduler address "
                         "such as tcp://10.0.0.5:8786")
    if scheduler.startswith(("tcp://", "tls://")):
        host, _, port = scheduler.split("://", 1)[1].rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise InputError("scheduler", scheduler, "is not HOST:PORT with a port number in 1-65535 "
                             "(such as tcp://10.0.0.5:8786)")
        if reach:
            try:
                with socket.create_connection((host.strip("[]"), int(port)), timeout=REACH_TIMEOUT_S):
                    pass
            except OSError as e:
                reason = e.strerror or type(e).__name__
                if isinstance(e, socket.timeout):
                    reason = f"no answer in {REACH_TIMEOUT_S:g} s"
                raise InputError("scheduler", scheduler, f"cannot connect ({reason}): is a Dask scheduler running "
                                 "there? (start one with 'dask scheduler', or use 'local')") from None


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


@contextlib.contextmanager
def interrupt_held():
    """Ctrl-C (SIGINT) while the block runs takes effect when it ends, as KeyboardInterrupt.

    Used while a local cluster starts: the worker processes started inside inherit SIGINT
    blocked (a terminal's Ctrl-C reaches the whole process group, and a worker interrupted while
    it imports prints pages of tracebacks); the cluster, once started, is then shut down whole by
    the caller. Outside the main thread (where Python takes no signals) it does nothing."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield  # no signals here (another thread), or no signal masks (Windows)
        return
    caught = []

    def hold(signum, frame):  # a SIGINT taken by a thread that does not block it
        caught.append(signum)

    previous = signal.signal(signal.SIGINT, hold)
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if signal.SIGINT in signal.sigpending():
            signal.sigwait({signal.SIGINT})  # taken here, while still blocked
            caught.append(signal.SIGINT)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


@contextlib.contextmanager
def _distributed_quiet():
    """Dask's own loggers say nothing below CRITICAL while a run is open: what goes wrong with the
    cluster is said once, by this module (a lost scheduler otherwise logs a traceback per retry)."""
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


class Cluster:
    """An open Dask client (and the LocalCluster it owns, or None): ``n_workers`` (threads that
    take tasks), ``name`` ('local' or the address), ``dashboard`` (a link or None). Close it with
    :meth:`close` (or use it as a context manager)."""

    def __init__(self, client, cluster, name: str):
        self.client, self.cluster, self.name = client, cluster, name
        self.dashboard = None
        try:
            services = client.scheduler_info().get("services", {})
            if "dashboard" in services and (cluster is None or _has_bokeh()):
                self.dashboard = client.dashboard_link
        except Exception:  # noqa: BLE001 - no dashboard: no link
            self.dashboard = None

    @property
    def n_workers(self) -> int:
        """The threads of the cluster's workers (each takes one batch at a time)."""
        return int(sum(self.client.nthreads().values()))

    def wait_for_workers(self, say_=None) -> int:
        """The number of worker threads, once there is at least one (ClusterError after WORKER_WAIT_S)."""
        t0 = time.monotonic()
        said = False
        while True:
            n = self._threads_or_lost()
            if n:
                return n
            if not said and say_ is not None:
                say_(f"waiting for a Dask worker to join {self.name} (at most {WORKER_WAIT_S:g} s)")
                said = True
            if time.monotonic() - t0 > WORKER_WAIT_S:
                raise ClusterError(f"scheduler {self.name}: no worker has joined it in {WORKER_WAIT_S:g} s: start workers "
                                   f"('dask worker {self.name}') or use --scheduler local")
            time.sleep(min(POLL_S, 0.5))

    def _threads_or_lost(self) -> int:
        if self.client.status not in ("running", "newly-created"):
            raise ClusterError(self._lost())
        try:
            return int(sum(self.client.nthreads().values()))
        except (OSError, WorkbenchError) as e:
            raise ClusterError(self._lost()) from e
        except Exception as e:  # noqa: BLE001 - a closed comm is no OSError in every Dask version
            if "closed" in str(e).lower() or "connection" in str(e).lower():
                raise ClusterError(self._lost()) from None
            raise

    def _lost(self) -> str:
        return f"scheduler {self.name}: the connection was lost (the scheduler stopped or the network failed)"

    def close(self) -> None:
        with _distributed_quiet():
            try:
                self.client.close()
            except Exception:  # noqa: BLE001 - a client of a lost scheduler closes with an error
                pass
            if self.cluster is not None:
                try:
                    self.cluster.close()
                except Exception:  # noqa: BLE001
                    pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def open_cluster(scheduler, workers: int | None, say_=None) -> Cluster:
    """A dask.distributed Client on a new LocalCluster (``scheduler`` None or 'local', ``workers``
    processes) or on the scheduler at an address, with at least one worker (see the module's
    documentation for what is refused and how)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise InputError("scheduler", repr(scheduler or "local"), "needs Dask: pip install 'hev-workbench[studies]' "
                         "(or use scheduler='synchronous')") from None
    check_scheduler(scheduler)
    if scheduler in (None, "local"):
        cores = os.cpu_count() or 1
        n = workers or cores
        if n > 8 * cores:
            raise InputError("--workers", str(n), f"is more than 8 worker processes per core ({cores} cores here); "
                             "a local cluster gains nothing beyond one per core")
        import multiprocessing.process

        if getattr(multiprocessing.process.current_process(), "_inheriting", False):
            raise InputError("scheduler", "local", "a script started a local Dask cluster while it was being imported by a "
                             "worker process: put the sweep under 'if __name__ == \"__main__\":' (or use scheduler='synchronous')")
        import dask

        dashboard = ":0" if _has_bokeh() else None  # any free port
        from multiprocessing import resource_tracker

        # started here, before SIGINT is held: started by Dask's loop thread, it would unblock SIGINT
        # in that thread, and the worker processes it starts would take Ctrl-C while they import
        resource_tracker.ensure_running()
        cluster = client = None
        try:
            with interrupt_held(), _distributed_quiet():
                try:
                    # one thread per worker process, and one numba thread: the parallelism is the workers';
                    # Dask's sampling profiler interrupts a busy worker every 10 ms: the DP needs no profile
                    with dask.config.set({"distributed.worker.profile.enabled": False}):
                        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                               dashboard_address=dashboard, silence_logs=logging.CRITICAL,
                                               env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
                except RuntimeError as e:  # a worker process could not start: most often a script without the main guard
                    raise InputError("scheduler", "local", f"the local Dask cluster did not start ({str(e).splitlines()[0]}); "
                                     "in a script, put the sweep under 'if __name__ == \"__main__\":' (worker processes "
                                     "import the script again), or use scheduler='synchronous'") from None
                client = Client(cluster)
        except BaseException:  # Ctrl-C (taken once the cluster had started), or a start that failed
            with _distributed_quiet():
                for part in (client, cluster):
                    try:
                        if part is not None:
                            part.close()
                    except Exception:  # noqa: BLE001
                        pass
            raise
        return Cluster(client, cluster, "local")
    check_scheduler(scheduler, reach=True)  # a refused port at once, not after Dask's retries
    try:
        with interrupt_held(), _distributed_quiet():
            client = Client(scheduler, timeout=f"{REACH_TIMEOUT_S:g}s")
    except (OSError, TimeoutError, ValueError) as e:  # ValueError: an address Dask cannot parse (a port that is no number)
        raise InputError("scheduler", scheduler, f"cannot connect: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    handle = Cluster(client, None, str(scheduler))
    try:
        handle.wait_for_workers(say_)
    except BaseException:
        handle.close()
        raise
    return handle


def open_client(scheduler, workers: int | None):
    """A dask.distributed Client (and the LocalCluster it owns, or None): :func:`open_cluster`."""
    handle = open_cluster(scheduler, workers)
    return handle.client, handle.cluster


def run_tasks(fn, tasks, store: ResultStore | None = None, scheduler=None, workers: int | None = None,
              desc: str = "tasks", keep=lambda record: True, progress=True, stats: dict | None = None,
              on_result=None, largest_batch: int = 8, n_tasks: int | None = None, cluster: Cluster | None = None) -> dict:
    """``{key: fn(payload)}`` for ``tasks`` = [(key, payload), ...] (a list, or any iterable of
    ``n_tasks`` pairs, taken as workers become free): the stored ones read back, the others
    computed (see the module's documentation for ``scheduler``) and stored as they arrive when
    ``keep(record)``. ``fn`` must be importable on the workers (a module-level function).

    Parameters
    ----------
    stats : dict, optional
        Receives how many were stored, computed, the workers and the wall time [s].
    on_result : callable, optional
        ``on_result(key, record)`` is called in this process as each result arrives (and its
        return value is kept instead of the record).
    largest_batch : int
        At most this many tasks go to a worker at once (1 for a few long tasks given longest
        first, so that the order holds).
    cluster : Cluster, optional
        An open cluster (:func:`open_cluster`) to use instead of ``scheduler``; it stays open.

    Raises
    ------
    ClusterError
        No worker, a cluster that lost its last worker or a scheduler that stopped (what was
        stored stays stored).
    """
    check_scheduler(scheduler)
    t0 = time.perf_counter()
    if n_tasks is None:
        tasks = list(tasks)
        n_tasks = len(tasks)
    source = iter(tasks)
    results, queued = {}, set()
    info = {"tasks": n_tasks, "from_store": 0, "computed": 0, "workers": 0, "scheduler": "synchronous", "dashboard": None,
            "store": store is not None}
    say_ = say if progress else (lambda line: None)
    tenths = [0]

    def tick(n=1):
        shown.update(n)
        done = len(results)
        if progress and not bar_enabled() and n_tasks >= 20 and int(10 * done / n_tasks) > tenths[0]:
            tenths[0] = int(10 * done / n_tasks)  # no bar (a log, a pipe): a line per tenth
            say_(f"{desc}: {done} of {n_tasks} ({100 * done / n_tasks:.0f} %) after {time.perf_counter() - t0:.0f} s")

    def pending():
        """The tasks to compute, in order; the stored ones (and a key given twice) are taken on the way."""
        for key, payload in source:
            if key in results or key in queued:  # the same task twice (two variants that are one vehicle)
                shown.update()
                continue
            record = store.get(key) if store is not None else None
            if record is not None:
                results[key] = dict(record, from_store=True)
                info["from_store"] += 1
                tick()
            else:
                queued.add(key)
                yield key, payload

    def arrived(key, record):
        if on_result is not None:
            record = on_result(key, record)
        record = dict(record, from_store=False)
        if store is not None and keep(record):
            store.put(key, {k: v for k, v in record.items() if k != "from_store"})
        results[key] = record
        info["computed"] += 1

    with bar(n_tasks, desc, unit="task", delay_s=0.0) as shown:
        todo = pending()
        # a few tasks are taken first: fewer than SMALL_SWEEP to compute run here (workers would cost more)
        first = list(itertools.islice(todo, SMALL_SWEEP))
        one_core = workers == 1 or (workers is None and (os.cpu_count() or 1) == 1)  # one worker only adds its start
        local = cluster is None and (scheduler == "synchronous"
                                     or (scheduler is None and (len(first) < SMALL_SWEEP or one_core)))
        if cluster is None and scheduler is None and not local and not _has_dask():
            say_(f"{desc}: Dask is not installed, so the tasks run in this process "
                 "(pip install 'hev-workbench[studies]' for parallel workers)")
            local = True
        if not first:
            pass
        elif local:
            info["workers"] = 1
            for key, payload in itertools.chain(first, todo):
                (key, record), = _run_batch(fn, [(key, payload)])
                arrived(key, record)
                tick()
        else:
            handle = cluster or open_cluster(scheduler, workers, say_)
            try:
                with _distributed_quiet():
                    _run_on_cluster(handle, fn, itertools.chain(first, todo), n_tasks, info, desc, say_, arrived, tick,
                                    largest_batch)
            finally:
                if cluster is None:
                    handle.close()
    info["wall_s"] = time.perf_counter() - t0
    if stats is not None:
        stats.update({k: v for k, v in info.items() if k != "store"})
    return results


def _run_on_cluster(handle: Cluster, fn, todo, n_tasks, info, desc, say_, arrived, tick, largest_batch) -> None:
    from dask.distributed import wait

    n_workers = handle.wait_for_workers(say_)
    info["scheduler"], info["workers"], info["dashboard"] = handle.name, n_workers, handle.dashboard
    say_(f"{desc}: on {n_workers} Dask worker(s) ({handle.name})" + (f"; dashboard {handle.dashboard}" if handle.dashboard else ""))
    client = handle.client
    client.register_plugin(WarmUp(), name=WarmUp.name)
    size = batch_size(n_tasks - info["from_store"], n_workers, largest_batch)
    in_flight = {}
    most = 4 * n_workers + 2  # batches held at once: every worker busy, and the rest not yet built

    def fill():
        while len(in_flight) < most:
            batch = list(itertools.islice(todo, size))
            if not batch:
                return
            in_flight[client.submit(_run_batch, fn, batch, pure=False)] = batch

    fill()
    idle_since = None
    try:
        while in_flight:
            try:
                done, _ = wait(list(in_flight), timeout=POLL_S, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = ()
            except Exception:  # noqa: BLE001 - FuturesCancelledError: the scheduler is gone
                done = [f for f in in_flight if f.status != "pending"]
            for future in done:
                batch = in_flight.pop(future)
                if future.status == "cancelled" or handle.client.status not in ("running", "newly-created"):
                    raise ClusterError(handle._lost() + _kept(info))
                try:
                    records = future.result()
                except Exception as e:  # noqa: BLE001 - a worker died or a task raised: its batch fails, the run goes on
                    reason = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}".rstrip(": ")
                    records = [(key, {"status": "failed", "reason": reason}) for key, _ in batch]
                for key, record in records:
                    arrived(key, record)
                tick(len(records))
            if done:
                idle_since = None
                fill()
                continue
            try:
                workers_now = handle._threads_or_lost()
            except ClusterError as e:
                raise ClusterError(str(e) + _kept(info)) from None
            if workers_now:
                idle_since = None
            elif idle_since is None:
                idle_since = time.monotonic()
            elif time.monotonic() - idle_since > WORKER_WAIT_S:
                raise ClusterError(f"scheduler {handle.name}: the cluster has had no worker for {WORKER_WAIT_S:g} s (the "
                                   "last one stopped or died)" + _kept(info))
    finally:
        for f in in_flight:
            try:
                f.cancel()
            except Exception:  # noqa: BLE001 - a lost scheduler cancels nothing
                pass


def _kept(info) -> str:
    if not info.get("store"):
        return f" ({info['computed']} of {info['tasks']} task(s) had finished)"
    return (f"; the {info['computed']} result(s) computed before are stored, and the same command computes the rest "
            "once the cluster is back (or with --scheduler local)")
