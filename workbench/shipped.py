"""Where the shipped data lives: the vehicles and maps, the cycles and the report notebooks.

In the repository they are the top-level folders ``maps/``, ``cycles/`` and ``notebooks/``, where
users look for them. A wheel carries the same folders as package data under
``workbench/_shipped/`` (see ``[tool.setuptools.package-dir]`` in ``pyproject.toml``); they are
found with :mod:`importlib.resources`, so an installed package works from any directory.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

KINDS = ("maps", "cycles", "notebooks")


def folder(kind: str) -> Path:
    """The folder of shipped ``maps``, ``cycles`` or ``notebooks``."""
    if kind not in KINDS:
        raise ValueError(f"unknown kind of shipped data '{kind}'; there are {KINDS}")
    installed = Path(str(resources.files("workbench").joinpath("_shipped", kind)))
    if installed.is_dir():
        return installed
    return Path(__file__).resolve().parent.parent / kind  # a source checkout or an editable install


MAPS_DIR = folder("maps")
CYCLES_DIR = folder("cycles")
NOTEBOOK_DIR = folder("notebooks")
