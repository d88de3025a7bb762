"""The JAAD systems' lateral speeds (|a0|, group "spd") and their filter start at the
track's first frame (CVData.history)."""

from __future__ import annotations

import numpy as np
import pytest
from test_jaad_loader import write_jaad

from pystanfldcrf.experiments.jaad import features as jf
from pystanfldcrf.experiments.jaad import rules as R
from pystanfldcrf.experiments.jaad.loader import load_jaad
from pystanfldcrf.features import (
    MOTION_COLUMNS,
    SPEED_COLUMNS,
    Camera,
    feature_columns,
    lateral_speeds,
    motion_features,
    track_features,
)


def _walker(direction: float, n: int = 30) -> np.ndarray:
    x = 900 + direction * 6.0 * np.arange(n)   # 6 px per frame sideways, constant height
    return np.column_stack([x, np.full(n, 400.0), x + 60, np.full(n, 580.0)])


def test_lateral_speeds_read_both_walking_directions_alike():
    cam = Camera.from_fov(1920, 1080, 60.0)
    right = motion_features(_walker(+1), cam, method="scaled")
    left = motion_features(_walker(-1), cam, method="scaled")
    # the signed a0 are opposite evidence, the speeds the same; standing reads ~0
    assert np.all(right[15:, :9] > 0) and np.all(left[15:, :9] < 0)
    np.testing.assert_allclose(lateral_speeds(right)[15:], lateral_speeds(left)[15:],
                               rtol=1e-6)
    np.testing.assert_allclose(lateral_speeds(right)[15:], 6.0 / 180.0, rtol=1e-6)
    standing = motion_features(_walker(0.0), cam, method="scaled")
    assert np.abs(lateral_speeds(standing)).max() < 1e-9
    with pytest.raises(ValueError, match="27"):
        lateral_speeds(right[:, :9])


def test_track_table_has_the_speed_group():
    table = track_features(_walker(+1), image_size=(1920, 1080), method="scaled")
    assert feature_columns("spd", table.columns) == SPEED_COLUMNS
    np.testing.assert_array_equal(table[SPEED_COLUMNS].to_numpy(),
                                  np.abs(table[MOTION_COLUMNS[:9]].to_numpy()))


@pytest.fixture(scope="module")
def jaad_sequences(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("jaad")
    ann = load_jaad(write_jaad(tmp / "J", n_videos=2), cache_dir=tmp / "c")
    seqs, _ = R.build_sequences(ann)
    return seqs


def test_system_columns_put_the_speeds_after_the_motion_columns(jaad_sequences):
    table = jf.track_table(jaad_sequences[0])
    cols = jf.system_columns("mtn+veh", table.columns, lateral_speeds=True, box_shape=())
    assert cols[:27] == MOTION_COLUMNS and cols[27:36] == SPEED_COLUMNS
    assert cols[36:] == feature_columns("veh", table.columns)
    assert jf.system_columns("mtn+veh", table.columns, lateral_speeds=False,
                             box_shape=()) == feature_columns("mtn+veh", table.columns)
    # the systems' default: the box shape after the speeds, before the context
    default = jf.system_columns("mtn+veh", table.columns)
    assert default[27:36] == SPEED_COLUMNS
    assert default[36:36 + len(jf.BOX_SHAPE)] == list(jf.BOX_SHAPE)
    assert default[36 + len(jf.BOX_SHAPE):] == feature_columns("veh", table.columns)


def test_cv_data_history_is_the_track_before_each_sequence(jaad_sequences):
    seqs = [s for s in jaad_sequences if s.start > R.MIN_HISTORY] + jaad_sequences[:2]
    tables: dict = {}
    data, cols = jf.jaad_cv_data(seqs, "mtn+veh", tables, filter_from="track")
    cold, _ = jf.jaad_cv_data(seqs, "mtn+veh", tables, filter_from="sequence")
    assert cold.history is None
    for i, s in enumerate(seqs):
        full = tables[s.id][cols].to_numpy(float)
        assert data.history_length(i) == s.start >= R.MIN_HISTORY
        np.testing.assert_array_equal(data.with_history(i), full[:s.stop])
        np.testing.assert_array_equal(data.X[i], cold.X[i])
        assert len(data.X[i]) == len(data.y[i]) == s.n_frames
    with pytest.raises(ValueError, match="filter_from"):
        jf.jaad_cv_data(seqs, "mtn", tables, filter_from="video")
