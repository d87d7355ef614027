"""The dependency ranges: every one has a lower bound, the CI's constraints file of the lowest
versions is what the pyproject claims, and an upper bound is there only with its reason."""

import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import lowest_constraints  # noqa: E402


def test_every_dependency_has_a_lower_bound_and_the_lowest_leg_installs_those():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = lowest_constraints.requirements(project)
    assert len(reqs) >= 15
    names = [lowest_constraints.lower_bound(r)[0] for r in reqs]  # raises without a bound
    assert len(set(names)) == len(names)
    kept = (ROOT / ".ci" / "constraints-lowest.txt").read_text()
    assert kept == lowest_constraints.constraints(), "run python tools/lowest_constraints.py"
    assert "-c .ci/constraints-lowest.txt" in (ROOT / ".ci" / "run").read_text()


def test_an_upper_bound_only_with_its_reason_beside_it():
    lines = (ROOT / "pyproject.toml").read_text().splitlines()
    for i, line in enumerate(lines):
        if re.search(r'"[A-Za-z0-9_.-]+[^"]*<[^"]*"', line):
            context = " ".join(lines[max(0, i - 3) : i + 1])
            assert "#" in context, f"pyproject.toml line {i + 1}: an upper bound without a reason: {line}"
