"""The public API is documented in numpy style, for the next maintainer (issue 21, point 7).

The API is what a user imports from ``workbench`` (its ``__all__``, with the public methods and
properties of its classes) and the extension points a maintainer works with: the contract suites
(:mod:`workbench.contracts`), the two registries, the :class:`~workbench.solvers.base.Solver`
base class with what it takes and gives (``Problem``, ``Trajectory``),
:func:`~workbench.solvers.base.end_window` and
:func:`~workbench.solvers.base.final_values`, the terminal values
(:mod:`workbench.solvers.values`), the strategy base class and the simulator
(:mod:`workbench.control.simulator`) and the design study
(:func:`workbench.studies.design.sweep`).

Each object must have a one-line summary; a ``Parameters`` section naming every parameter of
its signature (self and cls aside; ``*args``/``**kwargs`` may be named as such), and no name
that is not one; a ``Returns`` (a generator: ``Yields``) section where it returns a value; a
``Raises`` section where its own body raises; and the unit of every documented name that
carries one in its suffix (``speed_mps`` -> ``[m/s]``). The list is walked by import, so an
object added to ``__all__`` or to one of the modules is checked the moment it exists.
"""

from __future__ import annotations

import ast
import enum
import importlib
import inspect
import re
import sys
import textwrap

import pytest

import workbench

# Objects of the API whose docstrings are known to be incomplete (qualified name -> why), each test
# marked as a strict xfail: once an object's docstrings are complete its test XPASSes and fails, so
# the entry must go. Empty: every object of the API is documented (Battery, Engine and Motor, the
# last entries, were documented after the compiled-physics and RC-battery parts of issue 21 merged).
KNOWN_GAPS: dict[str, str] = {}

#: modules whose every public function and class (defined there) is API
WHOLE_MODULES = ("workbench.contracts", "workbench.solvers.registry", "workbench.control.registry",
                 "workbench.solvers.values", "workbench.control.simulator")
#: single objects of other modules ("module:name")
SINGLE_OBJECTS = ("workbench.solvers.base:Solver", "workbench.solvers.base:Problem", "workbench.solvers.base:Trajectory",
                  "workbench.solvers.base:end_window",
                  "workbench.solvers.base:final_values", "workbench.control.strategies:Strategy",
                  "workbench.studies.design:sweep")

#: name suffixes that carry a unit, and the spellings of that unit a description may use
UNIT_SUFFIXES = {
    "_eur_per_kg": ("[EUR/kg]",),
    "_eur_per_kwh": ("[EUR/kWh]",),
    "_eur_per_100km": ("[EUR/100 km]",),
    "_g_per_kwh": ("[g/kWh]", "[g CO2/kWh]"),
    "_mps2": ("[m/s^2]", "[m/s2]", "[m s^-2]"),
    "_mps": ("[m/s]",),
    "_kmh": ("[km/h]",),
    "_radps": ("[rad/s]",),
    "_rpm": ("[rpm]", "[1/min]"),
    "_nm": ("[N m]",),
    "_kw": ("[kW]",),
    "_n": ("[N]",),
    "_w": ("[W]",),
    "_a": ("[A]",),
    "_v": ("[V]",),
    "_ohm": ("[Ohm]",),
    "_as": ("[A s]",),
    "_j": ("[J]",),
    "_kg": ("[kg]",),
    "_kg_m2": ("[kg m^2]",),
    "_kg_per_m3": ("[kg/m^3]",),
    "_g_per_mj": ("[g/MJ]",),
    "_m2": ("[m^2]",),
    "_g_per_km": ("[g/km]",),
    "_g_per_s": ("[g/s]",),
    "_g_per_soc": ("[g]", "[g/SoC]", "[g per unit of SoC]"),
    "_g": ("[g]",),
    "_m_per_m": ("[m/m]", "[-]"),
    "_min": ("[min]",),
    "_per_s": ("[1/s]",),
    "_s": ("[s]",),
    "_m": ("[m]",),
}

#: names whose suffix is not a unit
NOT_UNITS = {"soc_min"}

SECTION_RE = re.compile(r"^([A-Z][A-Za-z ]+)\n-{3,}\s*$", re.M)


def _qualname(obj) -> str:
    return f"{obj.__module__}.{obj.__qualname__}"


def api_objects() -> list:
    """Every top-level object of the API, once (functions and classes; data such as METHODS aside)."""
    found, seen = [], set()

    def add(obj):
        if (inspect.isclass(obj) or inspect.isfunction(obj)) and _qualname(obj) not in seen:
            seen.add(_qualname(obj))
            found.append(obj)

    for name in workbench.__all__:
        add(getattr(workbench, name))
    for module_name in WHOLE_MODULES:
        module = importlib.import_module(module_name)
        for name, obj in vars(module).items():
            if not name.startswith("_") and getattr(obj, "__module__", None) == module_name:
                add(obj)
    for target in SINGLE_OBJECTS:
        module_name, _, name = target.partition(":")
        add(getattr(importlib.import_module(module_name), name))
    return found


