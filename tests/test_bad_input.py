"""Bad input, table-driven, over the public API and every CLI command.

Each case feeds one bad input (or one edge case that must work) to FLDCRF,
MultiLabelFLDCRF, LSTMClassifier, pystanfldcrf.features, toolchain.compile or a CLI
command and asserts: the exception type or exit status, that the message names the field,
column, row or file at fault (a regular expression per case), that no traceback reaches
the user of the CLI, and that no output file (or temporary file) exists afterwards.
`python benchmarks/reliability.py` runs this file and writes reports/reliability.md from
the properties each case records.
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from pystanfldcrf import FLDCRF, toolchain
from pystanfldcrf.cli import main
from pystanfldcrf.model import ConvergenceWarning
from pystanfldcrf.multilabel import MultiLabelFLDCRF


# ----------------------------------------------------------------------------- data
def _X(n: int = 4, T: int = 6, D: int = 2, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(T, D)) + np.r_[np.zeros(T // 2), np.ones(T - T // 2)][:, None]
            for _ in range(n)]


def _y(n: int = 4, T: int = 6) -> list[np.ndarray]:
    return [np.r_[np.zeros(T // 2, int), np.ones(T - T // 2, int)] for _ in range(n)]


def _with(arrays: list[np.ndarray], i: int, row: int, col: int, value: Any) -> list:
    out = [a.astype(float).copy() for a in arrays]
    out[i][row, col] = value
    return out


def table(n_seq: int = 4, T: int = 8, *, events: bool = False) -> pd.DataFrame:
    """A per-frame table: seq, frame, label, f_0, f_1 (and type, event_frame)."""
    rng = np.random.default_rng(3)
    rows = []
    for s in range(n_seq):
        for t in range(T):
            label = int(t >= T // 2) if s % 2 == 0 else int(t < T // 2)
            row = {"seq": f"s{s}", "frame": t, "label": label,
                   "f_0": rng.normal() + 2 * label, "f_1": rng.normal()}
            if events:
                row["type"] = "crossing" if s % 2 == 0 else "stopping"
                row["event_frame"] = T // 2
            rows.append(row)
    return pd.DataFrame(rows)


BOXES = np.column_stack([np.arange(20) * 2.0, np.full(20, 100.0), np.arange(20) * 2.0 + 40,
                         np.full(20, 200.0)])


@dataclass
class Ctx:
    """What a case may use: its own folder, and (when it asks) a fitted model / file."""

    tmp: Path
    fitted: FLDCRF | None = None
    model_file: Path | None = None
    lstm: Any = None

    def csv(self, df: pd.DataFrame, name: str = "t.csv") -> str:
        path = self.tmp / name
        df.to_csv(path, index=False)
        return str(path)

    def text(self, name: str, content: str | bytes) -> str:
        path = self.tmp / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        return str(path)

    def model_doc(self) -> dict:
        return json.loads(self.model_file.read_text())

    def model_variant(self, edit: Callable[[dict], Any], name: str = "m2.json") -> str:
        doc = self.model_doc()
        edit(doc)
        return self.text(name, json.dumps(doc))


@dataclass(frozen=True)
class Case:
    id: str
    target: str                       # what is exercised ("FLDCRF.fit", "cli fit", ...)
    call: Callable[[Ctx], Any]        # API: does the call; CLI: returns argv
    expect: type | int | None         # exception type / exit status / None = must work
    match: str = ""                   # regex the message must match
    outputs: tuple[str, ...] = ()     # files/folders (in the case folder) that must not exist
    needs: tuple[str, ...] = ()       # "fitted", "lstm", "compiler"
    check: Callable[[Ctx, Any], None] | None = None   # for cases that must work


def _drop(key):
    def edit(doc):
        del doc[key]
    return edit


def _set(key, value):
    def edit(doc):
        doc[key] = value
    return edit


def _cut_params(doc):
    doc["params"]["emission"] = doc["params"]["emission"][:-1]


def _nan_mean(doc):
    doc["mean"][0] = None


def _reverse_rows(df):
    return df.iloc[::-1].reset_index(drop=True)


def _bad_cell(df, row, col, value):
    df = df.copy()
    df[col] = df[col].astype(object)
    df.loc[row, col] = value
    return df


def _check_length_one(ctx: Ctx, result: Any) -> None:
    (p,) = result
    assert p.shape == (1, 2) and np.allclose(p.sum(axis=1), 1.0)


def _check_fitted_with_length_one(ctx: Ctx, result: Any) -> None:
    assert np.isfinite(ctx.fitted.objective_)
    assert ctx.fitted.predict_proba([np.zeros((1, 2))])[0].shape == (1, 2)


def _check_sorted_predictions(ctx: Ctx, rc: Any) -> None:
    a = pd.read_csv(ctx.tmp / "rev.csv")
    main(["predict", str(ctx.model_file), ctx.csv(table(), "sorted_in.csv"), "-o",
          str(ctx.tmp / "sorted.csv")])
    b = pd.read_csv(ctx.tmp / "sorted.csv")
    key = ["seq", "frame"]
    pd.testing.assert_frame_equal(a.sort_values(key).reset_index(drop=True),
                                  b.sort_values(key).reset_index(drop=True))


def _check_track(ctx: Ctx, result: Any) -> None:
    assert len(result) == 1 and result["frame"].tolist() == [0]


def _fit_one_iteration(ctx: Ctx) -> Any:
    """What a user who refuses unconverged fits in Python does: ConvergenceWarning as error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        return FLDCRF(n_layers=1, n_states=2, max_iter=1).fit(_X(), _y())


BROKEN_STAN = "parameters { real mu }\nmodel { mu ~ normal(0, 1); }\n"


def _compile_broken(ctx: Ctx) -> Any:
    prog = ctx.tmp / "broken_prog.stan"
    prog.write_text(BROKEN_STAN)
    return toolchain.compile(prog)


