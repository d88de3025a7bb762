"""The markdown report of a simulated NTU run (README.md of its folder), one function per
section; every number comes from the payload that also goes to results.json."""

from __future__ import annotations

import dataclasses
import math

from pystanfldcrf.evaluation import WINDOWS

from .analysis import (
    ACCURACY_LEVEL,
    BEYOND_COMPARISON,
    KEY_COMPARISON,
    POSITIVE_CONTEXT_FRACTION,
)
from .scenes import OFFLINE_CONSTRUCTION


def fmt(v, digits: int = 1) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{round(v, digits) + 0.0:.{digits}f}"  # + 0.0: no "-0.00"


def _ci(c: dict, digits: int = 2) -> str:
    lo, hi = c["ci95_s"]
    return f"[{fmt(lo, digits)}, {fmt(hi, digits)}]"


def window_lines(systems: dict[str, dict]) -> list[str]:
    """Markdown table: accuracy (%) per window, group and system."""
    lines = ["| system | group | " + " | ".join(WINDOWS) + " |",
             "|---|---|" + "---|" * len(WINDOWS)]
    for name, e in systems.items():
        for group, row in e["windows"].items():
            lines.append(f"| {name} | {group} | " +
                         " | ".join(fmt(row[w]) for w in WINDOWS) + " |")
    return lines


def _advance_text(c: dict) -> str:
    lo, hi = c["ci95_s"]
    if lo > 0:
        return (f"predicts stopping **earlier** than FLDCRF-mtn+spa: mean lead-time gain "
                f"{c['mean_s']:+.2f} s, 95% paired-bootstrap CI {lo:+.2f} .. {hi:+.2f} s, "
                "above 0")
    if hi < 0:
        return (f"predicts stopping **later** than FLDCRF-mtn+spa: mean lead-time change "
                f"{c['mean_s']:+.2f} s, 95% CI {lo:+.2f} .. {hi:+.2f} s")
    return (f"does **not measurably** predict stopping earlier than FLDCRF-mtn+spa: mean "
            f"lead-time change {c['mean_s']:+.2f} s, 95% CI {lo:+.2f} .. {hi:+.2f} s "
            "(includes 0)")


#: the paper's NTU figures shown beside ours (docs/paper-results.md)
PAPER_NTU = {"lead": "FLDCRF ahead of LSTM", "gain": "about +0.5 s, \"significant\"",
             "acc70": "0.9", "crossing": "close to 100", "mt": "1.4374 (LSTM 1.3508)"}
#: the goal of issue 30 (stated before the round; reports/simulated/studies/fldcrf_gap.md)
GOAL_GAIN_S = 0.3
GOAL_ACC70_S = 0.9
PAPER_RESULTS_LINK = "../../docs/paper-results.md"
STUDY_LINK = "studies/fldcrf_gap.md"


def _lead(a: dict, name: str) -> float | None:
    s = a["systems"].get(name)
    return None if s is None else s["stopping_lead"]["mean_s"]


