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


def test_license_and_citation():
    """The licence the package declares is the LICENSE file's, and CITATION.cff cites the project
    and, as a reference, the paper it implements (Liu & Ge)."""
    import yaml

    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License") and "Copyright (c) 2026 The HMRC authors" in text
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")  # (tomllib is Python >= 3.11)
    assert re.search(r'^license = "MIT"$', pyproject, flags=re.M)  # an SPDX expression
    assert re.search(r'^license-files = \["LICENSE"\]$', pyproject, flags=re.M)
    version = re.search(r'^version = "([^"]+)"$', pyproject, flags=re.M).group(1)
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert cff["cff-version"] == "1.2.0" and cff["license"] == "MIT" and cff["version"] == version
    (paper,) = cff["references"]
    assert paper["title"].startswith("Optimized Control for Human-Multi-Robot Collaboration")
    assert [a["family-names"] for a in paper["authors"]] == ["Liu", "Ge"]
