"""The lowest versions pyproject.toml claims, as a pip constraints file.

    python tools/lowest_constraints.py [--check | --installed]

Every dependency of the base install and of the extras the tests install (``test`` and those it
names: ``plot`` is added as the README's first command installs it) is written as
``name==LOWER``, its range's lower bound: installing with ``pip install -c FILE`` then takes the
lowest release of each direct dependency that the pyproject allows (what pip picks for the
packages they depend on in turn is theirs).  The file is kept in the repository,
``.ci/constraints-lowest.txt``; ``--check`` exits 1 if it is not what the pyproject says now;
``--installed`` prints each dependency's installed version beside its range (CI's log shows
what each leg ran).  Every dependency must have a lower bound (a test holds it).
"""

from __future__ import annotations

import argparse
import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / ".ci" / "constraints-lowest.txt"
EXTRAS = ("plot", "test")
REQUIREMENT = re.compile(r"^([A-Za-z0-9_.-]+)(\[[^\]]*\])?\s*(.*)$")


def requirements(project: dict, extras=EXTRAS) -> list[str]:
    """The requirement strings of the base install and of ``extras``, self-references
    (``lfa-sim[sweep]``) followed, in their order, each once."""
    name = project["name"]
    out: list[str] = list(project.get("dependencies", []))
    todo, seen = list(extras), set()
    while todo:
        extra = todo.pop(0)
        if extra in seen:
            continue
        seen.add(extra)
        for req in project.get("optional-dependencies", {})[extra]:
            m = REQUIREMENT.match(req)
            if m and m.group(1) == name:
                todo += [e.strip() for e in m.group(2)[1:-1].split(",")]
            elif req not in out:
                out.append(req)
    return out


def lower_bound(req: str) -> tuple[str, str]:
    """``(name, lowest version)`` of a requirement; ValueError if it has no ``>=`` bound."""
    m = REQUIREMENT.match(req)
    spec = m.group(3) if m else ""
    low = re.search(r">=\s*([0-9][0-9A-Za-z.]*)", spec)
    if not m or not low:
        raise ValueError(f"{req!r}: every dependency needs a lower bound (>=)")
    return m.group(1).lower(), low.group(1)


def constraints(pyproject: Path = ROOT / "pyproject.toml") -> str:
    project = tomllib.loads(pyproject.read_text())["project"]
    lines = [f"{n}=={v}" for n, v in (lower_bound(r) for r in requirements(project))]
    head = "# the lowest versions pyproject.toml claims: made by tools/lowest_constraints.py, do not edit\n"
    return head + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="exit 1 if the kept file is out of date")
    p.add_argument("--installed", action="store_true", help="print the installed version of each")
    a = p.parse_args(argv)
    if a.installed:
        from importlib.metadata import PackageNotFoundError, version

        project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
        for req in requirements(project):
            name = lower_bound(req)[0]
            try:
                got = version(name)
            except PackageNotFoundError:
                got = "not installed"
            print(f"{name:16} {got:14} ({req})")
        return 0
    text = constraints()
    if a.check:
        if not OUT.exists() or OUT.read_text() != text:
            where = OUT.relative_to(ROOT)
            print(f"{where} is out of date: run python tools/lowest_constraints.py", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(ROOT)} ({text.count(chr(10)) - 1} packages)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
