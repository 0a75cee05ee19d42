"""Tasks that wait for an event, for the tests that stop a sweep, a worker or a scheduler while
tasks are known to be running, whatever the machine's speed (tests/test_dask_failures.py,
tests/test_design_study.py). Importable on the Dask workers those tests start (they get this
folder on PYTHONPATH). The gate is a folder named by WORKBENCH_TEST_GATE; nothing here waits for
a time."""

import os
import sys
import time
from pathlib import Path

GATE_ENV = "WORKBENCH_TEST_GATE"
AFTER_ENV = "WORKBENCH_TEST_GATE_AFTER"


def _wait_for_release(gate: Path) -> None:
    (gate / f"waiting-{os.getpid()}").write_text("")
    while not (gate / "release").exists():
        time.sleep(0.05)


def first_then_wait(payload) -> dict:
    """A task record: at once for the first task (it leaves ``<gate>/first``); every later task
    waits until ``<gate>/release`` exists (it leaves ``<gate>/waiting-<pid>`` first)."""
    gate = Path(os.environ[GATE_ENV])
    first = gate / "first"
    if not first.exists():
        first.write_text(str(os.getpid()))
        return {"status": "ok", "reason": None, "co2_g_per_km": 1.0, "worker_pid": os.getpid()}
    _wait_for_release(gate)
    return {"status": "ok", "reason": None, "co2_g_per_km": 2.0, "worker_pid": os.getpid()}


def gated_cli(argv) -> int:
    """``workbench`` with these arguments, its sweep's optima computed for real for the first
    WORKBENCH_TEST_GATE_AFTER tasks and then waiting for the gate's release (run in this process:
    ``--scheduler synchronous``)."""
    from workbench.cli import main
    from workbench.studies import design

    real = design.solve_task
    gate, after = Path(os.environ[GATE_ENV]), int(os.environ.get(AFTER_ENV, "2"))
    calls = [0]

    def solve(payload):
        calls[0] += 1
        if calls[0] > after:
            _wait_for_release(gate)
        return real(payload)

    design.solve_task = solve
    return main(argv)


if __name__ == "__main__":
    sys.exit(gated_cli(sys.argv[1:]))
