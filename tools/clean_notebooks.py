"""Strip outputs, execution counts and run metadata from the notebooks in notebooks/.

The .ipynb files are the source: edit them in JupyterLab, then run
``python tools/clean_notebooks.py`` (or ``make notebooks``) before committing. With ``--check`` it
changes nothing and exits 1 if a notebook is not clean (the test suite runs that).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
KEEP_CELL_METADATA = ("tags",)


def clean(nb: dict) -> dict:
    for cell in nb.get("cells", []):
        cell["metadata"] = {k: v for k, v in cell.get("metadata", {}).items() if k in KEEP_CELL_METADATA}
        if cell.get("cell_type") == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
    meta = nb.get("metadata", {})
    nb["metadata"] = {k: meta[k] for k in ("kernelspec", "language_info") if k in meta}
    nb["metadata"].get("language_info", {}).pop("version", None)
    return nb


def text(nb: dict) -> str:
    return json.dumps(nb, indent=1, ensure_ascii=False) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--check", action="store_true", help="only report notebooks that are not clean")
    a = p.parse_args(argv)
    dirty = []
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        before = path.read_text(encoding="utf-8")
        after = text(clean(json.loads(before)))
        if after != before:
            dirty.append(path.name)
            if not a.check:
                path.write_text(after, encoding="utf-8")
    if a.check and dirty:
        print(f"not clean (run python tools/clean_notebooks.py): {', '.join(dirty)}", file=sys.stderr)
        return 1
    if not a.check:
        print(f"cleaned {len(dirty)} notebook(s)" if dirty else "all notebooks clean")
    return 0


if __name__ == "__main__":
    sys.exit(main())
