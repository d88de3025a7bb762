"""The README's results table is what its generator makes from the committed results.json
files, the README stays short, and every relative link in README, docs/ and reports/
resolves inside the repository."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pystanfldcrf.cli import readme

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _markdown_files() -> list[Path]:
    files = [ROOT / "README.md"]
    for folder in ("docs", "reports"):
        files += sorted((ROOT / folder).rglob("*.md"))
    return files


def _links(text: str) -> list[str]:
    text = re.sub(r"```.*?```", "", text, flags=re.S)   # code blocks
    text = re.sub(r"`[^`\n]*`", "", text)                # inline code
    return LINK.findall(text)


def test_results_table_matches_results_files():
    text = (ROOT / "README.md").read_text()
    assert readme.BEGIN in text and readme.END in text
    assert readme.render(text, ROOT) == text, (
        "README.md's results table is stale: run `python -m pystanfldcrf.cli.readme`")


def test_results_table_reads_the_numbers_it_shows(tmp_path):
    # a changed results.json changes the table: the figures are read, not typed
    import json
    import shutil

    for rel in ("reports/jaad/results.json", "reports/benchmark/results.json"):
        (tmp_path / rel).parent.mkdir(parents=True)
        shutil.copy(ROOT / rel, tmp_path / rel)
    doc = json.loads((tmp_path / "reports/jaad/results.json").read_text())
    doc["systems"]["FLDCRF-mtn+veh"]["windows"]["overall"]["1-0"] = 77.0
    (tmp_path / "reports/jaad/results.json").write_text(json.dumps(doc))
    block = "\n".join(readme.results_block(tmp_path))
    assert "| 78 % | 77.0 % (-1.0) |" in block
    assert "not run" not in block.split("Simulated")[0]


def test_readme_is_short():
    assert len((ROOT / "README.md").read_text()) <= 10_000


@pytest.mark.parametrize("path", _markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(path):
    broken = []
    for target in _links(path.read_text()):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue   # a URL or an anchor on the same page
        rel = target.split("#", 1)[0]
        resolved = (path.parent / rel).resolve()
        if not resolved.exists():
            broken.append(target)
        elif ROOT not in resolved.parents and resolved != ROOT:
            broken.append(f"{target} (outside the repository)")
    assert not broken, f"{path.relative_to(ROOT)}: {broken}"


def test_jaad_report_folder_holds_only_the_report_and_its_studies():
    top = ROOT / "reports" / "jaad"
    allowed_files = {"README.md", "NOTES.md", "results.json"}
    for p in top.iterdir():
        if p.is_dir():
            assert p.name in {"systems", "studies"}, p
        else:
            assert p.name in allowed_files or p.suffix == ".png", p
    assert len((top / "NOTES.md").read_text()) <= 12_000
    index = (top / "studies" / "README.md").read_text()
    pages = sorted(p.name for p in (top / "studies").glob("*.md") if p.name != "README.md")
    missing = [p for p in pages if f"]({p})" not in index]
    assert not missing, f"studies/README.md does not list {missing}"


def test_notes_carry_no_history_labels():
    text = (ROOT / "reports" / "jaad" / "NOTES.md").read_text().lower()
    ordinals = ("first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth")
    labels = [f"{o} {w}" for o in ordinals for w in ("selection", "design", "round")]
    assert not [lab for lab in labels if lab in text]


@pytest.mark.parametrize("report", ["jaad", "benchmark", "simulated", "demo"])
def test_every_report_opens_with_at_a_glance(report):
    lines = (ROOT / "reports" / report / "README.md").read_text().splitlines()
    headings = [i for i, line in enumerate(lines) if line.startswith("## ")]
    assert headings and lines[headings[0]] == "## At a glance", (
        f"reports/{report}/README.md: the first section is {lines[headings[0]]!r}")
    end = headings[1] if len(headings) > 1 else len(lines)
    glance = lines[headings[0]:end]
    assert len(glance) <= 40, f"reports/{report}: At a glance has {len(glance)} lines"
    assert any(line.startswith("![") for line in glance), "At a glance shows no figure"
    assert any(line.startswith("|") for line in glance), "At a glance has no table"


def test_no_report_cites_the_paper_outside_the_repository():
    # the paper's figures live in docs/paper-results.md; a clone must be able to check them
    pages = [ROOT / "README.md", *(ROOT / "docs").rglob("*.md"), *(ROOT / "reports").rglob("*.md")]
    bad = [str(p.relative_to(ROOT)) for p in pages if "shared/docs" in p.read_text()]
    assert not bad, f"pages citing ../shared/docs instead of docs/paper-results.md: {bad}"
