"""Learned controllers against the optimum (issue 24).

:class:`~workbench.learn.env.HybridEnv` is a ``gymnasium.Env`` around the causal simulator
(:mod:`workbench.control.simulator`): an episode is a drive cycle, an action a gear, the engine
on or off and a torque split, the reward minus the step's CO2 with the SoC priced, and the DP
optimum's return on the same episode is the reference. ``gymnasium`` is an extra
(``pip install 'hev-workbench[learn]'``): the core never imports it.
:class:`~workbench.learn.synthetic.MarkovCycles` draws synthetic training cycles from a Markov
chain fitted to real ones (numpy only).
"""

from __future__ import annotations

__all__ = ["HybridEnv"]


def __getattr__(name):
    if name == "HybridEnv":  # gymnasium is imported only when the environment is asked for
        from .env import HybridEnv

        return HybridEnv
    raise AttributeError(f"module 'workbench.learn' has no attribute {name!r}")