def at_a_glance(p: dict) -> list[str]:
    """The report's opening: headline table beside the paper's figures, one figure, a few
    sentences on the goal (at most 40 lines)."""
    pr, a = p["protocol"], p["analysis"]
    h = pr.get("headline", {})
    demo = pr["mode"] == "demo"
    names = [n for n in (h.get("faithful"), h.get("chosen"), h.get("lstm"),
                         h.get("lstm_same")) if n in p["systems"]]
    base = h.get("base", "FLDCRF-mtn+spa")
    comps = a["comparisons_stopping_lead"]
    lvl = int(ACCURACY_LEVEL)

    def gain(n: str) -> str:
        c = comps.get(f"{n} vs {base}")
        return "-" if not c or c["mean_s"] is None else f"{c['mean_s']:+.2f} {_ci(c)}"

    def cell(n: str, key: str) -> str:
        s, e = a["systems"][n], p["systems"][n]
        if key == "lead":
            return fmt(s["stopping_lead"]["mean_s"], 2)
        if key == "gain":
            return gain(n)
        if key == "acc70":
            return fmt(s[f"accuracy_{lvl}_from_s_all"], 2)
        if key == "mt":
            return fmt(s["selection"].get("mean_best_inner_mt"), 4) if not demo else "-"
        return fmt(e["windows"][key]["2-0"])

    label = {h.get("faithful"): "paper's features", h.get("chosen"): "chosen, beyond the paper",
             h.get("lstm"): "same as FLDCRF-msv", h.get("lstm_same"): "same as chosen"}
    rows = [("mean stopping lead (s)", "lead", PAPER_NTU["lead"]),
            (f"gain over {base} (s, 95 % CI)", "gain", PAPER_NTU["gain"]),
            (f"{lvl} % stopping accuracy from (s before the stop)", "acc70", PAPER_NTU["acc70"]),
            ("stopping accuracy, 2-0 s (%)", "stopping", "-"),
            ("crossing accuracy, 2-0 s (%)", "crossing", PAPER_NTU["crossing"])]
    if not demo:
        rows.append(("mean inner-validation mt", "mt", PAPER_NTU["mt"]))
    out = ["## At a glance", "",
           f"| {p['counts']['stopping']} stopping + {p['counts']['crossing']} crossing "
           "sequences | " + " | ".join(f"{n} ({label[n]})" for n in names)
           + f" | paper (NTU, [figures]({PAPER_RESULTS_LINK})) |",
           "|---|" + "---|" * (len(names) + 1)]
    out += [f"| {r} | " + " | ".join(cell(n, k) for n in names) + f" | {ref} |"
            for r, k, ref in rows]
    out.append("")
    out += (["![the demo's scenes: both cameras and FLDCRF's online P(stop)](scenes_still.png)",
             "", f"Animated: [scenes.gif](scenes.gif) (one stopping, one crossing scene; "
             f"P(stop) of {' and '.join(pr['animation']['systems'])}).", ""]
            if demo and pr.get("animation") else
            ["![stopping: mean P(stop) and accuracy vs time](stopping_curves.png)", ""])
    chosen, lstm_same = h.get("chosen"), h.get("lstm_same")
    if chosen in p["systems"]:
        c = comps.get(f"{chosen} vs {base}")
        l_c, l_l = _lead(a, chosen), _lead(a, lstm_same)
        acc = a["systems"][chosen][f"accuracy_{lvl}_from_s_all"]
        met_gain = bool(c and c["mean_s"] is not None and c["mean_s"] >= GOAL_GAIN_S
                        and c["ci95_s"][0] > 0)
        kerb = comps.get(f"FLDCRF-mtn+spa+krb vs {base}")
        veh = comps.get(f"{chosen} vs FLDCRF-mtn+spa+krb")
        split = (f"; of it, the pedestrian's kerb features alone (FLDCRF-mtn+spa+krb) "
                 f"{kerb['mean_s']:+.2f} {_ci(kerb)} s and the vehicle inputs on top of them "
                 f"{veh['mean_s']:+.2f} {_ci(veh)} s"
                 if kerb and veh and kerb["mean_s"] is not None and veh["mean_s"] is not None
                 else "")
        goal = [f"the chosen {chosen}'s gain over {base} is {gain(chosen)} s "
                f"({'meets' if met_gain else 'misses'} the goal of >= {GOAL_GAIN_S} s with "
                f"the CI above 0{split})",
                f"its {lvl} % stopping accuracy holds from {fmt(acc, 2)} s before the stop "
                f"({'meets' if acc is not None and acc >= GOAL_ACC70_S else 'misses'} the "
                f"goal of >= {GOAL_ACC70_S} s; the paper: about 0.9 s)"]
        if l_l is not None and l_c is not None:
            d = comps.get(f"{chosen} vs {lstm_same}")
            goal.insert(0, f"its mean stopping lead is {l_c:.2f} s against {l_l:.2f} s of "
                        f"{lstm_same} on the same inputs"
                        + (f" (paired difference {d['mean_s']:+.2f} s, CI {_ci(d)})"
                           if d and d["mean_s"] is not None else "")
                        + f" ({'meets' if l_c >= l_l else 'misses'} the goal FLDCRF >= LSTM)")
        if not demo and lstm_same not in p["systems"]:
            goal.insert(0, f"{lstm_same} (the LSTM on the chosen inputs) is not in this run, "
                        "so the goal FLDCRF >= LSTM on the same inputs is not measured here "
                        f"(its mean stopping lead {fmt(l_c, 2)} s against "
                        f"{fmt(_lead(a, h.get('lstm')), 2)} s of {h.get('lstm')}, the LSTM on "
                        "the paper's inputs)")
        out.append("On these simulated scenes " + "; ".join(goal) + ".")
        twin = chosen.replace("FLDCRF-BAL-", "FLDCRF-", 1)
        if twin != chosen and twin in p["systems"]:
            cc, ct = (p["systems"][n]["windows"]["crossing"]["2-0"] for n in (chosen, twin))
            out += ["", f"The chosen design decides with balanced class priors (the same fits "
                    f"as {twin}): it buys its earlier stops with crossing accuracy, 2-0 s "
                    f"{fmt(cc)} % against {fmt(ct)} % of {twin}."]
    out.append("")
    if demo:
        out.append(f"The demo runs every system with one fixed setting (the design chosen in "
                   f"[the study](../simulated/{STUDY_LINK}) and its setting, "
                   f"{pr['grids']['fldcrf'][0]['n_layers']}/"
                   f"{pr['grids']['fldcrf'][0]['n_states']}) in {pr['n_outer']}-fold CV, "
                   "nothing selected; `pystanfldcrf demo --full` "
                   "([reports/simulated](../simulated/README.md)) runs the paper's nested "
                   "protocol on the same scenes. The protocols differ, so do their figures "
                   "(and a gain can hold in one and not the other).")
    else:
        out.append(f"Why FLDCRF trailed the LSTM and how the design was chosen (diagnosis "
                   f"with measured shares, the pre-registered round): [{STUDY_LINK}]"
                   f"({STUDY_LINK}). The demo ([reports/demo](../demo/README.md)) runs the "
                   "chosen design with one fixed setting, a different protocol.")
    return out + [""]