def _compile_missing_include(ctx: Ctx) -> Any:
    prog = ctx.tmp / "needs_include.stan"
    prog.write_text("functions {\n#include nothere.stanfunctions\n}\nparameters { real x; }\n"
                    "model { x ~ normal(0, 1); }\n")
    return toolchain.compile(prog)


def _features(**kw):
    from pystanfldcrf.features import track_features

    def call(ctx):
        boxes = kw.pop("boxes", BOXES)
        return track_features(boxes, **kw)
    return call


def _lstm_fit(X, y, **kw):
    def call(ctx):
        from pystanfldcrf.baselines import LSTMClassifier
        return LSTMClassifier(epochs=2, eval_every=1, **kw).fit(X, y)
    return call


MODEL_OUT = ("model.json",)
PRED_OUT = ("pred.csv",)
F = ["--prefix", "f_", "--layers", "1", "--states", "1"]


def _fit(ctx, df, *extra):
    return ["fit", ctx.csv(df), *F, *extra, "-o", str(ctx.tmp / "model.json")]


def _predict(ctx, model, df, *extra, out="pred.csv"):
    return ["predict", model, ctx.csv(df), *extra, "-o", str(ctx.tmp / out)]


CASES: list[Case] = [
    # ------------------------------------------------------------- FLDCRF: features
    Case("nan feature", "FLDCRF.fit", lambda c: FLDCRF().fit(_with(_X(), 1, 2, 1, np.nan), _y()),
         ValueError, r"X\[1\] has a non-finite value \(nan\) at frame 2, feature 1"),
    Case("inf feature", "FLDCRF.fit", lambda c: FLDCRF().fit(_with(_X(), 0, 0, 0, np.inf), _y()),
         ValueError, r"X\[0\] has a non-finite value \(inf\) at frame 0, feature 0"),
    Case("non-numeric feature", "FLDCRF.fit",
         lambda c: FLDCRF().fit([np.array([["a", "b"]] * 6)] + _X(3), _y()),
         ValueError, r"X\[0\] is not a numeric array"),
    Case("no sequences", "FLDCRF.fit", lambda c: FLDCRF().fit([], []), ValueError,
         r"X has no sequences"),
    Case("zero-length sequence", "FLDCRF.fit",
         lambda c: FLDCRF().fit(_X(2) + [np.zeros((0, 2))], _y(2) + [np.zeros(0, int)]),
         ValueError, r"X\[2\] is an empty sequence \(0 frames\)"),
    Case("zero in lengths", "FLDCRF.fit",
         lambda c: FLDCRF().fit(np.concatenate(_X(2)), np.concatenate(_y(2)),
                                lengths=[12, 0]), ValueError, r"lengths\[1\] = 0"),
    Case("lengths do not add up", "FLDCRF.fit",
         lambda c: FLDCRF().fit(np.concatenate(_X(2)), np.concatenate(_y(2)),
                                lengths=[6, 5]), ValueError, r"lengths sum to 11 .* 12 frames"),
    Case("feature count differs between sequences", "FLDCRF.fit",
         lambda c: FLDCRF().fit(_X(1) + _X(1, D=3), _y(2)), ValueError,
         r"X\[1\] has 3 features but X\[0\] has 2"),
    # --------------------------------------------------------------- FLDCRF: labels
    Case("single class in training", "FLDCRF.fit",
         lambda c: FLDCRF().fit(_X(), [np.zeros(6, int)] * 4), ValueError,
         r"y has 1 distinct label\(s\) \(\[0\]\)"),
    Case("label count differs from frames", "FLDCRF.fit",
         lambda c: FLDCRF().fit(_X(), [np.zeros(5, int)] + _y(3)), ValueError,
         r"y\[0\] has 5 labels but X\[0\] has 6 frames"),
    Case("labels of mixed types", "FLDCRF.fit",
         lambda c: FLDCRF().fit(_X(), [np.array(["a", 1, 0, 1, 0, 1], dtype=object)] + _y(3)),
         ValueError, r"y\[0\] has labels of mixed types"),
    Case("nan label", "FLDCRF.fit",
         lambda c: FLDCRF().fit(_X(), [np.array([0, 1, np.nan, 1, 0, 1])] + _y(3)),
         ValueError, r"y\[0\] contains a non-finite label"),
    Case("probabilities as labels", "FLDCRF.fit",
         lambda c: FLDCRF().fit(_X(), [np.array([0, 1, 0.5, 1, 0, 1])] + _y(3)),
         ValueError, r"y\[0\] looks continuous \(label 0\.5\)"),
    Case("label sequences vs sequences", "FLDCRF.fit", lambda c: FLDCRF().fit(_X(), _y(3)),
         ValueError, r"y has 3 label sequences but X has 4"),
    # ------------------------------------------------------------- FLDCRF: settings
    Case("0 layers", "FLDCRF.fit", lambda c: FLDCRF(n_layers=0).fit(_X(), _y()), ValueError,
         r"n_layers must be an integer >= 1, got 0"),
    Case("fractional layers", "FLDCRF.fit", lambda c: FLDCRF(n_layers=1.5).fit(_X(), _y()),
         ValueError, r"n_layers must be an integer >= 1, got 1\.5"),
    Case("0 states", "FLDCRF.fit", lambda c: FLDCRF(n_states=0).fit(_X(), _y()), ValueError,
         r"n_states must be >= 1 per layer, got \(0, 0\)"),
    Case("states per layer vs layers", "FLDCRF.fit",
         lambda c: FLDCRF(n_layers=2, n_states=[1, 2, 3]).fit(_X(), _y()), ValueError,
         r"n_states has 3 entries but n_layers=2"),
    Case("sigma2 = 0", "FLDCRF.fit", lambda c: FLDCRF(sigma2=0).fit(_X(), _y()), ValueError,
         r"sigma2\['emission'\] must be a positive finite number, got 0\.0"),
    Case("sigma2 < 0", "FLDCRF.fit", lambda c: FLDCRF(sigma2=-1.0).fit(_X(), _y()), ValueError,
         r"sigma2\['emission'\] must be a positive"),
    Case("sigma2 group = 0", "FLDCRF.fit",
         lambda c: FLDCRF(sigma2={"transition": 0.0}).fit(_X(), _y()), ValueError,
         r"sigma2\['transition'\] must be a positive"),
    Case("sigma2 not a number", "FLDCRF.fit", lambda c: FLDCRF(sigma2="big").fit(_X(), _y()),
         ValueError, r"sigma2\['emission'\] must be a positive finite number, got 'big'"),
    Case("sigma2 unknown group", "FLDCRF.fit",
         lambda c: FLDCRF(sigma2={"emision": 1.0}).fit(_X(), _y()), ValueError,
         r"sigma2 has unknown parameter groups \['emision'\]"),
    Case("negative tol_rel_grad", "FLDCRF.fit",
         lambda c: FLDCRF(tol_rel_grad=-1.0).fit(_X(), _y()), ValueError,
         r"tol_rel_grad must be a positive finite number"),
    Case("zero tol_rel_obj", "FLDCRF.fit", lambda c: FLDCRF(tol_rel_obj=0).fit(_X(), _y()),
         ValueError, r"tol_rel_obj must be a positive finite number"),
    Case("unknown algorithm", "FLDCRF.fit", lambda c: FLDCRF(algorithm="adam").fit(_X(), _y()),
         ValueError, r"algorithm must be one of \('bfgs', 'lbfgs'\), got 'adam'"),
    Case("unknown partition", "FLDCRF.fit",
         lambda c: FLDCRF(partition="bogus").fit(_X(), _y()), ValueError,
         r"partition must be one of .* got 'bogus'"),
    Case("0 restarts", "FLDCRF.fit", lambda c: FLDCRF(n_restarts=0).fit(_X(), _y()),
         ValueError, r"n_restarts must be an integer >= 1"),
    Case("0 iterations", "FLDCRF.fit", lambda c: FLDCRF(max_iter=0).fit(_X(), _y()),
         ValueError, r"max_iter must be an integer >= 1"),
    Case("grainsize 0", "FLDCRF.fit", lambda c: FLDCRF(grainsize=0).fit(_X(), _y()),
         ValueError, r"grainsize must be an integer >= 1"),
    Case("init_scale 0", "FLDCRF.fit", lambda c: FLDCRF(init_scale=0).fit(_X(), _y()),
         ValueError, r"init_scale must be a positive finite number"),
    Case("layer input column out of range", "FLDCRF.fit",
         lambda c: FLDCRF(n_layers=1, layer_inputs=[[5]]).fit(_X(), _y()), ValueError,
         r"layer_inputs\[0\] has a column outside 0\.\.1"),
    Case("unknown fit method", "FLDCRF.fit",
         lambda c: FLDCRF().fit(_X(), _y(), method="annealing"), ValueError,
         r"method must be 'optimize' or 'sample'.*'annealing'"),
    Case("optimizer stops early (warnings as errors)", "FLDCRF.fit", _fit_one_iteration,
         ConvergenceWarning, r"FLDCRF optimizer did not converge \(best of 1 start\(s\)\): "
         r"Maximum number of iterations hit", needs=("compiler",)),
    # ------------------------------------------------------ FLDCRF: fitted model
    Case("length-1 sequence in training", "FLDCRF.fit", lambda c: None, None,
         needs=("fitted",), check=_check_fitted_with_length_one),
    Case("length-1 sequence at prediction", "FLDCRF.predict_proba",
         lambda c: c.fitted.predict_proba([np.zeros((1, 2))]), None, needs=("fitted",),
         check=_check_length_one),
    Case("feature count: model vs data", "FLDCRF.predict_proba",
         lambda c: c.fitted.predict_proba(_X(1, D=3)), ValueError,
         r"X has 3 features, the model was trained on 2", needs=("fitted",)),
    Case("nan feature at prediction", "FLDCRF.predict_proba",
         lambda c: c.fitted.predict_proba(_with(_X(2), 1, 4, 0, np.nan)), ValueError,
         r"X\[1\] has a non-finite value \(nan\) at frame 4, feature 0", needs=("fitted",)),
    Case("zero-length sequence at prediction", "FLDCRF.decode",
         lambda c: c.fitted.decode([np.zeros((0, 2))]), ValueError,
         r"X\[0\] is an empty sequence", needs=("fitted",)),
    Case("class never seen in training", "FLDCRF.score",
         lambda c: c.fitted.score(_X(), [np.array([0, 0, 7, 1, 1, 1])] + _y(3)), ValueError,
         r"y\[0\] has labels not seen in training: \[7\] \(known: \[0, 1\]\)",
         needs=("fitted",)),
    Case("unknown inference mode", "FLDCRF.predict_proba",
         lambda c: c.fitted.predict_proba(_X(1), mode="online"), ValueError,
         r"mode must be one of \('filter', 'smooth'\), got 'online'", needs=("fitted",)),
    Case("predict before fit", "FLDCRF.predict_proba", lambda c: FLDCRF().predict_proba(_X(1)),
         RuntimeError, r"not fitted yet"),
    # ------------------------------------------------------------- model files (API)
    Case("truncated model file", "FLDCRF.load",
         lambda c: FLDCRF.load(c.text("m.json", c.model_file.read_text()[:150])), ValueError,
         r"m\.json: not an FLDCRF model file \(truncated or not JSON", needs=("fitted",)),
    Case("binary (corrupt) model file", "FLDCRF.load",
         lambda c: FLDCRF.load(c.text("m.json", b"\x89PNG\xff\xfe\x00\x01")), ValueError,
         r"m\.json: not an FLDCRF model file \(not UTF-8"),
    Case("foreign JSON model file", "FLDCRF.load",
         lambda c: FLDCRF.load(c.text("m.json", '{"format": "sklearn.pipeline"}')),
         ValueError, r"m\.json: not an FLDCRF model file \(format 'sklearn\.pipeline'"),
    Case("JSON list as model file", "FLDCRF.load",
         lambda c: FLDCRF.load(c.text("m.json", "[1, 2, 3]")), ValueError,
         r"m\.json: not an FLDCRF model file \(format 'list'"),
    Case("newer-version model file", "FLDCRF.load",
         lambda c: FLDCRF.load(c.model_variant(_set("version", 99))), ValueError,
         r"m2\.json: model file version 99 was written by a newer pystanfldcrf",
         needs=("fitted",)),
    Case("model file without params", "FLDCRF.load",
         lambda c: FLDCRF.load(c.model_variant(_drop("params"))), ValueError,
         r"m2\.json: damaged FLDCRF model file: field 'params' is missing", needs=("fitted",)),
    Case("model file with a short parameter vector", "FLDCRF.load",
         lambda c: FLDCRF.load(c.model_variant(_cut_params)), ValueError,
         r"m2\.json: damaged FLDCRF model file: field 'params': emission has \d+ values",
         needs=("fitted",)),
    Case("model file with a missing mean", "FLDCRF.load",
         lambda c: FLDCRF.load(c.model_variant(_nan_mean)), ValueError,
         r"m2\.json: damaged FLDCRF model file: field 'mean'", needs=("fitted",)),
    Case("model file with impossible settings", "FLDCRF.load",
         lambda c: FLDCRF.load(c.model_variant(
             lambda d: d["settings"].update(sigma2=-1.0))), ValueError,
         r"m2\.json: damaged FLDCRF model file: field 'settings': sigma2", needs=("fitted",)),
    Case("missing model file", "FLDCRF.load", lambda c: FLDCRF.load(c.tmp / "none.json"),
         FileNotFoundError, r"none\.json"),
    # ------------------------------------------------------------------ multi-label
    Case("label columns vs layers", "MultiLabelFLDCRF.fit",
         lambda c: MultiLabelFLDCRF(n_layers=3).fit(_X(), [np.c_[v, v] for v in _y()]),
         ValueError, r"y\[0\] must have shape \(frames, 3\) \(one label column per layer\)"),
    Case("single class in one layer", "MultiLabelFLDCRF.fit",
         lambda c: MultiLabelFLDCRF(n_layers=2).fit(_X(), [np.c_[v, 0 * v] for v in _y()]),
         ValueError, r"y column 1 \(layer 1\) has 1 distinct label"),
    Case("nan feature (multi-label)", "MultiLabelFLDCRF.fit",
         lambda c: MultiLabelFLDCRF(n_layers=2).fit(_with(_X(), 3, 5, 1, np.nan),
                                                     [np.c_[v, v] for v in _y()]),
         ValueError, r"X\[3\] has a non-finite value \(nan\) at frame 5, feature 1"),
    Case("sigma2 = 0 (multi-label)", "MultiLabelFLDCRF.fit",
         lambda c: MultiLabelFLDCRF(n_layers=2, sigma2=0).fit(_X(), [np.c_[v, v] for v in _y()]),
         ValueError, r"sigma2\['emission'\] must be a positive"),
    Case("negative tolerance (multi-label)", "MultiLabelFLDCRF.fit",
         lambda c: MultiLabelFLDCRF(n_layers=2, tol_rel_grad=-5).fit(
             _X(), [np.c_[v, v] for v in _y()]), ValueError, r"tol_rel_grad must be a positive"),
    Case("unknown algorithm (multi-label)", "MultiLabelFLDCRF.fit",
         lambda c: MultiLabelFLDCRF(n_layers=2, algorithm="sgd").fit(
             _X(), [np.c_[v, v] for v in _y()]), ValueError, r"algorithm must be one of"),
    # ------------------------------------------------------------------------ LSTM
    Case("nan feature (LSTM)", "LSTMClassifier.fit",
         _lstm_fit(_with(_X(), 2, 1, 0, np.nan), _y()), ValueError,
         r"X\[2\] has a non-finite value \(nan\) at frame 1, feature 0", needs=("torch",)),
    Case("single class (LSTM)", "LSTMClassifier.fit",
         _lstm_fit(_X(), [np.ones(6, int)] * 4), ValueError,
         r"y needs at least 2 distinct labels, got \[1\]", needs=("torch",)),
    Case("0 hidden units (LSTM)", "LSTMClassifier.fit", _lstm_fit(_X(), _y(), hidden_size=0),
         ValueError, r"hidden_size must be a positive integer, got 0", needs=("torch",)),
    Case("negative learning rate (LSTM)", "LSTMClassifier.fit", _lstm_fit(_X(), _y(), lr=-1e-3),
         ValueError, r"lr must be positive", needs=("torch",)),
    Case("zero-length sequence (LSTM)", "LSTMClassifier.fit",
         _lstm_fit(_X(1) + [np.zeros((0, 2))], _y(1) + [np.zeros(0, int)]), ValueError,
         r"X\[1\] is an empty sequence", needs=("torch",)),
    Case("feature count: model vs data (LSTM)", "LSTMClassifier.predict_proba",
         lambda c: c.lstm.predict_proba(_X(1, D=5)), ValueError,
         r"X has 5 features, the model was trained on 2", needs=("lstm",)),
    Case("length-1 sequence (LSTM)", "LSTMClassifier.predict_proba",
         lambda c: c.lstm.predict_proba([np.zeros((1, 2))]), None, needs=("lstm",),
         check=_check_length_one),
    Case("corrupt LSTM file", "LSTMClassifier.load",
         lambda c: __import__("pystanfldcrf.baselines", fromlist=["x"]).LSTMClassifier.load(
             c.text("l.pt", b"not a torch file")), ValueError,
         r"l\.pt: not an LSTMClassifier file", needs=("torch",)),
    # -------------------------------------------------------------------- features
    Case("nan box", "features.track_features",
         _features(boxes=np.where(np.arange(80).reshape(20, 4) == 13, np.nan, BOXES)),
         ValueError, r"boxes: NaN or infinite coordinate in frame 3"),
    Case("box with x2 < x1", "features.track_features",
         _features(boxes=np.where(np.arange(80).reshape(20, 4) == 22, -5.0, BOXES)), ValueError,
         r"boxes: x2 <= x1 in frame 5"),
    Case("empty track", "features.track_features", _features(boxes=np.zeros((0, 4))),
         ValueError, r"boxes: empty track"),
    Case("non-numeric boxes", "features.track_features",
         _features(boxes=[["a", "b", "c", "d"]] * 5), ValueError,
         r"boxes: not a numeric \(T, 4\) array"),
    Case("boxes with 3 columns", "features.track_features", _features(boxes=BOXES[:, :3]),
         ValueError, r"boxes: expected a \(T, 4\) array .* got \(20, 3\)"),
    Case("duplicate frames", "features.track_features",
         _features(frame_ids=[0, 1, 1, *range(3, 20)]), ValueError,
         r"frame_ids: must increase .* row 2 has 1 after 1"),
    Case("unsorted frames", "features.track_features",
         _features(frame_ids=[0, 1, 3, 2, *range(4, 20)]), ValueError,
         r"frame_ids: must increase .* row 3 has 2 after 3"),
    Case("motion window 0", "features.track_features", _features(tau=0), ValueError,
         r"tau: expected an integer >= 2"),
    Case("unknown lateral-motion method", "features.track_features",
         _features(method="magic"), ValueError, r"method: expected one of .* got 'magic'"),
    Case("no observed frame", "features.track_features",
         _features(observed=np.zeros(20, bool)), ValueError, r"observed: no observed frame"),
    Case("length-1 track", "features.track_features", _features(boxes=BOXES[:1]), None,
         check=_check_track),
    # ------------------------------------------------------------------- toolchain
    Case("missing Stan file", "toolchain.compile",
         lambda c: toolchain.compile(c.tmp / "nowhere.stan"), FileNotFoundError,
         r"Stan file not found: .*nowhere\.stan"),
    Case("bad Stan file name", "toolchain.compile",
         lambda c: toolchain.compile(c.text("1-model.stan", "parameters { real x; }\n")),
         ValueError, r"1-model\.stan"),
    Case("Stan syntax error", "toolchain.compile", _compile_broken,
         toolchain.StanCompileError, r"(?s)broken_prog\.stan.*line 1", needs=("compiler",)),
    Case("missing #include", "toolchain.compile", _compile_missing_include,
         toolchain.StanCompileError, r"needs_include\.stan: included file not found: "
         r"nothere\.stanfunctions"),
    # ------------------------------------------------------------------- CLI: fit
    Case("nan feature cell", "cli fit", lambda c: _fit(c, _bad_cell(table(), 9, "f_1", np.nan)),
         1, r"t\.csv: feature column 'f_1' has 1 missing .* row 10 \(seq 's1', frame 1\)",
         MODEL_OUT),
    Case("inf feature cell", "cli fit", lambda c: _fit(c, _bad_cell(table(), 3, "f_0", np.inf)),
         1, r"feature column 'f_0' .* row 4 .* infinite", MODEL_OUT),
    Case("text in a feature column", "cli fit",
         lambda c: _fit(c, _bad_cell(table(), 5, "f_0", "fast")), 1,
         r"feature column 'f_0' is not numeric: row 6 \(seq 's0', frame 5\) holds 'fast'",
         MODEL_OUT),
    Case("header-only table", "cli fit", lambda c: _fit(c, table().iloc[:0]), 1,
         r"t\.csv' has no rows", MODEL_OUT),
    Case("missing label column", "cli fit", lambda c: _fit(c, table().drop(columns="label")),
         1, r"missing label column 'label' \(--label-col\)", MODEL_OUT),
    Case("misspelt --label-col", "cli fit", lambda c: _fit(c, table(), "--label-col", "lable"),
         1, r"missing label column 'lable' \(--label-col\)", MODEL_OUT),
    Case("misspelt --features", "cli fit",
         lambda c: ["fit", c.csv(table()), "--features", "f_0,f_9", "--layers", "1",
                    "--states", "1", "-o", str(c.tmp / "model.json")], 1,
         r"--features names column 'f_9'", MODEL_OUT),
    Case("misspelt --prefix", "cli fit",
         lambda c: ["fit", c.csv(table()), "--prefix", "g_", "-o", str(c.tmp / "model.json")],
         1, r"--prefix 'g_' matches no column", MODEL_OUT),
    Case("extra text column picked as feature", "cli fit",
         lambda c: ["fit", c.csv(table().assign(note="walking")), "--layers", "1", "--states",
                    "1", "-o", str(c.tmp / "model.json")], 1,
         r"feature column 'note' is not numeric: row 1", MODEL_OUT),
    Case("duplicate frame rows", "cli fit",
         lambda c: _fit(c, pd.concat([table(), table().iloc[[12]]])), 1,
         r"seq 's1' has frame 4 twice", MODEL_OUT),
    Case("text labels", "cli fit", lambda c: _fit(c, _bad_cell(table(), 2, "label", "cross")),
         1, r"label column 'label' \(--label-col\) is not numeric: row 3 .* 'cross'", MODEL_OUT),
    Case("fractional label", "cli fit", lambda c: _fit(c, _bad_cell(table(), 7, "label", 0.5)),
         1, r"label column 'label' \(--label-col\) must hold integers: row 8", MODEL_OUT),
    Case("empty sequence id", "cli fit", lambda c: _fit(c, _bad_cell(table(), 4, "seq", None)),
         1, r"seq column 'seq' \(--id-col\) is empty at row 5", MODEL_OUT),
    Case("fractional frame number", "cli fit",
         lambda c: _fit(c, _bad_cell(table(), 6, "frame", 6.5)), 1,
         r"frame column 'frame' \(--frame-col\) must hold integers: row 7", MODEL_OUT),
    Case("single class (CLI)", "cli fit", lambda c: _fit(c, table().assign(label=1)), 1,
         r"label column 'label' \(--label-col\) has only one", MODEL_OUT),
    Case("--layers 0", "cli fit", lambda c: _fit(c, table(), "--layers", "0"), 1,
         r"--layers 0: n_layers must be an integer >= 1, got 0", MODEL_OUT),
    Case("--states 0", "cli fit", lambda c: _fit(c, table(), "--states", "0"), 1,
         r"--states 0: n_states must be >= 1 per layer", MODEL_OUT),
    Case("--sigma2 0", "cli fit", lambda c: _fit(c, table(), "--sigma2", "0"), 1,
         r"--sigma2 0: sigma2\['emission'\] must be a positive finite number, got 0", MODEL_OUT),
    Case("--sigma2 negative group", "cli fit",
         lambda c: _fit(c, table(), "--sigma2", "emission=1,bias=-2"), 1,
         r"--sigma2 emission=1,bias=-2: sigma2\['bias'\] must be a positive finite number",
         MODEL_OUT),
    Case("--tol-rel-grad negative", "cli fit",
         lambda c: _fit(c, table(), "--tol-rel-grad", "-1"), 1,
         r"--tol-rel-grad -1: tol_rel_grad must be a positive finite number", MODEL_OUT),
    Case("--tol-rel-obj 0", "cli fit", lambda c: _fit(c, table(), "--tol-rel-obj", "0"), 1,
         r"--tol-rel-obj 0: tol_rel_obj must be a positive finite number", MODEL_OUT),
    Case("--algorithm unknown", "cli fit", lambda c: _fit(c, table(), "--algorithm", "adam"), 2,
         r"--algorithm: invalid choice: 'adam'", MODEL_OUT),
    Case("output folder missing", "cli fit",
         lambda c: ["fit", c.csv(table()), *F, "-o", str(c.tmp / "no" / "model.json")], 1,
         r"-o/--output .*: folder .*no' does not exist", ("no",)),
    Case("unknown table suffix", "cli fit",
         lambda c: ["fit", c.text("t.txt", "seq,frame\n"), *F, "-o", str(c.tmp / "model.json")],
         1, r"table '.*t\.txt': unknown table format '\.txt'", MODEL_OUT),
    Case("missing table", "cli fit",
         lambda c: ["fit", str(c.tmp / "none.csv"), *F, "-o", str(c.tmp / "model.json")], 1,
         r"table '.*none\.csv' does not exist", MODEL_OUT),
    Case("optimizer stops early, --require-converged", "cli fit",
         lambda c: _fit(c, table(), "--max-iter", "1", "--require-converged"), 1,
         r"(?s)did not converge.*--require-converged: .*model\.json not written", MODEL_OUT,
         needs=("compiler",)),
    # --------------------------------------------------------------- CLI: predict
    Case("missing model file (CLI)", "cli predict",
         lambda c: _predict(c, str(c.tmp / "none.json"), table()), 1,
         r"model file '.*none\.json' does not exist", PRED_OUT),
    Case("truncated model file (CLI)", "cli predict",
         lambda c: _predict(c, c.text("m.json", c.model_file.read_text()[:300]), table()), 1,
         r"m\.json: not an FLDCRF model file \(truncated", PRED_OUT, needs=("fitted",)),
    Case("corrupt model file (CLI)", "cli predict",
         lambda c: _predict(c, c.text("m.json", bytes(range(256))), table()), 1,
         r"m\.json: not an FLDCRF model file \(not UTF-8", PRED_OUT),
    Case("foreign model file (CLI)", "cli predict",
         lambda c: _predict(c, c.text("m.json", '{"format": "onnx", "version": 1}'), table()),
         1, r"m\.json: not an FLDCRF model file \(format 'onnx'", PRED_OUT),
    Case("newer-version model file (CLI)", "cli predict",
         lambda c: _predict(c, c.model_variant(_set("version", 2)), table()), 1,
         r"m2\.json: model file version 2 was written by a newer pystanfldcrf", PRED_OUT,
         needs=("fitted",)),
    Case("damaged model file (CLI)", "cli predict",
         lambda c: _predict(c, c.model_variant(_drop("scale")), table()), 1,
         r"m2\.json: damaged FLDCRF model file: field 'scale' is missing", PRED_OUT,
         needs=("fitted",)),
    Case("table lacks a trained feature", "cli predict",
         lambda c: _predict(c, str(c.model_file), table().drop(columns="f_1")), 1,
         r"missing feature column\(s\) \['f_1'\] that model .* was trained on", PRED_OUT,
         needs=("fitted",)),
    Case("feature count: model vs table", "cli predict",
         lambda c: _predict(c, str(c.model_file), table().assign(f_2=1.0), "--prefix", "f_"),
         1, r"3 feature column\(s\) selected but model .* was trained on 2", PRED_OUT,
         needs=("fitted",)),
    Case("nan feature at prediction (CLI)", "cli predict",
         lambda c: _predict(c, str(c.model_file), _bad_cell(table(), 0, "f_0", np.nan)), 1,
         r"feature column 'f_0' has 1 missing .* row 1 \(seq 's0', frame 0\)", PRED_OUT,
         needs=("fitted",)),
    Case("header-only table (predict)", "cli predict",
         lambda c: _predict(c, str(c.model_file), table().iloc[:0]), 1, r"has no rows",
         PRED_OUT, needs=("fitted",)),
    Case("unknown output suffix", "cli predict",
         lambda c: _predict(c, str(c.model_file), table(), out="pred.xlsx"), 1,
         r"-o/--output '.*pred\.xlsx': unknown table format '\.xlsx'", ("pred.xlsx",),
         needs=("fitted",)),
    Case("unsorted frames are sorted", "cli predict",
         lambda c: _predict(c, str(c.model_file), _reverse_rows(table()), out="rev.csv"), 0,
         needs=("fitted",), check=_check_sorted_predictions),
    # -------------------------------------------------------------- CLI: evaluate
    Case("unknown sequence type", "cli evaluate",
         lambda c: ["evaluate", str(c.model_file),
                    c.csv(table(events=True).replace({"type": {"stopping": "jumping"}})), "-o",
                    str(c.tmp / "ev")], 1,
         r"type column 'type' \(--type-col\) of seq 's1' is 'jumping'", ("ev",),
         needs=("fitted",)),
    Case("event frame not constant", "cli evaluate",
         lambda c: ["evaluate", str(c.model_file),
                    c.csv(_bad_cell(table(events=True), 3, "event_frame", 2)), "-o",
                    str(c.tmp / "ev")], 1,
         r"event column 'event_frame' \(--event-col\) must be constant within a sequence; "
         r"seq 's0'", ("ev",), needs=("fitted",)),
    Case("type column without event column", "cli evaluate",
         lambda c: ["evaluate", str(c.model_file),
                    c.csv(table(events=True).drop(columns="event_frame")), "-o",
                    str(c.tmp / "ev")], 1,
         r"missing event column 'event_frame' \(--event-col\)", ("ev",), needs=("fitted",)),
    Case("damaged model (evaluate)", "cli evaluate",
         lambda c: ["evaluate", c.text("m.json", "{"), c.csv(table(events=True)), "-o",
                    str(c.tmp / "ev")], 1, r"m\.json: not an FLDCRF model file", ("ev",)),
    Case("--fps 0", "cli evaluate",
         lambda c: ["evaluate", str(c.model_file), c.csv(table(events=True)), "--fps", "0",
                    "-o", str(c.tmp / "ev")], 1, r"--fps must be positive", ("ev",),
         needs=("fitted",)),
    # ------------------------------------------------------------- CLI: stan-data
    Case("nan feature (stan-data)", "cli stan-data",
         lambda c: ["stan-data", c.csv(_bad_cell(table(), 30, "f_0", np.nan)), "--prefix", "f_",
                    "-o", str(c.tmp / "data.json")], 1,
         r"feature column 'f_0' .* row 31 \(seq 's3', frame 6\)", ("data.json",)),
    Case("class never seen by the model (stan-data)", "cli stan-data",
         lambda c: ["stan-data", c.csv(_bad_cell(table(), 1, "label", 7)), "--model",
                    str(c.model_file), "-o", str(c.tmp / "data.json")], 1,
         r"t\.csv: label column .* has labels \[7\] that model .* was not trained on",
         ("data.json",), needs=("fitted",)),
    Case("single class (stan-data)", "cli stan-data",
         lambda c: ["stan-data", c.csv(table().assign(label=0)), "--prefix", "f_", "-o",
                    str(c.tmp / "data.json")], 1, r"has only one", ("data.json",)),
    # ------------------------------------------------------------- CLI: features
    Case("missing detections file", "cli features",
         lambda c: ["features", c.text("v.mp4", b""), "--detections", str(c.tmp / "none.txt"),
                    "-o", str(c.tmp / "feat.csv")], 1, r"detections .*none\.txt", ("feat.csv",)),
    Case("detections with too few columns", "cli features",
         lambda c: ["features", c.text("v.mp4", b""), "--detections",
                    c.text("det.txt", "1,1,10,20\n2,1,11,20\n"), "-o",
                    str(c.tmp / "feat.csv")], 1, r"detections .*det\.txt: expected columns",
         ("feat.csv",)),
    Case("non-numeric detection", "cli features",
         lambda c: ["features", c.text("v.mp4", b""), "--detections",
                    c.text("det.txt", "1,1,10,20,30,60,1,1\n2,1,x,20,30,60,1,1\n"), "-o",
                    str(c.tmp / "feat.csv")], 1, r"det\.txt: non-numeric value in row 2",
         ("feat.csv",)),
    Case("unreadable video", "cli features",
         lambda c: ["features", c.text("v.mp4", b"not a video"), "--detections",
                    c.text("det.txt", "1,1,10,20,30,60,1,1\n2,1,11,20,30,60,1,1\n"), "-o",
                    str(c.tmp / "feat.csv")], 1, r"v\.mp4", ("feat.csv",)),
    # ------------------------------------------------------------ CLI: toolchain
    Case("unknown program (toolchain --path)", "cli toolchain",
         lambda c: ["toolchain", "--path", "no_such_program"], 1,
         r"Stan program not found: no_such_program"),
    Case("program that fails to compile (toolchain --path)", "cli toolchain",
         lambda c: ["toolchain", "--path", c.text("bad_cli.stan", BROKEN_STAN)], 1,
         r"(?s)bad_cli\.stan.*line 1", needs=("compiler",)),
    # ----------------------------------------------------------------- CLI: demo
    Case("--jobs 0 (demo)", "cli demo",
         lambda c: ["demo", "--quick", "--jobs", "0", "--out", str(c.tmp / "demo")], 2,
         r"--jobs must be at least 1", ("demo",)),
    Case("output is a file (demo)", "cli demo",
         lambda c: ["demo", "--quick", "--out", c.text("demo_out", "x")], 1,
         r"--out '.*demo_out' exists and is not a folder"),
    # ------------------------------------------------------------ CLI: reproduce
    Case("missing JAAD folder", "cli reproduce",
         lambda c: ["reproduce", "jaad", "--quick", "--data", str(c.tmp / "nowhere"), "--out",
                    str(c.tmp / "rep")], 1, r"nowhere is not a JAAD folder", ("rep",)),
    Case("--jobs 0 (reproduce)", "cli reproduce",
         lambda c: ["reproduce", "jaad", "--quick", "--jobs", "0", "--out", str(c.tmp / "rep")],
         2, r"--jobs must be at least 1", ("rep",)),
    Case("unknown model family", "cli reproduce",
         lambda c: ["reproduce", "jaad", "--quick", "--data", str(c.jaad), "--models", "svm",
                    "--cache-dir", str(c.tmp / "cache"), "--out", str(c.tmp / "rep")], 1,
         r"unknown model family 'svm'", ("rep",), needs=("jaad",)),
    Case("unknown feature set", "cli reproduce",
         lambda c: ["reproduce", "jaad", "--quick", "--data", str(c.jaad), "--systems",
                    "mtn+xyz", "--cache-dir", str(c.tmp / "cache"), "--out",
                    str(c.tmp / "rep")], 1, r"mtn\+xyz", ("rep",), needs=("jaad",)),
    # ------------------------------------------------------------ CLI: benchmark
    Case("missing JAAD folder (benchmark)", "cli benchmark",
         lambda c: ["benchmark", "jaad-crossing", "--quick", "--data", str(c.tmp / "nowhere"),
                    "--out", str(c.tmp / "bench")], 1, r"nowhere is not a JAAD folder",
         ("bench",)),
    Case("--jobs 0 (benchmark)", "cli benchmark",
         lambda c: ["benchmark", "jaad-crossing", "--jobs", "0", "--out", str(c.tmp / "bench")],
         2, r"--jobs must be at least 1", ("bench",)),
    Case("unknown model (benchmark)", "cli benchmark",
         lambda c: ["benchmark", "jaad-crossing", "--quick", "--data", str(c.jaad), "--models",
                    "svm", "--cache-dir", str(c.tmp / "cache"), "--out", str(c.tmp / "bench")],
         1, r"unknown benchmark model 'svm'", ("bench",), needs=("jaad",)),
    Case("unknown input set (benchmark)", "cli benchmark",
         lambda c: ["benchmark", "jaad-crossing", "--quick", "--data", str(c.jaad), "--inputs",
                    "bogus", "--cache-dir", str(c.tmp / "cache"), "--out",
                    str(c.tmp / "bench")], 1, r"input set 'bogus': expected one of",
         ("bench",), needs=("jaad",)),
    Case("empty --models", "cli reproduce",
         lambda c: ["reproduce", "jaad", "--quick", "--models", ",", "--out",
                    str(c.tmp / "rep")], 2, r"--models names no model family", ("rep",)),
]


