"""The documentation names files that exist (issue 25: the README named cycles/README.md, which
did not exist)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ("cycles", "maps", "tools", "workbench", "tests", "notebooks", "benchmarks", "examples", "docs")


@pytest.mark.parametrize("doc", ["README.md", "cycles/README.md", "maps/README.md", "notebooks/README.md",
                                 "benchmarks/README.md"])
def test_every_file_of_the_project_a_document_names_exists(doc):
    path = ROOT / doc
    if not path.exists():
        pytest.skip(f"{doc} is not in this checkout")
    named = set(re.findall(r"`((?:%s)/[A-Za-z0-9_./-]+\.[A-Za-z0-9]+)`" % "|".join(FOLDERS), path.read_text(encoding="utf-8")))
    missing = sorted(n for n in named if not (ROOT / n).exists() and not (path.parent / n).exists())
    assert not missing, f"{doc} names {missing}, which do not exist"


def test_the_cycles_readme_lists_every_shipped_cycle_with_its_duration_and_distance():
    from workbench import DriveCycle

    text = (ROOT / "cycles" / "README.md").read_text(encoding="utf-8")
    for name in DriveCycle.names():
        c = DriveCycle.load(name)
        row = next((line for line in text.splitlines() if line.startswith(f"| `{name}.csv` |")), None)
        assert row is not None, f"cycles/README.md has no row for {name}"
        cells = [x.strip() for x in row.split("|")[1:-1]]
        assert int(cells[1]) == len(c.time_s) and float(cells[2]) == pytest.approx(c.duration_s)
        assert float(cells[3]) == pytest.approx(c.distance_m / 1000, abs=5e-4)
    for column in ("time_s", "speed_mps", "grade_m_per_m", "gear", "elevation_m"):  # every column cycle.py reads
        assert f"| `{column}` |" in text
