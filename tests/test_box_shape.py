"""Box-shape features (pystanfldcrf.features.shape): definitions, online reading, gaps."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pystanfldcrf.experiments.jaad.features import system_columns
from pystanfldcrf.features import SHAPE_COLUMNS, box_shape, track_features


def boxes_of(widths, heights, x0=100.0, y0=50.0) -> np.ndarray:
    w = np.asarray(widths, float)
    h = np.asarray(heights, float)
    y = np.full(len(w), y0)
    return np.column_stack([x0 - w / 2, y, x0 + w / 2, y + h])


def test_step_and_ratio_by_hand():
    ratios = np.array([0.3, 0.5, 0.4, 0.4, 0.6])
    f = box_shape(boxes_of(ratios * 200, np.full(5, 200.0)), window=3)
    # window 3 at t: frames t-2..t; its pairs (t-2, t-1), (t-1, t)
    steps = [0.0, 0.2, (0.2 + 0.1) / 2, (0.1 + 0.0) / 2, (0.0 + 0.2) / 2]
    means = [0.3, 0.4, 0.4, (0.5 + 0.4 + 0.4) / 3, (0.4 + 0.4 + 0.6) / 3]
    np.testing.assert_allclose(f[:, 0], steps, atol=1e-12)
    np.testing.assert_allclose(f[:, 1], means, atol=1e-12)


def test_scale_free_and_online():
    rng = np.random.default_rng(3)
    w = 40 + 8 * np.sin(np.arange(40) * 2 * np.pi / 7.5) + rng.normal(0, 1, 40)
    h = np.linspace(100, 160, 40)
    b = boxes_of(w, h)
    f = box_shape(b)
    np.testing.assert_allclose(box_shape(b * 2.5), f, atol=1e-12)
    later = b.copy()
    later[25:, 2] += 30.0  # change only frames from 25 on
    g = box_shape(later)
    np.testing.assert_array_equal(g[:25], f[:25])
    assert not np.allclose(g[25:], f[25:])


def test_walking_box_changes_shape_more_than_standing():
    t = np.arange(60)
    walk = box_shape(boxes_of(45 + 10 * np.sin(t * 2 * np.pi / 7.5), np.full(60, 120.0)))
    stand = box_shape(boxes_of(np.full(60, 40.0), np.full(60, 120.0)))
    assert np.all(walk[10:, 0] > 0.03) and np.all(stand[:, 0] == 0.0)
    np.testing.assert_allclose(stand[:, 1], 40 / 120)


def test_gaps_are_skipped_then_held():
    ratios = np.array([0.3, 0.5, 0.4, 0.2, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6])
    observed = np.array([1, 1, 1, 0, 0, 0, 0, 0, 1, 1], bool)
    b = boxes_of(ratios * 100, np.full(10, 100.0))
    b[~observed] = np.nan
    f = box_shape(b, observed, window=3)
    # frame 3: pairs (1, 2) and (2, 3); only (1, 2) has both boxes
    assert f[3, 0] == pytest.approx(0.1)
    assert f[3, 1] == pytest.approx((0.5 + 0.4) / 2)
    # frames 4-8: no observed pair in the window: frame 3's value held
    np.testing.assert_allclose(f[4:9, 0], 0.1)
    assert f[9, 0] == pytest.approx(0.0)  # pair (8, 9): 0.6 -> 0.6
    # ratio: frames 6-7 have no observed box in their window: held
    np.testing.assert_allclose(f[6:8, 1], f[5, 1])
    assert f[5, 1] == pytest.approx(0.4)


def test_frames_before_the_first_observation():
    b = boxes_of([30, 30, 30, 40, 50], np.full(5, 100.0))
    observed = np.array([0, 0, 1, 1, 1], bool)
    f = box_shape(b, observed, window=3)
    np.testing.assert_allclose(f[:3, 0], 0.0)
    np.testing.assert_allclose(f[:3, 1], 0.3)
    assert f[3, 0] == pytest.approx(0.1)


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="window"):
        box_shape(boxes_of([30, 30], [100, 100]), window=1)
    with pytest.raises(ValueError, match="observed"):
        box_shape(boxes_of([30, 30], [100, 100]), np.zeros(2, bool))
    with pytest.raises(ValueError, match="boxes"):
        box_shape(np.ones((3, 3)))


def test_track_features_reads_the_raw_boxes():
    t = np.arange(50)
    b = boxes_of(45 + 10 * np.sin(t * 2 * np.pi / 7.5), np.full(50, 120.0))
    table = track_features(b, image_size=(1920, 1080))
    np.testing.assert_allclose(table[SHAPE_COLUMNS].to_numpy(), box_shape(b))
    # the Kalman-smoothed boxes of the table swing less than the raw ones
    smoothed = box_shape(table[["x1", "y1", "x2", "y2"]].to_numpy())
    assert smoothed[15:, 0].mean() < 0.8 * box_shape(b)[15:, 0].mean()


def test_system_columns_place_the_shape_after_the_speeds():
    b = boxes_of(np.full(20, 40.0), np.full(20, 120.0))
    table = track_features(b, image_size=(1920, 1080), ego_labels=["moving_slow"] * 20)
    cols = system_columns("mtn+veh", table.columns, lateral_speeds=True,
                          box_shape=SHAPE_COLUMNS)
    k = cols.index("mtn_speed_8")
    assert cols[k + 1:k + 3] == SHAPE_COLUMNS and cols[k + 3] == "ego_dep"
    assert "shp_step" not in system_columns("mtn+veh", table.columns, box_shape=())
    assert system_columns("mtn", table.columns, lateral_speeds=False,
                          box_shape=["shp_step"])[-1] == "shp_step"
    with pytest.raises(ValueError, match="box_shape"):
        system_columns("mtn", table.columns, box_shape=["shp_width"])
    with pytest.raises(ValueError, match="shp_ratio"):
        system_columns("mtn", pd.Index([c for c in table.columns if c != "shp_ratio"]),
                       box_shape=SHAPE_COLUMNS)


def test_the_rounds_columns():
    """The seventh round's variants add exactly their box-shape columns to the columns the
    systems had before it; the sixth round's page keeps the columns of its time."""
    from pystanfldcrf.experiments.jaad.studies import box_shape as shape_round
    from pystanfldcrf.experiments.jaad.studies import pooled_context as context_round
    b = boxes_of(np.full(20, 40.0), np.full(20, 120.0))
    table = track_features(b, image_size=(1920, 1080), ego_labels=["moving_slow"] * 20)
    before = system_columns("mtn+veh", table.columns, box_shape=())
    assert not any(c.startswith("shp_") for c in before)
    for name, shape in shape_round.SHAPE_VARIANTS.items():
        cols = shape_round.shape_columns(table, shape)
        assert sorted(set(cols) - set(before)) == sorted(shape), name
        assert set(before) <= set(cols)
    assert shape_round.SHAPE_VARIANTS["systems' columns"] == []
    assert context_round.variant_columns(table, ["ego_dep"]) == [
        c for c in before if not c.startswith("ego_vel")]