# ------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def fitted_model(tmp_path_factory) -> tuple[FLDCRF, Path]:
    """A small FLDCRF (trained with one length-1 sequence) and its CLI-style model file."""
    from pystanfldcrf.cli._table_commands import save_model
    from pystanfldcrf.frame_tables import Columns

    df = table()
    X = [g[["f_0", "f_1"]].to_numpy() for _, g in df.groupby("seq", sort=False)]
    y = [g["label"].to_numpy() for _, g in df.groupby("seq", sort=False)]
    X.append(np.array([[0.3, -0.2]]))
    y.append(np.array([1]))
    model = FLDCRF(n_layers=1, n_states=1, random_state=0).fit(X, y)
    path = tmp_path_factory.mktemp("model") / "model.json"
    save_model(model, path, {"features": ["f_0", "f_1"], "columns": Columns().as_dict(),
                             "source": "test"})
    return model, path


@pytest.fixture(scope="module")
def fitted_lstm():
    pytest.importorskip("torch", reason="the lstm extra (PyTorch) is not installed")
    from pystanfldcrf.baselines import LSTMClassifier
    return LSTMClassifier(hidden_size=3, epochs=2, eval_every=1).fit(_X(), _y())


@pytest.fixture(scope="module")
def jaad_folder(tmp_path_factory) -> Path:
    from test_jaad_loader import write_jaad
    return write_jaad(tmp_path_factory.mktemp("jaad") / "JAAD", n_videos=3, seed=1)