def verdict(p: dict) -> list[str]:
    """The done criterion of the issue: does vehicle context advance stopping?"""
    comps = p["analysis"]["comparisons_stopping_lead"]
    c = comps.get(KEY_COMPARISON)
    if not c or c["mean_s"] is None:
        return ["**Result:** FLDCRF-mtn+spa+veh and FLDCRF-mtn+spa have not both run yet.", ""]
    out = [f"**Result:** on the simulated NTU set, FLDCRF-mtn+spa+veh (the paper's four "
           f"context numbers) {_advance_text(c)}, over {c['n']} stopping sequences (earlier / "
           f"same / later: {c['earlier']} / {c['same']} / {c['later']}); the paper: about "
           "0.5 s earlier on NTU.", ""]
    b = comps.get(BEYOND_COMPARISON)
    if b and b["mean_s"] is not None:
        out += [f"Beyond the paper, FLDCRF-mtn+spa+vta (the approaching vehicles' four "
                f"numbers and times to arrival, from the same perception) {_advance_text(b)} "
                f"(earlier / same / later: {b['earlier']} / {b['same']} / {b['later']}).", ""]
    return out


def paper_lines(p: dict) -> list[str]:
    """The paper's NTU statements beside ours."""
    a = p["analysis"]["systems"]
    msv, ms = a.get("FLDCRF-mtn+spa+veh", {}), a.get("FLDCRF-mtn+spa", {})
    lstm, vta = a.get("LSTM-mtn+spa+veh", {}), a.get("FLDCRF-mtn+spa+vta", {})
    beyond = p["analysis"]["comparisons_stopping_lead"].get(BEYOND_COMPARISON)
    systems = p["systems"]
    key = p["analysis"]["comparisons_stopping_lead"].get(KEY_COMPARISON)
    key_pos = p["analysis"]["comparisons_stopping_lead_positive_context"].get(KEY_COMPARISON)
    lvl = int(ACCURACY_LEVEL)

    def acc_from(s: dict, label: str) -> str:
        if not s:
            return "not run"
        v = s.get(f"accuracy_{lvl}_from_s_{label}")
        return "never" if v is None else fmt(v, 2) + " s before"

    def crossing(name: str) -> str:
        e = systems.get(name)
        return fmt(e["windows"]["crossing"]["2-0"]) if e else "-"

    def mt(s: dict, k: str = "mean_best_inner_mt") -> str:
        return fmt(s.get("selection", {}).get(k), 4) if s else "-"

    n_fail = len(msv.get("failed", {}).get("stopping", [])) if msv else None
    rows = [
        ("vehicle context advances stopping (msv vs ms), all stopping sequences",
         "\"significantly\", about 0.5 s",
         f"{fmt(key['mean_s'], 2)} s, CI {_ci(key)}" if key else "-"),
        ("the same, positive vehicle context", "about 0.5 s (from ~1.4 to ~0.9 s)",
         f"{fmt(key_pos['mean_s'], 2)} s, CI {_ci(key_pos)} (n = {key_pos['n']})"
         if key_pos else "-"),
        (f"FLDCRF-msv keeps {lvl} % stopping accuracy from (positive context)",
         "about 0.9 s before", acc_from(msv, "positive_context")),
        (f"FLDCRF-msv keeps {lvl} % stopping accuracy from (all stopping)", "-",
         acc_from(msv, "all")),
        (f"FLDCRF-ms keeps {lvl} % stopping accuracy from (positive context)",
         "about 0.4 s before", acc_from(ms, "positive_context")),
        ("FLDCRF-msv mean P(stop) stays > 0.6 from (positive context)", "about 0.9 s before",
         (fmt(msv.get("p_stop_06_from_s_positive_context"), 2) + " s before") if msv
         else "not run"),
        (f"LSTM-msv keeps {lvl} % stopping accuracy from (positive context)",
         "later than FLDCRF-msv", acc_from(lstm, "positive_context")),
        ("crossing accuracy, 2-0 s (FLDCRF-msv / LSTM-msv)", "close to 100 %",
         f"{crossing('FLDCRF-mtn+spa+veh')} / {crossing('LSTM-mtn+spa+veh')} %"),
        ("failed stopping sequences (FLDCRF-msv, accuracy < 50 % in 0..1 s after)", "2 of 35",
         f"{n_fail} of {p['counts']['stopping']}" if n_fail is not None else "-"),
        ("mean validation mt, FLDCRF 1 layer / 2 layers / overall",
         "1.4358 / 1.4366 / 1.4374",
         f"{mt(msv, 'mean_best_inner_mt_1_layer')} / {mt(msv, 'mean_best_inner_mt_2_layer')} "
         f"/ {mt(msv)}"),
        ("mean validation mt, LSTM", "1.3508", mt(lstm)),
    ]
    if vta:
        rows += [
            ("beyond the paper: FLDCRF-mtn+spa+vta vs FLDCRF-ms, all stopping sequences", "-",
             f"{fmt(beyond['mean_s'], 2)} s, CI {_ci(beyond)}" if beyond else "-"),
            (f"beyond the paper: FLDCRF-mtn+spa+vta keeps {lvl} % stopping accuracy from "
             "(all stopping)", "-", acc_from(vta, "all")),
            ("beyond the paper: FLDCRF-mtn+spa+vta mean P(stop) stays > 0.6 from", "-",
             fmt(vta.get("p_stop_06_from_s_all"), 2) + " s before"),
            ("beyond the paper: crossing accuracy, 2-0 s (FLDCRF-mtn+spa+vta)", "-",
             f"{crossing('FLDCRF-mtn+spa+vta')} %"),
            ("beyond the paper: mean validation mt, FLDCRF-mtn+spa+vta", "-", mt(vta)),
        ]
    lines = ["## The paper's NTU statements beside ours", "",
             "msv = mtn+spa+veh, ms = mtn+spa; the paper's values from "
             f"[docs/paper-results.md]({PAPER_RESULTS_LINK}) (NTU); never tuned to. Rows "
             "marked beyond the paper: FLDCRF-mtn+spa+vta, a context the paper does not "
             "have.", "",
             "| statement | paper (NTU) | here (simulated) |", "|---|---|---|"]
    lines += [f"| {a_} | {b} | {c} |" for a_, b, c in rows]
    return lines + [""]


