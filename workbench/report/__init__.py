"""Batch reports: the notebooks executed by papermill, as HTML that works offline, with an index.
Needs the report extra: ``pip install 'hev-workbench[report]'``."""

from .runner import (NOTEBOOK_DIR, NOTEBOOKS, RESULTS_PARAMETER, ParameterError, check_parameters, execute, expand_grid, headline,
                     record, run_report)

__all__ = ["NOTEBOOKS", "NOTEBOOK_DIR", "RESULTS_PARAMETER", "ParameterError", "check_parameters", "execute", "expand_grid",
           "headline", "record", "run_report"]
