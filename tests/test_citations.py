"""The product stands alone: no file cites a note outside it, and what it cites inside exists
(a docs page, a section of docs/paper.md, a test file)."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: notes kept outside the product (the team's reading notes, the seed paper's text)
OUTSIDE = re.compile(r"PAPER_NOTES|SAFETY_NOTES|/work/shared|shared/seed|\.\./shared/[A-Za-z_]+\.md|"
                     r"shared/dpomdp/README")
#: files whose owner is changing them now, each with the citation still to move
PENDING: set[str] = set()
SECTION = re.compile(r"docs/paper\.md §(\d+)")


def _product_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout
        names = out.split()
    except (OSError, subprocess.CalledProcessError):       # not a checkout: every file below
        names = [str(p.relative_to(REPO)) for p in REPO.rglob("*") if p.is_file() and ".git" not in p.parts]
    keep = (".py", ".md", ".toml", ".txt", ".cfg", "")
    return [REPO / n for n in names if Path(n).suffix in keep and (REPO / n).is_file()]


@pytest.fixture(scope="module")
def texts() -> dict[str, str]:
    out = {}
    for p in _product_files():
        try:
            out[str(p.relative_to(REPO))] = p.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
    return out


def test_no_file_cites_a_note_outside_the_product(texts):
    me = str(Path(__file__).relative_to(REPO))
    bad = [f"{name}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)}"
           for name, text in texts.items() if name != me and name not in PENDING
           for m in OUTSIDE.finditer(text)]
    assert bad == [], "cite docs/paper.md or docs/safety.md instead:\n" + "\n".join(bad)
    assert len(texts) > 100


def test_what_the_product_cites_inside_exists(texts):
    paper = (REPO / "docs" / "paper.md").read_text(encoding="utf-8")
    sections = set(re.findall(r"^## (\d+)\. ", paper, flags=re.M))
    assert {"1", "2", "3", "4"} <= sections
    missing = []
    for name, text in texts.items():
        for m in SECTION.finditer(text):
            if m.group(1) not in sections:
                missing.append(f"{name}: docs/paper.md §{m.group(1)}")
        for m in re.finditer(r"\bdocs/([a-z_]+\.md)", text):
            if not (REPO / "docs" / m.group(1)).is_file():
                missing.append(f"{name}: docs/{m.group(1)}")
        for m in re.finditer(r"\btests/(test_[a-z_0-9]+\.py)", text):
            if not (REPO / "tests" / m.group(1)).is_file():
                missing.append(f"{name}: tests/{m.group(1)}")
    assert missing == [], "\n".join(missing)
