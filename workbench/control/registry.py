"""The strategies by name: the one list of the shipped strategies and of those other packages
register through the entry-point group ``workbench.strategies``
(``my_strategy = "my_package.module:MyStrategy"``, a subclass of
:class:`~workbench.control.simulator.Strategy`). The contract suite
(:func:`workbench.contracts.check_strategy`) runs on every name here."""

from __future__ import annotations

from ..errors import InputError
from ..solvers.registry import Registry

STRATEGY_GROUP = "workbench.strategies"

BUILT_IN = {
    "ecms": "workbench.control.strategies:ECMS",              # equivalent consumption minimisation (and A-ECMS)
    "rule-based": "workbench.control.strategies:RuleBased",   # a production-style rule set
    "recorded": "workbench.control.strategies:Recorded",      # a recorded control trajectory
    "predictive": "workbench.control.predictive:Predictive",  # receding-horizon DP with a preview
}

STRATEGIES = Registry(STRATEGY_GROUP, BUILT_IN, "strategy")


def strategy(name: str):
    """The strategy class of a name.

    Parameters
    ----------
    name : str
        A name in :data:`STRATEGIES` (shipped or registered through ``workbench.strategies``).

    Returns
    -------
    type
        A subclass of :class:`~workbench.control.simulator.Strategy`.

    Raises
    ------
    InputError
        An unknown name, a target that cannot be loaded, or one that is not a Strategy subclass.
    """
    from .simulator import Strategy

    cls = STRATEGIES.load(name)
    if not (isinstance(cls, type) and issubclass(cls, Strategy)):
        raise InputError(f"entry point group {STRATEGY_GROUP}", name, f"{STRATEGIES[name]!r} is not a subclass of "
                         "workbench.control.simulator.Strategy")
    return cls


def strategies() -> list[str]:
    """Every registered strategy name, sorted."""
    return sorted(STRATEGIES)
