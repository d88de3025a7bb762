"""pystanfldcrf.experiments.reporting: the report writers' numbers, tables and pages."""

from __future__ import annotations

import math

import pytest

from pystanfldcrf.experiments.reporting import fmt, publish, table, table_head, table_row


@pytest.mark.parametrize("value, kwargs, text", [
    (1.25, {}, "1.2"), (1.26, {"digits": 2}, "1.26"), (3, {"digits": 0}, "3"),
    (None, {}, "-"), (math.nan, {"missing": "n/a"}, "n/a"), (math.inf, {}, "-"),
    (-0.01, {}, "-0.0"), (-0.01, {"negative_zero": False}, "0.0"),
    (12.5, {"unit": " %"}, "12.5 %"),
])
def test_fmt(value, kwargs, text):
    assert fmt(value, **kwargs) == text


def test_tables():
    assert table_head(["a", "b c"]) == ["| a | b c |", "|---|---|"]
    assert table_row([1, "x", None]) == "| 1 | x | None |"
    assert table(["k", "v"], [("a", 1), ("b", 2)]) == [
        "| k | v |", "|---|---|", "| a | 1 |", "| b | 2 |"]


def test_publish_writes_the_whole_page_atomically(tmp_path):
    out = tmp_path / "sub" / "page.md"
    assert publish(out, ["# T", "", "x"]) == out
    assert out.read_text() == "# T\n\nx"
    publish(out, "new")
    assert out.read_text() == "new"
    assert [p.name for p in out.parent.iterdir()] == ["page.md"]  # no temporary left