def sections(doc: str) -> dict[str, str]:
    """The numpy-style sections of a docstring: header -> body (the summary under "")."""
    doc = inspect.cleandoc(doc or "")
    parts, last, header = {}, 0, ""
    for m in SECTION_RE.finditer(doc):
        parts[header] = doc[last:m.start()]
        header, last = m.group(1).strip(), m.end()
    parts[header] = doc[last:]
    return parts


def entries(body: str) -> dict[str, str]:
    """The names of a Parameters/Returns section (``a, b : float``: both) -> their type and description."""
    names, current = {}, []
    for line in body.splitlines():
        if line and not line[0].isspace():
            head = line.split(" : ")[0] if " : " in line else line
            current = [n.strip().lstrip("*") for n in head.split(",") if n.strip()]
            for n in current:
                names[n] = line
        elif current:
            for n in current:
                names[n] += "\n" + line
    return names


def _body_nodes(func):
    """The AST nodes of a function's own body (nested functions and classes aside)."""
    try:
        source = textwrap.dedent(inspect.getsource(func))
    except (OSError, TypeError):
        return []
    tree = ast.parse(source).body[0]
    nodes, todo = [], list(ast.iter_child_nodes(tree))
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            continue
        nodes.append(node)
        todo.extend(ast.iter_child_nodes(node))
    return nodes


def _raises(func) -> bool:
    return any(isinstance(n, ast.Raise) and n.exc is not None for n in _body_nodes(func))


def _returns_value(func) -> bool:
    nodes = _body_nodes(func)
    return any(isinstance(n, ast.Return) and n.value is not None for n in nodes)


def _yields(func) -> bool:
    return any(isinstance(n, (ast.Yield, ast.YieldFrom)) for n in _body_nodes(func))


def _unit_problems(label: str, names: dict[str, str]) -> list[str]:
    problems = []
    for name, text in names.items():
        if name.lower() in NOT_UNITS:
            continue
        for suffix, units in UNIT_SUFFIXES.items():
            if name.lower().endswith(suffix):
                if not any(u in text for u in units):
                    problems.append(f"{label}: '{name}' carries a unit in its name but its entry does not say it "
                                    f"({' or '.join(units)})")
                break
    return problems


def problems_of_callable(label: str, func, doc: str | None, signature_of=None, needs_returns: bool = True) -> list[str]:
    """What the docstring ``doc`` of ``func`` lacks (empty: nothing)."""
    if not doc or not inspect.cleandoc(doc).strip():
        return [f"{label}: no docstring"]
    parts = sections(doc)
    problems = []
    summary = parts.get("", "").strip()
    if not summary:
        problems.append(f"{label}: no summary line")
    try:
        signature = inspect.signature(signature_of or func)
    except (TypeError, ValueError):
        signature = None
    wanted = [] if signature is None else [p.name for p in signature.parameters.values()]
    if wanted and signature_of is None and "." in func.__qualname__ and wanted[0] in ("self", "cls"):
        wanted = wanted[1:]  # a method's own instance or class
    if wanted:
        if "Parameters" not in parts:
            problems.append(f"{label}: no Parameters section (parameters {', '.join(wanted)})")
        else:
            documented = entries(parts["Parameters"])
            missing = [p for p in wanted if p not in documented]
            extra = [p for p in documented if p not in wanted]
            if missing:
                problems.append(f"{label}: parameters not documented: {', '.join(missing)}")
            if extra:
                problems.append(f"{label}: Parameters names what is no parameter: {', '.join(extra)}")
            problems += _unit_problems(label, documented)
    if func is not None and needs_returns:
        if _yields(func):
            if "Yields" not in parts:
                problems.append(f"{label}: a generator without a Yields section")
        elif _returns_value(func) and "Returns" not in parts:
            problems.append(f"{label}: returns a value but has no Returns section")
        elif not _returns_value(func) and "Returns" not in parts and _raises(func):
            # an abstract method (raise NotImplementedError) states what its implementations return
            annotation = signature.return_annotation if signature is not None else inspect.Signature.empty
            if annotation not in (inspect.Signature.empty, None, "None"):
                problems.append(f"{label}: declared to return {annotation} but has no Returns section")
        if "Returns" in parts:
            problems += _unit_problems(label, entries(parts["Returns"]))
    if func is not None and _raises(func) and "Raises" not in parts:
        problems.append(f"{label}: raises but has no Raises section")
    return problems


