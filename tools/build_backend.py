"""The build backend: setuptools' own (``setuptools.build_meta``), wrapped so that building a
wheel or an editable install from the source tree leaves no ``build/`` or ``*.egg-info`` behind
(setuptools writes both into the tree and keeps them). Only folders that did not exist before
a hook ran are removed after it. pyproject.toml names it with ``backend-path = ["tools"]``."""

import functools
import shutil
from pathlib import Path

from setuptools import build_meta as _setuptools

_ROOT = Path(__file__).resolve().parent.parent
_HOOKS = ("build_wheel", "build_sdist", "build_editable", "get_requires_for_build_wheel", "get_requires_for_build_sdist",
          "get_requires_for_build_editable", "prepare_metadata_for_build_wheel", "prepare_metadata_for_build_editable")


def _leftovers():
    return {p for p in [_ROOT / "build", *_ROOT.glob("*.egg-info")] if p.exists()}


def _tidy(hook):
    @functools.wraps(hook)
    def run(*args, **kwargs):
        before = _leftovers()
        try:
            return hook(*args, **kwargs)
        finally:
            for p in _leftovers() - before:
                shutil.rmtree(p, ignore_errors=True)
    return run


for _name in _HOOKS:
    if hasattr(_setuptools, _name):
        globals()[_name] = _tidy(getattr(_setuptools, _name))
