"""Where the shipped data lives: ``cycles/`` and ``maps/`` at the top of the repository."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(os.environ.get("WORKBENCH_ROOT", Path(__file__).resolve().parent.parent))
CYCLES_DIR = ROOT / "cycles"
MAPS_DIR = ROOT / "maps"
