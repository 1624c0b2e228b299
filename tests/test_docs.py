"""The repository is self-contained: every document, section, design decision, test and script
that the code and the docs cite exists in it, and nothing points outside it."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tracked() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    return [ROOT / f for f in out.split() if f.endswith((".py", ".md", ".toml", ".txt")) or f.startswith(".ci/")]


FILES = [p for p in _tracked() if p.is_file()]
TEXT = {p: p.read_text() for p in FILES}


def _headings(doc: str) -> str:
    return "\n".join(line for line in (ROOT / "docs" / doc).read_text().splitlines() if line.startswith("#"))


def _where(p: Path, m: re.Match) -> str:
    return f"{p.relative_to(ROOT)}:{TEXT[p].count(chr(10), 0, m.start()) + 1}"


def test_cited_documents_exist():
    bad = []
    for p, s in TEXT.items():
        for m in re.finditer(r"\bdocs/([A-Za-z0-9_-]+\.md)", s):
            if not (ROOT / "docs" / m.group(1)).is_file():
                bad.append(f"{_where(p, m)}: docs/{m.group(1)}")
        if p.parent.name == "docs":
            for m in re.finditer(r"\]\(([A-Za-z0-9_-]+\.md)(#[^)]*)?\)", s):
                if not (p.parent / m.group(1)).is_file():
                    bad.append(f"{_where(p, m)}: link {m.group(1)}")
    assert not bad, "\n".join(bad)


def test_cited_physics_sections_exist():
    headings = _headings("physics.md")
    bad = []
    for p, s in TEXT.items():
        # "docs/physics.md §2.4", "physics.md §3.3–3.4", "[physics.md §2.4, §3.1](physics.md)"
        for m in re.finditer(r"physics\.md\)?((?:[ ,;and]*§\d+(?:\.\d+)?(?:\s*[-–]\s*(?:§)?\d+(?:\.\d+)?)?)+)", s):
            for sec in re.findall(r"(?:§|[-–]\s*)(\d+(?:\.\d+)?)", m.group(1)):
                if not re.search(rf"^#+ §{re.escape(sec)}\b", headings, re.M):
                    bad.append(f"{_where(p, m)}: physics.md §{sec}")
    assert not bad, "\n".join(bad)


def test_cited_decisions_exist():
    headings = _headings("decisions.md")
    bad = []
    for p, s in TEXT.items():
        for m in re.finditer(r"decisions\.md\)?,? (D\d+)", s):
            if not re.search(rf"^### {m.group(1)}\.", headings, re.M):
                bad.append(f"{_where(p, m)}: decisions.md {m.group(1)}")
        for m in re.finditer(r"decisions\.md \(", s):
            bad.append(f"{_where(p, m)}: cite a decision by its number (decisions.md Dn)")
    assert not bad, "\n".join(bad)


def test_cited_tests_and_scripts_exist():
    bad = []
    for p, s in TEXT.items():
        for m in re.finditer(r"\b((?:tests|benchmarks)/[A-Za-z0-9_]+\.(?:py|md))(?:::([A-Za-z0-9_]+))?", s):
            f = ROOT / m.group(1)
            if not f.is_file():
                bad.append(f"{_where(p, m)}: {m.group(1)}")
            elif m.group(2) and not re.search(
                rf"^\s*(?:async )?def {m.group(2)}\b|^class {m.group(2)}\b", f.read_text(), re.M
            ):
                bad.append(f"{_where(p, m)}: {m.group(1)}::{m.group(2)}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize(
    "pattern, what",
    [
        (
            r"PHYSICS\.md|SCENARIOS\.md|ARCHITECTURE\.md|shared/(?:design|reference)",
            "a document outside the repository",
        ),
        (r"(?i)\bsession\b", "the word 'session'"),
        (r"(?i)\bissues? #?\d+\b", "a tracker issue number"),
    ],
)
def test_nothing_points_outside_the_repository(pattern, what):
    here = Path(__file__).resolve()
    bad = [f"{_where(p, m)}: {m.group(0)}" for p, s in TEXT.items() if p != here for m in re.finditer(pattern, s)]
    assert not bad, f"{what}:\n" + "\n".join(bad)
