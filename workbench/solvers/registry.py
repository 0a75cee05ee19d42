"""The solvers by method name: the one list of methods. A new method is one module with a
:class:`~workbench.solvers.base.Solver` subclass and one line here, or, from another package, one
entry point in the group ``workbench.solvers`` (``my_method = "my_package.module:MySolver"``); the
entry point, the result builder, the CLI, the report runner and the time guard take it from here,
and what they need to know of a method is an attribute of its class (see
:class:`~workbench.solvers.base.Solver`)."""

from __future__ import annotations

from collections.abc import MutableMapping
from importlib import import_module

from ..errors import InputError

SOLVER_GROUP = "workbench.solvers"

BUILT_IN = {
    "exact": "workbench.solvers.exact:ExactSolver",      # the paper's SoC-level method (ch. 4)
    "grid": "workbench.solvers.grid:GridSolver",         # DPM / DynaProg: control grid, interpolated cost-to-go
    "mixed": "workbench.solvers.mixed:MixedSolver",      # exact levels where continuous, interpolated where fixed
}


class Registry(MutableMapping):
    """Names to ``"module:attribute"`` targets: the built-ins, then the entry points of ``group``
    (read once, when the registry is first used: a package installed later in the same process is
    not seen). A mapping, so that a test may add a name for its duration.

    Parameters
    ----------
    group : str
        The entry-point group of third-party additions (importlib.metadata).
    built_in : dict
        The shipped names and targets; an entry point may not take one of these names.
    what : str
        What is registered, for messages ('method', 'strategy').
    """

    def __init__(self, group: str, built_in: dict, what: str):
        self.group, self.what = group, what
        self._names = dict(built_in)
        self._built_in = frozenset(built_in)
        self._origin = {name: "workbench" for name in built_in}
        self._loaded = False

    def _load(self):
        if self._loaded:
            return
        self._loaded = True
        from importlib.metadata import entry_points

        for ep in entry_points(group=self.group):
            dist = getattr(ep, "dist", None)
            origin = f"{dist.name} {dist.version}" if dist is not None else "an installed package"
            if ep.name in self._names:
                self._loaded = False
                raise InputError(f"entry point group {self.group}", ep.name,
                                 f"{origin} registers a {self.what} under a name that {self._origin[ep.name]} already "
                                 f"uses ({self._names[ep.name]}); the package must choose another name")
            self._names[ep.name] = ep.value
            self._origin[ep.name] = origin

    def origin(self, name: str) -> str:
        """Who registered ``name``: 'workbench' for a built-in, else the distribution and its version.

        Parameters
        ----------
        name : str
            A registered name.

        Returns
        -------
        str
            'workbench', '<distribution> <version>' of an entry point, or 'a test or a session'
            for a name set in Python (or not registered at all).

        Raises
        ------
        InputError
            On first use, an entry point takes a name already registered.
        """
        self._load()
        return self._origin.get(name, "a test or a session")

    def __getitem__(self, name):
        self._load()
        return self._names[name]

    def __setitem__(self, name, target):
        self._load()
        self._names[name] = target

    def __delitem__(self, name):
        self._load()
        del self._names[name]

    def __iter__(self):
        self._load()
        return iter(list(self._names))

    def __len__(self):
        self._load()
        return len(self._names)

    def __repr__(self):
        self._load()
        return f"Registry({self.group!r}, {self._names!r})"

    def load(self, name: str):
        """The object a name stands for (imported on first use).

        Parameters
        ----------
        name : str
            A registered name.

        Returns
        -------
        object
            The attribute its ``"module:attribute"`` target names (the module itself without one).

        Raises
        ------
        InputError
            The name is not registered, or its target cannot be imported or does not exist.
        """
        if not isinstance(name, str) or name not in self:
            raise InputError("settings" if self.what == "method" else self.what, self.what,
                             f"{name!r} is not one of {sorted(self)}")
        target = self[name]
        module, _, attribute = target.partition(":")
        try:
            obj = import_module(module)
            for part in attribute.split(".") if attribute else ():
                obj = getattr(obj, part)
        except (ImportError, AttributeError) as e:
            raise InputError(f"entry point group {self.group}", name,
                             f"{self.origin(name)} registers {target!r}, which cannot be loaded: {e}") from None
        return obj

    def load_subclass(self, name: str, base: type) -> type:
        """The class a name stands for, checked to be a subclass of ``base``.

        Parameters
        ----------
        name : str
            A registered name.
        base : type
            The class it must derive from (:class:`~workbench.solvers.base.Solver`,
            :class:`~workbench.control.simulator.Strategy`).

        Returns
        -------
        type
            The registered class.

        Raises
        ------
        InputError
            As :meth:`load`, or the target is not a subclass of ``base``.
        """
        cls = self.load(name)
        if not (isinstance(cls, type) and issubclass(cls, base)):
            raise InputError(f"entry point group {self.group}", name, f"{self[name]!r} is not a subclass of "
                             f"{base.__module__}.{base.__qualname__}")
        return cls


METHODS = Registry(SOLVER_GROUP, BUILT_IN, "method")
#: the method a solve takes when none is given
DEFAULT_METHOD = "mixed"


def default_method(driveability: bool = False) -> str:
    """The method a solve takes when none is given: :data:`DEFAULT_METHOD`, or, where driveability
    penalties or constraints are set and it does not support them, the first method of
    the built-in methods whose class does (``supports_driveability``: the paper's exact method).

    Parameters
    ----------
    driveability : bool
        Whether the settings ask for driveability penalties or constraints.

    Returns
    -------
    str
        A name in :data:`METHODS`.
    """
    if not driveability or solver(DEFAULT_METHOD).supports_driveability:
        return DEFAULT_METHOD
    for name in BUILT_IN:  # the shipped ones, in their order: an installed package does not change a default
        if solver(name).supports_driveability:
            return name
    return DEFAULT_METHOD  # none does: Settings' validation names the problem


def solver(method: str):
    """The solver class of a method name.

    Parameters
    ----------
    method : str
        A name in :data:`METHODS` (built-in or registered through the ``workbench.solvers`` entry points).

    Returns
    -------
    type
        A subclass of :class:`~workbench.solvers.base.Solver`.

    Raises
    ------
    InputError
        An unknown name, a target that cannot be loaded, or one that is not a Solver subclass.
    """
    from .base import Solver

    return METHODS.load_subclass(method, Solver)


def methods() -> list[str]:
    """Every registered method name, sorted (the CLI's choices, the contract suite's parameters).

    Returns
    -------
    list of str
        The built-in names and those of the ``workbench.solvers`` entry points.
    """
    return sorted(METHODS)