def _beyond_lines() -> list[str]:
    return [
        "- Beyond the paper, FLDCRF-mtn+spa+vta: the same four numbers of the nearest "
        "*approaching* vehicle of each side (ncl_app, ncr_app, nclf_app, ncrf_app) and each "
        "side's time to arrival (tal, tar = distance / approach speed, at most 10 s), the "
        "direction and speed of travel from each camera's detections linked into tracks "
        "(box overlap) and the slope of their depth-line positions over 8 frames. Chosen, "
        "with the transition prior below, before this run on the inner cross-validation "
        "by a rule fixed in advance (`reports/simulated/studies/diagnostics.md`, "
        "`pystanfldcrf.experiments.ntu_sim.studies.diagnostics`): the paper's nearest "
        "vehicle is one moving towards the pedestrian in only about half of the frames "
        "before the event.",
        "- Beyond the paper, the round of FLDCRF variants (pre-registered, chosen by the "
        f"inner-validation mt: [{STUDY_LINK}]({STUDY_LINK})): `krb` the pedestrian's distance, "
        "speed and time to the kerb (calibrated camera + road mask), `mrg` perceived margins "
        "(each side's approaching vehicles' time to arrival minus the pedestrian's time to "
        "reach and clear their lane), `int` one-hot cells of (margin bin x time-to-kerb bin), "
        "FLDCRF-BAL the same fits decided with balanced class priors, FLDCRF-PL per-layer "
        "inputs (layer 1 the pedestrian, layer 2 the traffic); formulas in "
        "[docs/simulated-features.md](../../docs/simulated-features.md).",
    ]


_GAP_FILL_TEXT = {
    "predict": "missed boxes filled by the filter's own prediction (at most 15 frames, then "
               "held)",
    "hold": "missed boxes filled by the last filtered box",
    "interpolate": "missed boxes interpolated between the filtered boxes around the gap (this "
                   "reads the frame of the next detection: offline)"}


def _cache_text(run: dict, entry: dict) -> str:
    """", k of n fits from the fit cache" for a system run that read some, else ""."""
    k = run.get("fits_from_cache", 0)
    return f", {k} of {entry.get('n_fits', '?')} fits from the fit cache" if k else ""


def construction_text(pr: dict) -> str:
    """How the features read the frames, from ``protocol.feature_construction``."""
    # runs whose payload does not state it were made with the offline construction
    c = pr.get("feature_construction") or dataclasses.asdict(OFFLINE_CONSTRUCTION)
    cut = pr.get("sequences_cut_at_first_detection")
    if c["track_start"] == "detection":
        start = ("each sequence starts at camera A's first detection of the pedestrian (the "
                 "frames before belong to no sequence, and each camera measures the vehicles "
                 "from its own first detection on")
        start += (f"; {cut['n']} sequences start after their scene's first frame, "
                  f"{cut['frames_left_out']} frames left out)" if cut else ")")
    else:
        start = ("each sequence starts at its scene's frame 0 (frames before the first "
                 "detection would repeat its box, a later frame's: offline)")
    flow = ("the speed proxy of a sequence's first frame, which has no earlier frame, is 0"
            if c["first_flow"] == "zero" else
            "frame 0's speed proxy is the flow from frame 0 to 1 (offline)")
    online = ("Every feature of frame t reads frames up to t only: "
              if c.get("online", False) else
              "**Not online** (this run repeats an earlier construction): ")
    return (f"{online}Kalman filtering, {_GAP_FILL_TEXT[c['gap_fill']]}; {start}; {flow}; "
            "see `pystanfldcrf.experiments.ntu_sim.scenes.FeatureConstruction`.")