def _run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    capsys.readouterr()
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:   # argparse usage errors
        rc = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return rc, out, err


def _leftovers(tmp: Path, before: set[str]) -> list[str]:
    """Temporary files (".name.xxx" or "*.tmp") that appeared in the case folder."""
    return sorted(str(p.relative_to(tmp)) for p in tmp.rglob("*")
                  if str(p.relative_to(tmp)) not in before
                  and (p.name.startswith(".") or p.suffix == ".tmp"))


def _marks(case: Case) -> list:
    return [pytest.mark.compiler] if "compiler" in case.needs or "fitted" in case.needs else []


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id, marks=_marks(c)) for c in CASES])
def test_bad_input(case: Case, tmp_path, capsys, record_property, request):
    record_property("target", case.target)
    record_property("expected", "works" if case.expect in (None, 0) else
                    f"exit {case.expect}" if isinstance(case.expect, int) else
                    case.expect.__name__)
    ctx = Ctx(tmp_path)
    if "fitted" in case.needs:
        ctx.fitted, ctx.model_file = request.getfixturevalue("fitted_model")
    if "lstm" in case.needs:
        ctx.lstm = request.getfixturevalue("fitted_lstm")
    if "torch" in case.needs:
        pytest.importorskip("torch", reason="the lstm extra (PyTorch) is not installed")
    if "jaad" in case.needs:
        ctx.jaad = request.getfixturevalue("jaad_folder")
    before = {str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")}
    if case.target.startswith("cli "):
        argv = case.call(ctx)
        rc, out, err = _run_cli(argv, capsys)
        message = err.strip()
        record_property("got", f"exit {rc}: {message.splitlines()[-1] if message else ''}")
        assert rc == (case.expect if case.expect is not None else 0), (out, err)
        assert "Traceback" not in err
        if rc:
            assert re.search(case.match, err), err
        result = rc
    elif case.expect is None:
        result = case.call(ctx)
        record_property("got", "works")
    else:
        with pytest.raises(Exception) as info:   # noqa: PT011 - the type is asserted below
            case.call(ctx)
        message = str(info.value)
        record_property("got", f"{type(info.value).__name__}: {message.splitlines()[0]}"
                        + (" [...]" if "\n" in message else ""))
        assert isinstance(info.value, case.expect), repr(info.value)
        assert re.search(case.match, message), message
    if case.check is not None:
        case.check(ctx, result)
    left = [o for o in case.outputs if (tmp_path / o).exists()]
    left += _leftovers(tmp_path, before)
    record_property("left_behind", len(left))
    assert not left, f"outputs left behind: {left}"
    record_property("clear", 1 if case.expect not in (None, 0) else 0)
