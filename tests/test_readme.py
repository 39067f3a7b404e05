"""Every Python block of the README and of the reference pages (``docs/``) runs, as a user would
run it: in a fresh interpreter, from a temporary folder outside the checkout (the shipped
artefacts found through the enquery home)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
BLOCKS = [block for page in PAGES
          for block in re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)]


def test_the_readme_has_python_blocks() -> None:
    assert len(re.findall(r"```python\n", README.read_text())) >= 3 and len(BLOCKS) >= 5


def test_every_reference_page_is_linked_from_the_readme() -> None:
    text = README.read_text()
    assert all(f"(docs/{page.name})" in text for page in PAGES[1:])
    for page in PAGES:  # relative links from a page resolve
        for link in re.findall(r"\]\(((?:\.\./)?(?:cards|datasets|docs)/[^)#]+)\)", page.read_text()):
            assert (page.parent / link).exists(), (page.name, link)


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_python_block_runs_outside_the_checkout(index: int, tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, "-c", BLOCKS[index]], cwd=tmp_path,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, f"README block {index}:\n{BLOCKS[index]}\n{result.stderr}"


def _table_cells(text: str) -> list[str]:
    return [cell.strip() for line in text.splitlines() if line.startswith("|")
            for cell in line.strip().strip("|").split("|")]


def test_the_readme_is_a_front_page() -> None:
    """A front page, not a lab notebook: short, one figure per cell, and no history in its
    results (that goes to docs/results.md and the cards)."""
    text = README.read_text()
    assert len(text) <= 12_000, f"README.md is {len(text)} characters"
    cells = _table_cells(text)
    assert cells and max(len(c) for c in cells) <= 300, max(cells, key=len)
    history = re.compile(r"\b(20\d\d-\d\d-\d\d|issue \d+|session|today|so far|earlier)\b", re.I)
    stale = [c for c in cells if history.search(c)]
    assert not stale, stale