def _own_members(cls):
    """The public methods and properties of ``cls`` and of its workbench base classes."""
    members = {}
    for klass in reversed(cls.__mro__):
        if not klass.__module__.startswith("workbench"):
            continue
        for name, value in vars(klass).items():
            if name.startswith("_"):
                continue
            if isinstance(value, (staticmethod, classmethod)):
                value = value.__func__
            if isinstance(value, property) or inspect.isfunction(value):
                members[name] = (klass, value)
    return members


def problems_of_class(cls) -> list[str]:
    label = _qualname(cls)
    problems = []
    init = vars(cls).get("__init__")
    if inspect.isfunction(init):
        body = init
    else:
        body = None
    if issubclass(cls, enum.Enum):
        doc = cls.__doc__
        problems += [] if doc and doc.strip() else [f"{label}: no docstring"]
    else:
        problems += problems_of_callable(label, body, cls.__doc__, signature_of=cls, needs_returns=False)
        post_init = vars(cls).get("__post_init__")
        if post_init is not None and _raises(post_init) and "Raises" not in sections(cls.__doc__ or ""):
            problems.append(f"{label}: its __post_init__ raises but the class has no Raises section")
    for name, (klass, member) in sorted(_own_members(cls).items()):
        where = f"{label}.{name}" if klass is cls else f"{label}.{name} (from {klass.__qualname__})"
        if isinstance(member, property):
            doc = member.__doc__
            if not doc or not doc.strip():
                problems.append(f"{where}: a property without a docstring")
                continue
            problems += _unit_problems(where, {name: doc})
            if member.fget is not None and _raises(member.fget) and "Raises" not in sections(doc):
                problems.append(f"{where}: raises but has no Raises section")
        else:
            problems += problems_of_callable(where, member, member.__doc__)
    return problems


def problems_of(obj) -> list[str]:
    if inspect.isclass(obj):
        return problems_of_class(obj)
    return problems_of_callable(_qualname(obj), obj, obj.__doc__)


def _params():
    params = []
    for obj in api_objects():
        name = _qualname(obj)
        marks = [pytest.mark.xfail(reason=KNOWN_GAPS[name], strict=True)] if name in KNOWN_GAPS else []
        params.append(pytest.param(obj, id=name, marks=marks))
    return params


@pytest.mark.skipif(sys.flags.optimize >= 2, reason="python -OO strips the docstrings")
@pytest.mark.parametrize("obj", _params())
def test_every_public_object_has_a_numpy_style_docstring_with_units(obj):
    problems = problems_of(obj)
    assert not problems, f"{len(problems)} docstring problem(s):\n  " + "\n  ".join(problems)


def test_the_api_list_holds_the_package_the_contracts_the_registries_and_the_extension_points():
    names = {_qualname(o) for o in api_objects()}
    for expected in ("workbench.solvers.optimize.optimize", "workbench.models.vehicle.Vehicle",
                     "workbench.contracts.check_solver", "workbench.contracts.check_strategy",
                     "workbench.solvers.registry.Registry", "workbench.control.registry.strategy",
                     "workbench.solvers.base.Solver", "workbench.solvers.base.end_window",
                     "workbench.control.simulator.Strategy", "workbench.control.simulator.simulate",
                     "workbench.studies.design.sweep", "workbench.models.components.Battery"):
        assert expected in names
    assert len(names) > 40
    assert set(KNOWN_GAPS) <= names  # a known gap names an object of the list


def test_the_checker_finds_an_undocumented_parameter_a_missing_unit_and_a_missing_raises_section():
    def speed(distance_m, time_s):
        """The mean speed.

        Parameters
        ----------
        distance_m : float
            The distance driven.

        Returns
        -------
        float
        """
        if time_s <= 0:
            raise ValueError("no time")
        return distance_m / time_s

    problems = problems_of_callable("speed", speed, speed.__doc__)
    assert any("parameters not documented: time_s" in p for p in problems)
    assert any("'distance_m' carries a unit" in p for p in problems)
    assert any("raises but has no Raises section" in p for p in problems)

    def fine(distance_m, time_s):
        """The mean speed.

        Parameters
        ----------
        distance_m : float
            The distance driven [m].
        time_s : float
            The time it took [s].

        Returns
        -------
        speed_mps : float
            The mean speed [m/s].

        Raises
        ------
        ValueError
            A time that is not positive.
        """
        if time_s <= 0:
            raise ValueError("no time")
        return distance_m / time_s

    assert problems_of_callable("fine", fine, fine.__doc__) == []
