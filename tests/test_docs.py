"""Every ``docs/<page>.md ("<section>")`` cited in the code names a page and a section that exist."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CITATION = re.compile(r'docs/([\w-]+\.md) \("([^"]+)"\)')


def citations() -> list[tuple[str, str, str]]:
    found = []
    for package in ("hmrc_env", "agents", "train", "benchmarks"):
        for path in sorted((ROOT / package).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            found += [(str(path.relative_to(ROOT)), page, title) for page, title in CITATION.findall(text)]
    return found


def test_the_code_cites_the_design_notes():
    pages = {page for _, page, _ in citations()}
    assert {"design.md", "adp.md"} <= pages


@pytest.mark.parametrize(("source", "page", "title"), citations())
def test_cited_section_exists(source, page, title):
    doc = ROOT / "docs" / page
    assert doc.is_file(), f"{source} cites docs/{page}, which does not exist"
    headings = {m.strip() for m in re.findall(r"^#{1,6} (.+)$", doc.read_text(encoding="utf-8"), flags=re.M)}
    assert title in headings, f'{source} cites docs/{page} ("{title}"); its sections are {sorted(headings)}'
