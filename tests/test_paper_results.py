"""docs/paper-results.md (the published figures, in the repository) and the constants the
reports print as "(paper)" rows say the same numbers."""

from __future__ import annotations

import re
from pathlib import Path

from pystanfldcrf.experiments.crossing_benchmark.report import (
    PAPER_TRACKS,
    PUBLISHED_PCPA,
    PUBLISHED_TABLE2,
)
from pystanfldcrf.experiments.jaad.report.paper import PAPER_NUMBERS

PAGE = Path(__file__).resolve().parents[1] / "docs" / "paper-results.md"


def _section_rows(text: str, heading: str) -> list[list[str]]:
    """Cells of the table rows after the first line containing ``heading``, up to the
    next heading."""
    start = text.index(heading)
    rest = text[start:].split("\n", 1)[1]
    end = re.search(r"^#", rest, flags=re.M)
    block = rest[:end.start()] if end else rest
    return [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in block.splitlines()
            if line.startswith("|") and not line.startswith("|---")]


def _rows_after(text: str, marker: str) -> dict[str, list[float]]:
    """First table after ``marker``: system -> its numbers."""
    start = text.index(marker)
    rows = {}
    for line in text[start:].splitlines()[1:]:
        if line.startswith("| system") or line.startswith("|---"):
            continue
        if not line.startswith("|"):
            if rows:
                break
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        rows[cells[0]] = [float(c) for c in cells[1:]]
    return rows


def test_jaad_window_tables_match_report_constants():
    text = PAGE.read_text()
    groups = {"stand_start": "Standing & starting sequences:",
              "cross_stop": "Crossing & stopping sequences:"}
    seen = 0
    for group, marker in groups.items():
        rows = _rows_after(text, marker)
        assert len(rows) == 6
        for system, values in rows.items():
            name = system.replace("(", "").replace(")", "")  # FLDCRF-(mtn) -> FLDCRF-mtn
            expected = list(PAPER_NUMBERS[name][group].values())
            assert values == expected, (system, group)
            seen += 1
    assert seen == 12


def test_benchmark_tables_match_report_constants():
    text = PAGE.read_text()
    rows = _section_rows(text, "### Table 2")
    assert rows[0][0] == "model"
    body = rows[1:]
    assert len(body) == len(PUBLISHED_TABLE2)
    for cells, (model, variant, inputs, values) in zip(body, PUBLISHED_TABLE2, strict=True):
        assert cells[:3] == [model, variant, inputs]
        assert [float(c) for c in cells[3:8]] == list(values["beh"])
        assert [float(c) for c in cells[8:13]] == list(values["all"])
    pcpa = {r[0]: [float(c) for c in r[1:]] for r in _section_rows(text, "### Table 3")[1:]}
    assert pcpa == {"JAAD_beh": list(PUBLISHED_PCPA["beh"]),
                    "JAAD_all": list(PUBLISHED_PCPA["all"])}
    tracks = {r[0]: [int(c) for c in r[1:]] for r in _section_rows(text, "### Section 3")[1:]}
    assert tracks == {n: [PAPER_TRACKS[k][s] for s in ("train", "val", "test")]
                      for k, n in (("beh", "JAAD_beh"), ("all", "JAAD_all"))}