def setup_lines(p: dict) -> list[str]:
    """Cameras, scenes, perception and the simulator's parameters."""
    pr, sim = p["protocol"], p["protocol"]["simulation"]
    cams = sim["cameras"]
    cam_rows = [f"| {n} | ({c['position'][0]:g}, {c['position'][1]:g}, {c['position'][2]:g}) "
                f"| {c['yaw_deg']:g} | {c['pitch_deg']:g} | {c['hfov_deg']:g} | "
                f"{c['width']}x{c['height']} |"
                for n, c in zip(("A", "B"), cams, strict=False)]
    rule, traffic = sim["rule"], sim["traffic"]
    sf = pr["sequence_frames"]
    crit = pr["critical_vehicle"]
    return [
        "## Set-up", "",
        "Two static cameras on 7 m poles 7.5 m behind the near kerb, 20 m either side of the "
        "crossing, each looking along the road towards the crossing and past it "
        "(`pystanfldcrf.simulator.NTU_CAMERAS`). Camera A sees the pedestrian and the "
        "far-lane traffic, which approaches from +x, over about 100 m; camera B sees the "
        "pedestrian and the near-lane traffic approaching from -x. Each lane's traffic "
        "comes from behind one camera and towards the other, so together they see every "
        "vehicle that matters for the decision (vehicles up to about 5 s away, i.e. 30-75 m at "
        "6-15 m/s) while it is still far.", "",
        "| camera | position (x, y, z) m | yaw (deg) | pitch (deg) | hfov (deg) | image |",
        "|---|---|---|---|---|---|", *cam_rows, "",
        "![plan of the crossing](camera_plan.png)", "",
        "The two views at the first stopping pedestrian's decision (green: detected "
        "pedestrian, red: detected vehicles):", "",
        "![camera views](camera_views.png)", "",
        f"- {p['counts']['crossing']} crossing + {p['counts']['stopping']} stopping scenes, "
        f"{sim['fps']:g} fps, {sf['min']}-{sf['max']} frames per sequence, {sf['total']} in "
        f"all ({sf['total'] / max(1, sum(p['counts'].values())):.1f} per sequence; the "
        "paper's NTU set: 9,276, 132 per sequence). Pedestrians walk to the kerb and cross or "
        "stop by a gap-acceptance rule on the approaching vehicles (time to arrival against "
        "a personal critical gap, with decision noise); the type is the rule's outcome "
        f"({pr['simulation_draws_per_scene_mean']:.1f} draws per scene on average).",
        "- Perception from the rendered frames, noisy detections and the calibration only: "
        f"pedestrian boxes of camera A ({100 * pr['observed_fraction_mean']:.1f}% of frames "
        "detected; both cameras see the pedestrian from about 20 m, and one fixed camera keeps the"
        " image direction of a crossing the same in every sequence), Kalman filtering, "
        "motion (27) and spatial context from the road mask (3); vehicle context "
        "ncl/ncr/nclf/ncrf merged from both cameras "
        "(`pystanfldcrf.experiments.ntu_sim.context`): each "
        "vehicle's distance along the road from the depth lines of the camera that sees it (lines "
        f"across the road at {'/'.join(f'{d:g}' for d in sim['depth_line_distances'])} m from each "
        "camera's foot, fitted by the exact projective model of a pinhole camera over a flat road,"
        " `pystanfldcrf.features.ProjectiveDepthLines`, where the paper's exponential model placed"
        " vehicles 4-7 m off at 20-60 m and could not place those beyond about 80 m: "
        "`reports/simulated/studies/diagnostics.md`), its side (the pedestrian's left = -x, "
        "right = +x) from that camera's calibrated direction, its speed proxy from Farneback "
        "optical flow in its box; per side the nearest vehicle of either camera, approaching "
        "or already past (the paper's definition).",
        f"- {construction_text(pr)}",
        *(_beyond_lines() if "FLDCRF-mtn+spa+vta" in pr["systems_planned"] else []),
        f"- Of the {crit['n']} stopping pedestrians, {crit['near_lane']['n']} stopped for a "
        "near-lane vehicle (seen at the decision by camera A / B / any: "
        + " / ".join(str(crit['near_lane']['visible_at_decision'][k]) for k in ("A", "B", "any"))
        + f") and {crit['far_lane']['n']} for a far-lane vehicle ("
        + " / ".join(str(crit['far_lane']['visible_at_decision'][k]) for k in ("A", "B", "any"))
        + ") (simulator ground truth, diagnostics only).",
        "", "Simulator parameters (`SimulationConfig()` defaults, not tuned to any result):", "",
        "| parameter | value |", "|---|---|",
        f"| behaviour rule | critical gap ~ N({rule['critical_gap_mean']:g}, "
        f"{rule['critical_gap_sd']:g}) s, at least {rule['min_critical_gap']:g} s; decision "
        f"noise sd {rule['noise_sd']:g} s |",
        f"| decision | {sim['look_ahead'][0]:g}-{sim['look_ahead'][1]:g} s before reaching "
        "the kerb |",
        f"| walking speed | {sim['walk_speed'][0]:g}-{sim['walk_speed'][1]:g} m/s |",
        f"| stopping | deceleration over {sim['decel_duration'][0]:g}-"
        f"{sim['decel_duration'][1]:g} s to rest at {sim['rest_position'][0]:g}.."
        f"{sim['rest_position'][1]:g} m from the kerb |",
        f"| sequence | {sim['pre_event'][0]:g}-{sim['pre_event'][1]:g} s before the kerb, "
        f"{sim['post_event'][0]:g}-{sim['post_event'][1]:g} s after the event |",
        f"| traffic | per lane Poisson stream, mean headway {traffic['mean_headway_range'][0]:g}"
        f"-{traffic['mean_headway_range'][1]:g} s (drawn per scene), min "
        f"{traffic['min_headway']:g} s; speeds {traffic['speed_range'][0]:g}-"
        f"{traffic['speed_range'][1]:g} m/s |",
        f"| detections | box noise sd {sim['box_noise']:g} x box height; misses start with "
        f"p = {sim['miss_rate']:g} per frame, 1-{sim['max_miss_length']} frames; occlusion "
        f"when a nearer vehicle covers > {sim['occlusion_overlap']:g} of the box |",
        "", "All parameters are in `results.json` (`protocol.simulation`).", "",
    ]


