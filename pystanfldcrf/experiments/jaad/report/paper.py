"""The paper's published JAAD figures, shown as "(paper)" rows beside ours (never tuned to)."""

from __future__ import annotations

#: the paper's published JAAD window accuracies (%), by system and window group
#: (../shared/docs/paper-results.md; "overall" only where its text gives a figure)
_W = ("2-0", "1.5-0", "1-0", "0.5-0", "0-(-0.5)", "0-(-1)")
#: per system: the stand & start accuracies over :data:`_W`, then the cross & stop ones
_GROUPS = """
FLDCRF-mtn+veh  56.02 57.98 61.02 68.18 77.17 82.50  90.47 91.39 91.83 93.08 93.68 95.29
FLDCRF-mtn+spa  45.84 48.17 50.11 54.32 72.53 78.52  74.85 75.57 77.21 78.85 78.63 79.62
FLDCRF-mtn      46.15 47.84 50.45 55.23 70.91 78.18  75.93 76.31 77.88 80.19 78.29 80.67
LSTM-mtn+veh    51.82 53.15 56.48 60.91 71.92 77.95  86.73 87.94 90.10 93.08 95.90 95.38
LSTM-mtn+spa    35.24 36.84 38.07 40.91 56.16 66.82  73.53 75.77 77.12 80.38 82.39 85.87
LSTM-mtn        33.59 34.46 37.05 42.05 54.55 66.36  75.87 76.79 77.40 78.46 83.93 87.50
"""
#: the overall accuracies the paper's text gives
_OVERALL = {"FLDCRF-mtn+veh": {"1-0": 78.0, "0.5-0": 82.0},
            "LSTM-mtn+veh": {"1-0": 75.0, "0.5-0": 78.0}}
PAPER_NUMBERS: dict[str, dict[str, dict[str, float]]] = {}
for _system, *_values in (line.split() for line in _GROUPS.strip().splitlines()):
    _v = [float(v) for v in _values]
    PAPER_NUMBERS[_system] = {"stand_start": dict(zip(_W, _v[:6], strict=True)),
                              "cross_stop": dict(zip(_W, _v[6:], strict=True)),
                              **({"overall": _OVERALL[_system]} if _system in _OVERALL else {})}


def paper_row(name: str, group: str) -> dict | None:
    """The paper's window accuracies of system ``name`` in window group ``group``, if any."""
    return (PAPER_NUMBERS.get(name) or {}).get(group)


__all__ = ["PAPER_NUMBERS", "paper_row"]
