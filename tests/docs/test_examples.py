"""Every example of the README and the tutorials runs, against a real server where it needs one,
and prints what the page shows (``examples.py`` says how a page is read)."""

from pathlib import Path

import pytest

from .examples import run_page

ROOT = Path(__file__).resolve().parents[2]
PAGES = [
    "README.md",
    *sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs" / "tutorials").glob("*.md")),
]


@pytest.mark.parametrize("page", PAGES)
def test_the_examples_run_and_print_what_the_page_shows(page, tmp_path):
    assert run_page(ROOT / page, tmp_path) > 0
