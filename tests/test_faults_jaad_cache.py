"""The JAAD annotation cache is a data file (npz of plain arrays + a JSON manifest), never
pickle: a damaged, foreign, outdated or malicious cache file is rebuilt with a warning and
nothing in it is executed."""

from __future__ import annotations

import json
import logging
import pickle
import re
import zipfile

import numpy as np
import pandas as pd
import pytest
from test_jaad_loader import write_jaad

from pystanfldcrf.experiments.jaad import loader as jaad
from pystanfldcrf.experiments.jaad.loader import load_jaad


class _Bomb:
    """Unpickling this object creates a file: proof that a cache was executed."""

    def __init__(self, target):
        self.target = str(target)

    def __reduce__(self):
        return (open, (self.target, "w"))


@pytest.fixture()
def folder(tmp_path):
    root = write_jaad(tmp_path / "JAAD", n_videos=2, seed=4)
    return root, tmp_path / "cache"


def _cache_file(cdir):
    files = list(cdir.iterdir())
    assert len(files) == 1, files
    return files[0]


def _assert_same(a, b):
    for t in ("videos", "boxes", "attributes", "vehicle", "traffic"):
        pd.testing.assert_frame_equal(getattr(a, t), getattr(b, t))
    assert a.splits == b.splits


def test_cache_is_a_zip_of_plain_arrays_and_round_trips(folder):
    root, cdir = folder
    parsed = load_jaad(root, cache=False)
    first = load_jaad(root, cache_dir=cdir)
    cfile = _cache_file(cdir)
    assert cfile.suffix == ".npz" and zipfile.is_zipfile(cfile)
    with np.load(cfile, allow_pickle=False) as z:    # readable without pickle
        manifest = json.loads(str(z["manifest"][()]))
        assert all(z[k].dtype != object for k in z.files)
    assert manifest["format"] == jaad.CACHE_FORMAT and manifest["version"] == jaad.CACHE_VERSION
    cached = load_jaad(root, cache_dir=cdir)
    _assert_same(parsed, first)
    _assert_same(parsed, cached)
    # missing behaviour tags stay missing (not the string "None" or "")
    peds = cached.boxes[cached.boxes.label == "ped"]
    assert peds["action"].isna().all()


def _damage_truncate(cfile, tmp_path):
    cfile.write_bytes(cfile.read_bytes()[:200])


def _damage_pickle(cfile, tmp_path):
    cfile.write_bytes(pickle.dumps(_Bomb(tmp_path / "EXECUTED")))


def _damage_foreign_npz(cfile, tmp_path):
    with open(cfile, "wb") as fh:
        np.savez(fh, weights=np.arange(3.0))


def _damage_pickled_npz(cfile, tmp_path):
    with open(cfile, "wb") as fh:   # an npz whose arrays need pickle to load
        np.savez(fh, manifest=np.array([_Bomb(tmp_path / "EXECUTED")], dtype=object))


def _damage_newer_version(cfile, tmp_path):
    with np.load(cfile, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    manifest = json.loads(str(arrays["manifest"][()]))
    manifest["version"] = jaad.CACHE_VERSION + 1
    arrays["manifest"] = np.array(json.dumps(manifest))
    with open(cfile, "wb") as fh:
        np.savez(fh, **arrays)


def _damage_bad_codes(cfile, tmp_path):
    with np.load(cfile, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    key = next(k for k in arrays if k.startswith("boxes.") and k.endswith(".codes"))
    arrays[key] = arrays[key] + 10_000
    with open(cfile, "wb") as fh:
        np.savez(fh, **arrays)


DAMAGES = {
    "truncated": (_damage_truncate, "BadZipFile|EOF|zip"),
    "pickle file": (_damage_pickle, "pickle|zip|Unpickling|Object arrays"),
    "foreign npz": (_damage_foreign_npz, "no manifest"),
    "npz needing pickle": (_damage_pickled_npz, "allow_pickle|Object arrays"),
    "newer version": (_damage_newer_version, "cache version"),
    "codes out of range": (_damage_bad_codes, "codes outside"),
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_unusable_cache_is_rebuilt_with_a_warning(folder, tmp_path, caplog, damage):
    root, cdir = folder
    parsed = load_jaad(root, cache_dir=cdir)
    cfile = _cache_file(cdir)
    fn, reason = DAMAGES[damage]
    fn(cfile, tmp_path)
    with caplog.at_level(logging.WARNING, logger="pystanfldcrf.experiments.jaad.loader"):
        again = load_jaad(root, cache_dir=cdir)
    assert not (tmp_path / "EXECUTED").exists()          # nothing was unpickled
    _assert_same(parsed, again)
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warned) == 1 and str(cfile) in warned[0] and "rebuilding" in warned[0]
    assert re.search(reason, warned[0]), warned[0]
    # the rebuilt file is a good cache again: the next load reads it without a warning
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="pystanfldcrf.experiments.jaad.loader"):
        _assert_same(parsed, load_jaad(root, cache_dir=cdir))
    assert not caplog.records
    assert [p.name for p in cdir.iterdir()] == [cfile.name]   # no temporary file left


def test_old_pickle_caches_are_never_opened(folder, tmp_path):
    root, cdir = folder
    cdir.mkdir(parents=True)
    key = jaad._fingerprint(root)
    for name in (f"annotations-{key}.pkl", f"annotations-{key}.npz"):
        (cdir / name).write_bytes(pickle.dumps(_Bomb(tmp_path / "EXECUTED")))
    load_jaad(root, cache_dir=cdir)
    assert not (tmp_path / "EXECUTED").exists()