def protocol_lines(p: dict) -> list[str]:
    pr = p["protocol"]
    if pr["n_inner"] > 0:
        cv = (f"nested {pr['n_outer']} x {pr['n_inner']} cross-validation (grouped by scene, "
              "stratified by type) through `pystanfldcrf.evaluation.run_nested_cv`, the "
              "setting of each outer fold selected by mt over [2, -0.5] s on the pooled inner "
              "validation predictions, then refitted on the outer training part; FLDCRF grid "
              + ", ".join(f"{s['n_layers']}/{s['n_states']}" for s in pr["grids"]["fldcrf"])
              + " (layers / hidden states per label)")
        if "lstm" in pr["grids"]:
            cv += ("; LSTM grid " + ", ".join(f"{s['hidden_size']} units x {s['epochs']} "
                                             f"epochs" for s in pr["grids"]["lstm"])
                   + " with checkpoints every "
                   f"{pr['grids']['lstm'][0].get('eval_every', '-')} epochs as variants")
    else:
        s = pr["grids"]["fldcrf"][0]
        cv = (f"{pr['n_outer']}-fold cross-validation (grouped by scene, stratified by type; "
              "the protocol's single-setting mode), one fixed FLDCRF setting "
              f"{s['n_layers']}/{s['n_states']} for every system, nothing selected")
    return ["## Protocol", "",
            f"Training labels with pred_ahead = {pr['pred_ahead_frames']} frames "
            f"({pr['pred_ahead_frames'] / 15:.1f} s: stopping sequences are not-crossing from "
            "then on); " + cv + f"; FLDCRF prior variance sigma2 = {pr['sigma2']}"
            + (f", transition weights {pr['transition_sigma2']:g} (chosen on the inner "
               "cross-validation before this run: `reports/simulated/studies/diagnostics.md`)"
               if pr.get("transition_sigma2") is not None else "")
            + ". Every sequence is predicted "
            "online (filtered probabilities) by a model that never saw it. Systems: "
            + ", ".join(p["systems"]) + " (the same feature tables).", ""]


def lead_lines(p: dict) -> list[str]:
    a = p["analysis"]
    lvl = int(ACCURACY_LEVEL)
    lines = ["## When is stopping predicted?", "",
             "Lead time of a stopping sequence: how long before the stopping instant the online "
             "prediction turned to not-crossing for good. `acc >= 70 % from`: the earliest time "
             "from which the stopping accuracy curve stays at or above 70 % up to the stopping "
             "instant (`pystanfldcrf.evaluation.lead_time`); `P > 0.6 from`: where the mean "
             "stopping probability stays above 0.6 (points with at least 3 sequences). Positive "
             "vehicle context: ncl >= 0 or ncr >= 0 in at least "
             f"{POSITIVE_CONTEXT_FRACTION:.0%} of the frames of the 2 s before the stopping "
             f"instant ({len(a['positive_context_ids'])} of {p['counts']['stopping']} stopping "
             "sequences).", "",
             f"| system | predicted | mean lead (s) | median lead (s) | acc >= {lvl} % from (s), "
             f"all / positive | P > 0.6 from (s), all / positive | train s / fold | "
             "inference us / frame |",
             "|---|---|---|---|---|---|---|---|"]
    for name, e in p["systems"].items():
        s = a["systems"][name]
        ld = s["stopping_lead"]
        lines.append(
            f"| {name} | {ld['predicted']}/{ld['n']} | {fmt(ld['mean_s'], 2)} | "
            f"{fmt(ld['median_s'], 2)} | {fmt(s[f'accuracy_{lvl}_from_s_all'], 2)} / "
            f"{fmt(s[f'accuracy_{lvl}_from_s_positive_context'], 2)} | "
            f"{fmt(s['p_stop_06_from_s_all'], 2)} / "
            f"{fmt(s['p_stop_06_from_s_positive_context'], 2)} | "
            f"{fmt(e['train_seconds'], 1)} | {fmt(e['infer_us_per_frame'], 1)} |")
    lines += ["", "Paired differences of lead time over the same stopping sequences "
              "(positive = the first system predicts stopping earlier; a sequence never "
              "predicted counts as -1.5 s; percentile bootstrap 95% interval over sequences, "
              "2,000 resamples):", "",
              "| comparison | sequences | n | mean (s) | median (s) | 95% CI (s) | "
              "earlier / same / later |", "|---|---|---|---|---|---|---|"]
    same = len(a["positive_context_ids"]) == p["counts"]["stopping"]
    for label, key in (("all stopping", "comparisons_stopping_lead"),
                       ("positive context", "comparisons_stopping_lead_positive_context")):
        if same and label == "positive context":
            continue
        for k, c in a[key].items():
            lines.append(f"| {k} | {label} | {c['n']} | {fmt(c['mean_s'], 2)} | "
                         f"{fmt(c['median_s'], 2)} | {_ci(c)} | {c['earlier']} / {c['same']} "
                         f"/ {c['later']} |")
    if same:
        lines += ["", "Every stopping sequence has positive vehicle context (the two cameras "
                  "see about 100 m of each lane), so that subset is the whole set."]
    lines += ["", "Split by the lane of the vehicle that made the pedestrian stop (smallest "
              "safety margin at the decision; simulator ground truth, diagnostics only):",
              "", "| comparison | subset | n | mean (s) | 95% CI (s) |", "|---|---|---|---|---|"]
    for k, parts in a["comparisons_stopping_lead_by_lane"].items():
        for label, c in parts.items():
            lines.append(f"| {k} | {label} | {c['n']} | {fmt(c['mean_s'], 2)} | {_ci(c)} |")
    if a["window_differences"]:
        lines += ["", "Paired bootstrap of window accuracy (percentage points, a - b; "
                  "`pystanfldcrf.evaluation.compare`, sequences resampled within type):", "",
                  "| a vs b | window | pooled | balanced |", "|---|---|---|---|"]
        for k, per in a["window_differences"].items():
            for w, d in per.items():
                pooled, bal = d["pooled"], d["balanced"]
                lines.append(f"| {k} | {w} | {pooled['observed']:+.1f} [{pooled['low']:+.1f}, "
                             f"{pooled['high']:+.1f}] | {bal['observed']:+.1f} "
                             f"[{bal['low']:+.1f}, {bal['high']:+.1f}] |")
    lines += ["", "![lead times](lead_times.png)", ""]
    return lines


