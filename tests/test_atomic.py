"""pystanfldcrf.atomic: the new file appears whole or not at all; a failed writer leaves
the old file untouched and no temporary file behind."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys

import pytest

from pystanfldcrf import atomic
from pystanfldcrf.evaluation.records import remove_stale_temporaries


class Boom(Exception):
    pass


def _listing(folder):
    return sorted(p.name for p in folder.iterdir())


def test_write_text_replaces_whole_file_with_normal_permissions(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    assert atomic.write_text(target, "new text\n") == target
    assert target.read_text() == "new text\n"
    assert _listing(tmp_path) == ["out.txt"]
    assert stat.S_IMODE(target.stat().st_mode) == atomic.file_mode()


def test_write_bytes_and_json(tmp_path):
    atomic.write_bytes(tmp_path / "b.bin", b"\x00\x01\xff")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01\xff"
    atomic.write_json(tmp_path / "d.json", {"a": [1, 2.5], "b": None}, indent=1,
                      trailing_newline=True)
    text = (tmp_path / "d.json").read_text()
    assert text.endswith("}\n") and json.loads(text) == {"a": [1, 2.5], "b": None}
    assert _listing(tmp_path) == ["b.bin", "d.json"]


@pytest.mark.parametrize("variant", ["path", "open_text", "open_bytes"])
def test_writer_that_raises_leaves_old_file_and_no_temporary(tmp_path, variant):
    target = tmp_path / "model.json"
    target.write_text("previous contents")
    with pytest.raises(Boom):
        if variant == "path":
            with atomic.atomic_path(target) as tmp:
                assert tmp.parent == tmp_path and tmp.name.startswith(".model.json.")
                assert tmp.name.endswith(".tmp")
                tmp.write_text("half writ")
                raise Boom
        else:
            mode = "w" if variant == "open_text" else "wb"
            with atomic.atomic_open(target, mode) as fh:
                fh.write("half" if mode == "w" else b"half")
                fh.flush()
                raise Boom
    assert target.read_text() == "previous contents"
    assert _listing(tmp_path) == ["model.json"]


def test_unserialisable_json_writes_nothing(tmp_path):
    with pytest.raises(TypeError):
        atomic.write_json(tmp_path / "x.json", {"f": object()})
    assert _listing(tmp_path) == []


def test_new_file_absent_until_block_ends(tmp_path):
    target = tmp_path / "fig.png"
    with atomic.atomic_path(target, fsync=True) as tmp:
        tmp.write_bytes(b"png")
        assert not target.exists()
    assert target.read_bytes() == b"png"
    assert _listing(tmp_path) == ["fig.png"]


def test_make_parents_and_missing_folder_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        atomic.write_text(tmp_path / "no" / "such" / "f.txt", "x")
    atomic.write_text(tmp_path / "a" / "b" / "f.txt", "x", make_parents=True)
    assert (tmp_path / "a" / "b" / "f.txt").read_text() == "x"


def test_bad_mode_refused(tmp_path):
    with pytest.raises(ValueError, match="mode"):
        with atomic.atomic_open(tmp_path / "f", "a"):
            pass


def test_killed_between_write_and_rename_leaves_a_temporary_resume_removes(tmp_path):
    """SIGKILL at the fault point: no clean-up runs, the old file stays, and the left
    temporary is the kind ``--resume`` removes."""
    target = tmp_path / "results.json"
    target.write_text("old")
    code = ("import sys; from pystanfldcrf import atomic; "
            "atomic.write_text(sys.argv[1], 'new', before_replace='write results.json')")
    proc = subprocess.run([sys.executable, "-c", code, str(target)],
                          env={**os.environ, "PYSTANFLDCRF_KILL_AT": "write results.json:1"})
    assert proc.returncode == -9
    assert target.read_text() == "old"
    left = [p for p in tmp_path.iterdir() if p.name != "results.json"]
    assert len(left) == 1 and left[0].read_text() == "new"
    assert remove_stale_temporaries(tmp_path) == left
    assert _listing(tmp_path) == ["results.json"]
