"""Report figures are written through hidden ``.NAME.*.tmp`` files, the names that
``--resume`` removes when a killed run left them behind."""

from __future__ import annotations

import tempfile

import matplotlib.pyplot as plt
import pytest

from pystanfldcrf.evaluation import plots
from pystanfldcrf.evaluation.records import remove_stale_temporaries


@pytest.fixture
def made_temporaries(monkeypatch):
    names = []
    real = tempfile.mkstemp

    def recording(*args, **kwargs):
        fd, name = real(*args, **kwargs)
        names.append(name)
        return fd, name

    monkeypatch.setattr(tempfile, "mkstemp", recording)
    return names


def test_figure_temporaries_are_the_ones_resume_removes(tmp_path, made_temporaries, monkeypatch):
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    out = plots._save(fig, tmp_path / "curve.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"   # still a PNG despite the .tmp name
    assert made_temporaries and all(n.endswith(".tmp") for n in made_temporaries)

    # a run killed inside savefig leaves its temporary; resume finds and removes it
    def killed(self, fname, **kwargs):
        open(fname, "wb").write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(plt.Figure, "savefig", killed)
    monkeypatch.setattr(plots.os, "unlink", lambda p: None)   # as if the process died
    fig, _ = plt.subplots()
    with pytest.raises(KeyboardInterrupt):
        plots._save(fig, tmp_path / "other.png")
    monkeypatch.undo()
    left = [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert left and remove_stale_temporaries(tmp_path) == left
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]