def curve_lines(p: dict) -> list[str]:
    lines = ["## Curves", "", "Stopping: mean probability of not-crossing (+- one sd) and "
             "accuracy vs time before the stopping instant, all stopping sequences (left) and "
             "those with positive vehicle context (right); dotted: pred_ahead of the mt "
             "window (1.33 s), dashed: 2 s.", "", "![stopping curves](stopping_curves.png)",
             "", "Crossing accuracy and probability, and the overall accuracy (crossing + "
             "stopping pooled) vs time before the event:", "",
             "![crossing and overall curves](crossing_overall_curves.png)", "",
             "## Accuracy (%) per prediction window (seconds before the event)", "",
             *window_lines(p["systems"]), ""]
    return lines


def sequence_lines(p: dict) -> list[str]:
    lines = ["## Per-sequence outputs and failed cases", "",
             "Every sequence's P(not-crossing) vs time; red: failed cases (accuracy below 50 % "
             "in the second after the event, `pystanfldcrf.evaluation.plots.failed_sequences`)."
             , "", "| system | failed crossing | failed stopping |", "|---|---|---|"]
    for name in p["systems"]:
        f = p["analysis"]["systems"][name]["failed"]
        lines.append(f"| {name} | {len(f['crossing'])}: {', '.join(f['crossing']) or '-'} | "
                     f"{len(f['stopping'])}: {', '.join(f['stopping']) or '-'} |")
    lines.append("")
    for name, fig in p.get("sequence_figures", {}).items():
        lines += [f"![{name} per sequence]({fig})", ""]
    return lines


def selection_lines(p: dict) -> list[str]:
    if p["protocol"]["n_inner"] == 0:
        return []
    lines = ["## Model selection (inner folds)", "",
             "| system | selected per outer fold | mean best inner mt | best 1-layer | "
             "best 2-layer |", "|---|---|---|---|---|"]
    for name in p["systems"]:
        s = p["analysis"]["systems"][name]["selection"]
        sel = "; ".join(f"{_setting_text(k)} x{v}" for k, v in s["counts"].items())
        lines.append(f"| {name} | {sel} | {fmt(s['mean_best_inner_mt'], 4)} | "
                     f"{fmt(s.get('mean_best_inner_mt_1_layer'), 4)} | "
                     f"{fmt(s.get('mean_best_inner_mt_2_layer'), 4)} |")
    return lines + [""]


def _setting_text(key: str) -> str:
    """'{"n_layers": 2, "n_states": 1}' -> '2/1'; other settings as compact text (with the
    checkpoint variant that follows the JSON, if any)."""
    import json

    end = key.rfind("}") + 1
    try:
        d = json.loads(key[:end])
    except ValueError:
        return key
    rest = key[end:].strip()
    if set(d) == {"n_layers", "n_states"}:
        return f"{d['n_layers']}/{d['n_states']}"
    text = ",".join(f"{k}={v}" for k, v in d.items())
    return f"{text} {rest}".strip()


