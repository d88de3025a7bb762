"""Selection rules on synthetic tag sequences, pred_ahead labelling, 15 fps sampling."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_jaad_loader import typed_track, write_jaad, write_video

from pystanfldcrf.evaluation import CROSSING, NOT_CROSSING, training_labels
from pystanfldcrf.experiments.jaad import rules as R
from pystanfldcrf.experiments.jaad.loader import load_jaad

W, S, C, N = "walking", "standing", "crossing", "not-crossing"


def test_runs_and_flicker_smoothing():
    assert R.runs("aabccc") == [("a", 0, 2), ("b", 2, 3), ("c", 3, 6)]
    tags = [W] * 20 + [S] * 3 + [W] * 20
    assert list(R.smooth_flickers(tags, 8)) == [W] * 43       # 3-frame flicker removed
    tags = [W] * 20 + [S] * 8 + [W] * 20
    assert list(R.smooth_flickers(tags, 8)) == tags            # 8 frames is long enough
    tags = [S] * 2 + [W] * 30                                  # short first run -> next run
    assert list(R.smooth_flickers(tags, 8)) == [W] * 32
    assert list(R.smooth_flickers([S] * 3, 8)) == [S] * 3      # single run stays


def test_event_types():
    # continuous crossing: walking throughout, not-crossing then crossing
    ev = R.find_events([W] * 50, [N] * 30 + [C] * 20)
    assert ev == [R.Candidate("crossing", 30, 0, 50)]
    # stopping: walking then standing, not crossing
    ev = R.find_events([W] * 30 + [S] * 20, [N] * 50)
    assert ev == [R.Candidate("stopping", 30, 0, 50)]
    # stopping mid-road (crossing tag) is not a stopping sequence
    assert R.find_events([W] * 30 + [S] * 20, [C] * 50) == []
    # starting: standing then walking and crossing
    ev = R.find_events([S] * 25 + [W] * 25, [N] * 30 + [C] * 20)
    assert R.Candidate("starting", 25, 0, 50) in ev
    # standing then walking away without crossing is not starting
    assert [e.type for e in R.find_events([S] * 25 + [W] * 25, [N] * 50)] == []
    # standing throughout, not crossing
    assert R.find_events([S] * 40, [N] * 40) == [R.Candidate("standing", -1, 0, 40)]
    assert R.find_events([S] * 40, [N] * 20 + [C] * 20) == []
    # walk-stop-walk gives a stopping and a starting segment (and here, since the second
    # walking run has its own crossing onset, a crossing segment inside that run)
    ev = R.find_events([W] * 30 + [S] * 30 + [W] * 30, [N] * 70 + [C] * 20)
    assert {(e.type, e.event, e.seg_start, e.seg_stop) for e in ev} == {
        ("stopping", 30, 0, 60), ("starting", 60, 30, 90), ("crossing", 70, 60, 90)}


def test_training_labels_with_pred_ahead():
    lab = training_labels("stopping", 60, 40, pred_ahead=20)
    assert (lab[:20] == CROSSING).all() and (lab[20:] == NOT_CROSSING).all()
    lab = training_labels("starting", 60, 40, pred_ahead=R.PRED_AHEAD)
    assert (lab[:20] == NOT_CROSSING).all() and (lab[20:] == CROSSING).all()
    assert (training_labels("crossing", 10, 5, 20) == CROSSING).all()
    assert (training_labels("standing", 10, 5, 20) == NOT_CROSSING).all()
    with pytest.raises(ValueError, match="unknown sequence type"):
        training_labels("jogging", 10, 5, 20)


def test_ego_speed_imputation_and_critical_point():
    v = R.ego_speed(["decelerating", "moving_fast", "accelerating", "accelerating",
                     "accelerating", "stopped"])
    assert v.tolist() == [10.0, 10.0, 10.0, 10.0, 0.0, 0.0]
    assert R.ego_speed(["decelerating"] * 3).tolist() == [4.0] * 3
    depth = np.array([60, 50, 40, 30, 20, 12, 8, 6.0])
    speed = np.full(8, 4.0)
    # time to reach 60/4=15, ..., 12/4=3 -> index 5
    assert R.critical_point(depth, speed, 1, 7) == 5
    # stopped vehicle: never reached -> the closest frame in range
    assert R.critical_point(depth, np.zeros(8), 1, 6) == 6
    # the range limits the search
    assert R.critical_point(depth, speed, 6, 7) == 6


def test_crop_keeps_the_segment_after_the_feature_window():
    assert R.MIN_HISTORY == R.FEATURE_WINDOW - 1 == 9
    assert R.crop(60, 0, 100) == (9, 100)                   # the whole segment from frame 9
    assert R.crop(60, 30, 100) == (30, 100)                 # a later segment keeps its start
    assert R.crop(9, 0, 40) == (9, 40)                      # no minimum history ...
    assert R.crop(8, 0, 40) is None                         # ... but the window's own
    assert R.crop(39, 20, 40) == (20, 40)                   # no minimum future
    assert R.crop(40, 20, 40) is None                       # the event must be inside


def test_build_sequences_on_synthetic_clips(tmp_path):
    root = write_jaad(tmp_path / "J", n_videos=2)
    rng = np.random.default_rng(3)
    # a 59.94 fps clip (video_0028): same motion sampled four times per 15 fps frame
    xml, ev = typed_track("stopping", "0_28_1b", 600, rng, fps_mult=2)
    write_video(root, "video_0028", 600, [xml], [{"id": "0_28_1b"}], ["moving_fast"] * 600)
    ann = load_jaad(root, cache_dir=tmp_path / "c")
    seqs, counts = R.build_sequences(ann)
    assert counts["tracks"] == 9
    # each starting track's walking run has its own crossing onset 4 frames in: with no
    # minimum history beyond the feature window, that is an eligible crossing sequence too
    assert R.type_counts(seqs) == {"crossing": 4, "stopping": 3, "starting": 2, "standing": 2}
    for s in seqs:
        steps = np.diff(s.frames)
        assert (steps == (4 if s.video == "video_0028" else 2)).all()
        assert s.frames[s.event] == s.info["event_native_frame"]
        assert s.start >= R.MIN_HISTORY and 0 <= s.event < s.n_frames
        lab = s.labels()
        assert len(lab) == s.n_frames
    hi = [s for s in seqs if s.video == "video_0028"][0]
    assert hi.info["event_native_frame"] == ev             # the stopping instant
    stop = [s for s in seqs if s.type == "stopping" and s.video == "video_0001"][0]
    assert stop.info["event_native_frame"] == int(150 * 0.6)
    start = [s for s in seqs if s.type == "starting" and s.video == "video_0001"][0]
    assert start.info["event_native_frame"] == int(150 * 0.6)
    cross = [s for s in seqs if s.type == "crossing" and s.video == "video_0001"][0]
    assert cross.info["event_native_frame"] == int(150 * 0.6)


def test_paper_draw_is_seeded_and_capped(tmp_path):
    root = write_jaad(tmp_path / "J", n_videos=3)
    seqs, _ = R.build_sequences(load_jaad(root, cache_dir=tmp_path / "c"))
    a = R.select_sequences(seqs, "paper", seed=0)
    # 3 clips x (1 crossing + 1 crossing inside the starting track's walking run)
    assert R.type_counts(a) == {"crossing": 6, "stopping": 3, "starting": 3, "standing": 3}
    assert len(R.select_sequences(seqs, "all")) == len(seqs)
    with pytest.raises(ValueError, match="paper' or 'all"):
        R.select_sequences(seqs, "some")
    fake = [s for s in seqs if s.type == "crossing"] * 20   # 60 pool entries
    for i, s in enumerate(fake):
        fake[i] = type(s)(**{**s.__dict__, "id": f"x{i:03d}"})
    d1 = [s.id for s in R.select_sequences(fake, "paper", seed=5)]
    d2 = [s.id for s in R.select_sequences(fake, "paper", seed=5)]
    d3 = [s.id for s in R.select_sequences(fake, "paper", seed=6)]
    assert len(d1) == R.PAPER_COUNTS["crossing"] and d1 == d2 and d1 != d3


def test_paper_draw_always_contains_the_named_sequences(tmp_path):
    root = write_jaad(tmp_path / "J", n_videos=3)
    seqs, _ = R.build_sequences(load_jaad(root, cache_dir=tmp_path / "c"))
    pool = []
    for i, s in enumerate([s for s in seqs if s.type == "crossing"] * 30):
        pool.append(type(s)(**{**s.__dict__, "id": f"video_9{i:03d}/t{i}b/crossing@1",
                               "video": f"video_9{i:03d}", "track": f"t{i}b"}))
    video, track, typ, _ = R.PAPER_NAMED["0161_1"]
    named = type(pool[0])(**{**pool[0].__dict__, "id": f"{video}/{track}/crossing@40",
                             "video": video, "track": track, "type": typ})
    pool.append(named)
    assert R.named_sequences(pool)["0161_1"] is named
    assert R.named_sequences(pool)["0208_2"] is None
    for seed in range(5):
        draw = R.select_sequences(pool, "paper", seed=seed)
        assert named in draw
        assert len(draw) == R.PAPER_COUNTS["crossing"]      # the named one counts
        assert len({s.id for s in draw}) == len(draw)


def test_clip_level_ego_velocity():
    import pandas as pd

    v = pd.DataFrame({"frame": range(6), "action": ["moving_fast", "decelerating",
                                                    "decelerating", "decelerating",
                                                    "stopped", "accelerating"]})
    assert R.clip_ego_velocity(v).tolist() == ["moving_fast", "moving_fast", "moving_fast",
                                               "stopped", "stopped", "stopped"]
    none = pd.DataFrame({"frame": range(3), "action": ["accelerating"] * 3})
    assert R.clip_ego_velocity(none).tolist() == [None, None, None]


def test_online_ego_encodings_do_not_read_later_vehicle_labels(tmp_path):
    """Relabelling the ego vehicle after native frame 99 leaves the veh columns of the
    frames up to 99 unchanged under "previous" and "actions", not under "velocity"."""
    from pystanfldcrf.experiments.jaad.features import track_table
    from pystanfldcrf.features import EGO_ACTION_COLUMNS, EGO_COLUMNS

    early = ["moving_fast"] * 20 + ["decelerating"] * 80
    tables = {}
    for name, late in (("stops", ["decelerating"] * 20 + ["stopped"] * 30),
                       ("speeds_up", ["moving_fast"] * 50)):
        root = tmp_path / name
        xml, _ = typed_track("crossing", "0_1_1b", 150, np.random.default_rng(5))
        write_video(root, "video_0001", 150, [xml], [{"id": "0_1_1b"}], early + late)
        seqs, _ = R.build_sequences(load_jaad(root, cache_dir=tmp_path / f"c_{name}"))
        seq = next(s for s in seqs if s.track == "0_1_1b")
        assert seq.track_ego_actions[:5] == ["moving_fast"] * 5
        keep = seq.track_frames <= 99
        tables[name] = {enc: track_table(seq, ego_encoding=enc).loc[keep]
                        for enc in ("velocity", "previous", "actions")}
    for enc, cols in (("previous", EGO_COLUMNS), ("actions", EGO_ACTION_COLUMNS)):
        np.testing.assert_array_equal(tables["stops"][enc][cols].to_numpy(),
                                      tables["speeds_up"][enc][cols].to_numpy())
    # the nearest-label rule lets the later stop reach back into frames 70-99
    assert not np.array_equal(tables["stops"]["velocity"][EGO_COLUMNS].to_numpy(),
                              tables["speeds_up"]["velocity"][EGO_COLUMNS].to_numpy())
    with pytest.raises(ValueError, match="ego_encoding must be one of"):
        track_table(seq, ego_encoding="future")


def test_fingerprint_of_veh_systems_sees_the_ego_encoding(tmp_path, monkeypatch):
    from pystanfldcrf.experiments.jaad import protocol as P

    prep = P.prepare_sequences(write_jaad(tmp_path / "J", n_videos=2), "all", False, 0,
                               cache_dir=tmp_path / "c")
    before = {fs: P.system_fingerprint(prep, "fldcrf", fs, 0) for fs in ("mtn", "mtn+veh")}
    assert before["mtn+veh"].parts["protocol"]["ego_encoding"] == P.EGO_ENCODING
    assert "ego_encoding" not in before["mtn"].parts["protocol"]
    other = next(e for e in ("velocity", "previous") if e != P.EGO_ENCODING)
    monkeypatch.setattr(P, "EGO_ENCODING", other)
    assert P.system_fingerprint(prep, "fldcrf", "mtn+veh", 0) != before["mtn+veh"]
    assert P.system_fingerprint(prep, "fldcrf", "mtn", 0) == before["mtn"]


def test_fingerprint_of_every_system_sees_an_online_gap_fill(tmp_path, monkeypatch):
    from pystanfldcrf.experiments.jaad import protocol as P

    prep = P.prepare_sequences(write_jaad(tmp_path / "J", n_videos=2), "all", False, 0,
                               cache_dir=tmp_path / "c")
    monkeypatch.setattr(P, "GAP_FILL", "interpolate")
    offline = {fs: P.system_fingerprint(prep, "fldcrf", fs, 0) for fs in ("mtn", "mtn+veh")}
    assert all("gap_fill" not in f.parts["protocol"] for f in offline.values())
    monkeypatch.setattr(P, "GAP_FILL", "hold")
    for fs, before in offline.items():
        after = P.system_fingerprint(prep, "fldcrf", fs, 0)
        assert after.parts["protocol"]["gap_fill"] == "hold" and after != before


def _late_sighted_clip(root, lead: int, video: str = "video_0001"):
    """One crossing track of 150 native frames whose first ``lead`` frames are annotated
    but fully occluded (boxes placed far off, where the pedestrian is not)."""
    from test_jaad_loader import pedestrian_track

    n, ev = 150, 90
    t = np.arange(n)
    xs = np.where(t < lead, 1500.0, 300 + 6.0 * t)
    occ = ["full" if i < lead else "none" for i in t]
    xml = pedestrian_track("0_1_1b", list(t), xs, ["walking"] * n,
                           [N if i < ev else C for i in t], occlusion=occ)
    write_video(root, video, n, [xml], [{"id": "0_1_1b"}], ["moving_slow"] * n)


def test_a_track_starts_at_its_first_observed_frame(tmp_path):
    """Rule 1: frames before the first sighting are not part of the track (an online system
    has not seen the pedestrian; the features would repeat a later box); the rule before
    ("annotated") kept them as unobserved frames."""
    from pystanfldcrf.experiments.jaad.features import track_table

    _late_sighted_clip(tmp_path / "J", lead=30)
    ann = load_jaad(tmp_path / "J", cache_dir=tmp_path / "c")
    new, counts = R.build_sequences(ann)
    old, old_counts = R.build_sequences(ann, track_start="annotated")
    (s,), (o,) = new, old
    assert counts["late_tracks"] == 1 and old_counts["late_tracks"] == 0
    assert s.track_frames[0] == 30 and s.track_observed.all()
    assert o.track_frames[0] == 0 and not o.track_observed[:15].any()
    assert s.info["event_native_frame"] == o.info["event_native_frame"] == 90
    # the first sequence frame has a full window of sighted boxes: its motion columns equal
    # those of the same clip annotated from the first sighting on
    _late_sighted_clip(tmp_path / "K", lead=0)
    (k,) = [q for q in R.build_sequences(load_jaad(tmp_path / "K", cache_dir=tmp_path / "d"))[0]
            if q.type == "crossing"]
    frames = k.track_frames >= 30
    ref = track_table(k).loc[frames].reset_index(drop=True)
    got = track_table(s).reset_index(drop=True)
    assert len(got) == len(ref)
    # the Kalman filter starts at the sighting in s, 15 sampled frames earlier in k; the
    # fits agree once its start has faded, and the old rule's zeros never do
    late = slice(s.start + 20, None)
    np.testing.assert_allclose(got["mtn_a0_0"].to_numpy()[late], ref["mtn_a0_0"].to_numpy()[late],
                               atol=0.05 * np.abs(ref["mtn_a0_0"].to_numpy()[late]).max())
    old_tab = track_table(o)
    first_seq = old_tab["mtn_a0_0"].to_numpy()[o.start]
    assert abs(first_seq) < 1e-6 < abs(got["mtn_a0_0"].to_numpy()[s.start])
    with pytest.raises(ValueError, match="track_start must be one of"):
        R.build_sequences(ann, track_start="first")


def test_a_track_never_observed_gives_no_sequence(tmp_path):
    _late_sighted_clip(tmp_path / "J", lead=150)
    seqs, counts = R.build_sequences(load_jaad(tmp_path / "J", cache_dir=tmp_path / "c"))
    assert seqs == [] and counts["tracks"] == 1


def test_design_draw_ids_is_the_draw_under_the_rule_of_its_time(tmp_path, monkeypatch):
    """A track first seen after its crossing instant (+ the motion window) has no sequence
    under the present rule, one under the rule the design was chosen with."""
    from pystanfldcrf.experiments.jaad import protocol as P

    root = write_jaad(tmp_path / "J", n_videos=3)
    _late_sighted_clip(root, lead=85, video="video_0009")
    prep = P.prepare_sequences(root, "paper", False, P.DESIGN_SEED, cache_dir=tmp_path / "c")
    late = "video_0009/0_1_1b/crossing@90"
    design = P.design_draw_ids(prep, cache_dir=tmp_path / "c")
    assert late in design and late not in [s.id for s in prep.sequences]
    # from the annotations prep holds, or loaded again when it holds none: the same draw
    assert prep.annotations is not None
    reloaded = dataclasses.replace(prep, annotations=None)
    assert P.design_draw_ids(reloaded, cache_dir=tmp_path / "c") == design
    monkeypatch.setattr(P.rules, "TRACK_START", P.DESIGN_TRACK_START)
    assert P.design_draw_ids(prep, cache_dir=tmp_path / "c") is None


def test_fingerprint_sees_a_change_of_the_feature_values_and_of_the_model_code(
        tmp_path, monkeypatch):
    """A change to the feature code that leaves the columns' names alone still makes a
    record stale: the fingerprint hashes the values the fits read."""
    from pystanfldcrf.evaluation import records
    from pystanfldcrf.experiments.jaad import features as F
    from pystanfldcrf.experiments.jaad import protocol as P

    root = write_jaad(tmp_path / "J", n_videos=2)
    prep = P.prepare_sequences(root, "all", False, 0, cache_dir=tmp_path / "c")
    before = P.system_fingerprint(prep, "fldcrf", "mtn", 0)
    assert before.parts["code"] == records.model_code_digest()
    assert P.system_fingerprint(prep, "fldcrf", "mtn", 0) == before           # repeatable

    original = F.track_table

    def nudged(seq, *args, **kwargs):            # one motion column, one frame, changed
        table = original(seq, *args, **kwargs).copy()
        table.iloc[-1, table.columns.get_loc("shp_step")] += 0.01
        return table

    monkeypatch.setattr(F, "track_table", nudged)
    fresh = P.prepare_sequences(root, "all", False, 0, cache_dir=tmp_path / "c")
    after = P.system_fingerprint(fresh, "fldcrf", "mtn", 0)
    assert after != before
    (part,) = records.differing_parts(before.parts, after.parts)
    assert part.startswith(f"feature values ('{before.parts['feature_values']}' in the record")
    monkeypatch.setattr(records, "model_code_digest", lambda: "0" * 16)
    monkeypatch.setattr(P, "model_code_digest", records.model_code_digest)
    other_code = P.system_fingerprint(prep, "fldcrf", "mtn", 0)
    (part,) = records.differing_parts(before.parts, other_code.parts)
    assert part == f"model code ('{before.parts['code']}' in the record, '{'0' * 16}' now)"
