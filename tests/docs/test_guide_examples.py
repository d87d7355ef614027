"""Every example of the how-to guides runs, against a real server, and prints what the page
shows (a file of its own, so that the two test workers share the pages)."""

from pathlib import Path

import pytest

from .examples import run_page

ROOT = Path(__file__).resolve().parents[2]
PAGES = sorted(
    p.relative_to(ROOT).as_posix()
    for p in (ROOT / "docs" / "how-to").glob("*.md")
    if "```console" in p.read_text()
)


@pytest.mark.parametrize("page", PAGES)
def test_the_examples_run_and_print_what_the_page_shows(page, tmp_path):
    assert run_page(ROOT / page, tmp_path) > 0