def probe_lines(p: dict) -> list[str]:
    probe = p["protocol"]["outcome_probe_accuracy"]
    groups = [g for g in next(iter(probe.values())) if g != "true_margin"]
    names = {"ntu": "merged context (ncl, ncr, nclf, ncrf)",
             "camera A": "camera A's ncl, ncr", "camera B": "camera B's ncl, ncr",
             "mtn": "motion (27)",
             "vta": "beyond the paper: approaching vehicles + times to arrival (6)",
             "true approaching": "true approaching vehicles (4 numbers, ground truth)"}
    lines = ["## How much does one frame of context tell?", "",
             "Cross-validated accuracy (%) of a ridge logistic regression telling the stopping "
             "from the crossing pedestrians from the features of a single frame, some time "
             "before the event (chance 50 %): the merged vehicle context, each camera's own "
             "nearest distances (same definition, one camera), the motion features, and two "
             "ceilings for diagnosis, never model inputs: the same four numbers computed "
             "from the simulator's state for the *approaching* vehicles only (distance, "
             "m/s), and the true safety margin at the decision (what the behaviour rule "
             "thresholds).", "",
             "| seconds before the event | " + " | ".join(names.get(g, g) for g in groups)
             + " | true margin |", "|---|" + "---|" * (len(groups) + 1)]
    for t_before, row in probe.items():
        lines.append(f"| {t_before} | " + " | ".join(fmt(row[g]) for g in groups)
                     + f" | {fmt(row['true_margin'])} |")
    lines += ["", "What the paper's four numbers cannot carry, whatever the cameras see: the "
              "direction of travel (ncl / ncr are the nearest vehicle on each side, "
              "approaching or already past: in the 2 s before the event it approaches in "
              "about half of the frames, `reports/simulated/studies/diagnostics.md`), the speed in "
              "m/s (the flow magnitude in pixels per frame falls with the distance: rank "
              "correlation with the distance about -0.9), the lane (a vehicle in the far "
              "lane matters later than one in the near lane) and the second-nearest "
              "vehicle. The rule the pedestrians follow thresholds a time margin that needs "
              "all of these; the approaching vehicles' times to arrival (beyond the paper) "
              "carry part of it.",
              ""]
    return lines


def report_markdown(p: dict) -> str:
    """The whole report."""
    pr = p["protocol"]
    missing = [n for n in pr["systems_planned"] if n not in p["systems"]]
    head = [
        f"# {pr['title']}", "",
        f"Generated by `{pr['command']}` in {pr['wall_seconds'] / 60:.1f} min on "
        f"{pr['machine']['cpus']} CPUs ({pr['machine']['platform']}, --jobs {pr['jobs']}; "
        "load average 1/5/15 min at the end "
        + "/".join(f"{v:.1f}" for v in pr["machine"].get("load_average_1_5_15", []))
        + ": on a shared machine times are indicative); every number below is in "
        "`results.json`.", ""]
    runs = pr["system_runs"]
    if runs:
        total = sum(p["systems"][n]["wall_seconds"] for n in runs)
        head += ["Wall time of each system's cross-validation (its run's command and date in "
                 "`systems/`): " + "; ".join(
                     f"{n} {p['systems'][n]['wall_seconds'] / 60:.1f} min (--jobs "
                     f"{r.get('jobs', '?')}, {r.get('date_utc', '?')} UTC"
                     f"{_cache_text(r, p['systems'][n])})"
                     for n, r in runs.items()) + f"; {total / 60:.1f} min in all.", ""]
        if any(r.get("fits_from_cache") for r in runs.values()):
            head += ["Fits read from the fit cache (`pystanfldcrf.experiments.ntu_sim.fitcache`, "
                     "under "
                     "the build cache's `fits/`) were made by an earlier run: those systems' "
                     "times are not the time their fits take (move the cache's `fits/` "
                     "aside to time them).", ""]
    if missing:
        head += [f"**Incomplete run:** not yet run: {', '.join(missing)} (`--resume` "
                 "finishes it).", ""]
    if any(r.get("reused") for r in pr["system_runs"].values()):
        head += ["Systems reused from earlier runs (`--resume`): " + ", ".join(
            f"{n} ({r['date_utc']} UTC)" for n, r in pr["system_runs"].items()
            if r.get("reused")) + ".", ""]
    tail = ["## Reading", "",
            "Here the pedestrians' decisions are *made* from the approaching vehicles, so "
            "vehicle context carries information by construction; what this measures is "
            "whether that information survives the cameras (pixel boxes, depth lines, optical "
            "flow), the paper's four context numbers and the model, and how much earlier it "
            "lets the model predict stopping. It says nothing about how real pedestrians weigh "
            "traffic.", "",
            f"Simulation + rendering + features: {pr['simulate_features_seconds']:.0f} s; Stan "
            f"compile (cached after the first run): {pr['stan_compile_seconds']:.0f} s; total "
            f"{pr['wall_seconds']:.0f} s.", ""]
    return "\n".join([f"# {pr['title']}", "", *at_a_glance(p), *head[2:], *verdict(p),
                      *paper_lines(p), *setup_lines(p),
                      *protocol_lines(p), *lead_lines(p), *curve_lines(p), *sequence_lines(p),
                      *selection_lines(p), *probe_lines(p), *tail])


__all__ = ["fmt", "report_markdown", "window_lines"]
