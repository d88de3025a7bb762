"""What the table commands (fit, predict, evaluate, stan-data) share: the column and
feature options, the model settings options (checked by the estimator, reported by option),
the model file with the table's column names, and the error handling (message naming the
file / column / option, exit 1).
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pystanfldcrf.frame_tables import (
    Columns,
    SequenceTable,
    TableError,
    read_table,
    select_features,
    to_sequences,
)

#: key of the model file that records the table layout used in training
TABLE_KEY = "table"

log = logging.getLogger(__name__)


# ------------------------------------------------------------------ options
def add_file_arguments(p: argparse.ArgumentParser, *, output: tuple[str, str],
                       table: str = "per-frame table", model: bool = False) -> None:
    """The positional files of a table command ([MODEL] TABLE) and -o/--output
    (``output``: metavar and help)."""
    if model:
        p.add_argument("model", metavar="MODEL", help="model file from `pystanfldcrf fit`")
    p.add_argument("table", metavar="TABLE", help=f"{table} (.csv, .parquet)")
    p.add_argument("-o", "--output", required=True, metavar=output[0], help=output[1])


def add_table_options(p: argparse.ArgumentParser, *, events: bool = False,
                      defaults_from_model: bool = False) -> None:
    """Column name options (and, with ``events``, the type / event columns)."""
    d = Columns()
    note = " (default: as in training, else {})" if defaults_from_model else " (default {})"
    g = p.add_argument_group("table columns")
    g.add_argument("--id-col", default=None, metavar="NAME",
                   help="sequence id column" + note.format(d.seq))
    g.add_argument("--frame-col", default=None, metavar="NAME",
                   help="frame number column" + note.format(d.frame))
    g.add_argument("--label-col", default=None, metavar="NAME",
                   help="label column (integers or class names, e.g. cross / wait)"
                        + note.format(d.label))
    if events:
        g.add_argument("--type-col", default=None, metavar="NAME",
                       help="sequence type column (crossing/stopping/starting/standing)"
                            + note.format(d.type))
        g.add_argument("--event-col", default=None, metavar="NAME",
                       help="event frame number column (constant per sequence)"
                            + note.format(d.event))


def add_feature_options(p: argparse.ArgumentParser, *, from_model: bool = False) -> None:
    g = p.add_argument_group(
        "feature columns",
        "as stored in the model file unless given" if from_model else
        "combined in this order; none given: every column except the key columns")
    g.add_argument("--feature-set", default=None, metavar="NAME",
                   help="a named feature set of pystanfldcrf.features, e.g. mtn, mtn+veh")
    g.add_argument("--features", action="append", default=None, metavar="A,B,...",
                   help="feature column names (comma-separated; repeatable)")
    g.add_argument("--prefix", action="append", default=None, metavar="PREFIX",
                   help="every column whose name starts with PREFIX (repeatable)")


def add_model_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("model")
    g.add_argument("--layers", type=int, default=2, metavar="L",
                   help="hidden layers L (default 2)")
    g.add_argument("--states", default="3", metavar="N",
                   help="hidden states per label: one number, or one per layer "
                        "comma-separated (default 3)")
    g.add_argument("--partition", choices=("full", "consistent"), default="full",
                   help="partition space (default full, the paper's)")
    g.add_argument("--sigma2", default="1.0", metavar="S",
                   help="Gaussian prior variance: one number, or per parameter group, e.g. "
                        "emission=1,bias=10,transition=1,influence=1 (default 1.0)")
    g.add_argument("--no-standardize", action="store_true",
                   help="do not z-score the features")


def add_labelled_table_options(p: argparse.ArgumentParser) -> None:
    """Feature, column and model options of the commands that build an FLDCRF from a
    labelled table (fit, stan-data), in the order their help lists them."""
    add_feature_options(p)
    add_table_options(p)
    add_model_options(p)


def add_training_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("training")
    g.add_argument("--restarts", type=int, default=1, metavar="R",
                   help="random starts; the best objective is kept (default 1)")
    g.add_argument("--algorithm", choices=("bfgs", "lbfgs"), default="bfgs",
                   help="Stan optimizer (default bfgs, the paper's)")
    g.add_argument("--max-iter", type=int, default=2000, metavar="N",
                   help="optimizer iteration limit (default 2000)")
    g.add_argument("--seed", type=int, default=0, help="seed of starts and Stan (default 0)")
    g.add_argument("--init-scale", type=float, default=0.1, metavar="S",
                   help="standard deviation of the random starts (default 0.1)")
    g.add_argument("--tol-rel-grad", type=float, default=None, metavar="T",
                   help="Stan's relative gradient tolerance (default Stan's, 1e7)")
    g.add_argument("--tol-rel-obj", type=float, default=None, metavar="T",
                   help="Stan's relative objective tolerance (default Stan's, 1e4)")
    g.add_argument("--threads", type=int, default=None, metavar="N",
                   help="threads one fit's log density and gradient run on (default: every "
                        "core this process may use)")
    g.add_argument("--require-converged", action="store_true",
                   help="exit 1 without writing the model when the optimizer did not "
                        "converge (default: write it and warn)")


def _parse_states(text: str) -> int | list[int]:
    try:
        values = [int(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise TableError(f"--states {text!r}: expected an integer or comma-separated "
                         "integers (one per layer)") from None
    if not values:
        raise TableError(f"--states {text!r}: expected at least one number of states")
    return values[0] if len(values) == 1 else values


def _parse_sigma2(text: str) -> float | dict[str, float]:
    text = str(text)
    try:
        if "=" not in text:
            return float(text)
        value = {}
        for part in text.split(","):
            key, _, v = part.partition("=")
            value[key.strip()] = float(v)
        return value
    except ValueError:
        raise TableError(f"--sigma2 {text!r}: expected a number or group=number pairs"
                         ) from None


#: the option of each estimator setting the model and training options set
OPTION_OF_SETTING: dict[str, str] = {
    "n_layers": "--layers", "n_states": "--states", "partition": "--partition",
    "sigma2": "--sigma2", "n_restarts": "--restarts", "algorithm": "--algorithm",
    "max_iter": "--max-iter", "init_scale": "--init-scale", "tol_rel_grad": "--tol-rel-grad",
    "tol_rel_obj": "--tol-rel-obj", "n_threads": "--threads",
}


def model_settings(args: argparse.Namespace) -> dict[str, Any]:
    """FLDCRF constructor arguments from the model (and training) options, as given: the
    estimator checks them (:func:`new_model`)."""
    out: dict[str, Any] = {
        "n_layers": args.layers, "n_states": _parse_states(args.states),
        "partition": args.partition, "sigma2": _parse_sigma2(args.sigma2),
        "standardize": not args.no_standardize,
    }
    if hasattr(args, "restarts"):
        out.update(n_restarts=args.restarts, algorithm=args.algorithm, max_iter=args.max_iter,
                   random_state=args.seed, init_scale=args.init_scale,
                   tol_rel_grad=args.tol_rel_grad, tol_rel_obj=args.tol_rel_obj,
                   n_threads=args.threads)
    return out


def new_model(args: argparse.Namespace) -> Any:
    """An FLDCRF of the model (and training) options, its settings checked by the estimator
    before any data is read; a bad setting is reported by its option and the value given
    (TableError)."""
    from pystanfldcrf import FLDCRF
    from pystanfldcrf.estimator import SettingError

    model = FLDCRF(**model_settings(args))
    try:
        model.check_settings()
    except SettingError as exc:
        option = OPTION_OF_SETTING.get(exc.setting)
        if option is None:
            raise
        given = getattr(args, option.lstrip("-").replace("-", "_"))
        given = f"{given:g}" if isinstance(given, float) else given
        message = str(exc)
        for setting, other in OPTION_OF_SETTING.items():   # other settings by their option
            if setting != exc.setting:
                message = re.sub(rf"\b{setting}\b=?", f"{other} ", message).replace("  ", " ")
        raise TableError(f"{option} {given}: {message}") from None
    return model


def columns_from_args(args: argparse.Namespace, stored: dict[str, str] | None = None
                      ) -> Columns:
    """Column names: the options, else the model file's, else the defaults."""
    stored = stored or {}
    values = {}
    for role, option in Columns.OPTIONS.items():
        attr = option.lstrip("-").replace("-", "_")
        given = getattr(args, attr, None)
        if given is not None:
            values[role] = given
        elif role in stored:
            values[role] = stored[role]
    return Columns(**values)


def _names(values: list[str] | None) -> list[str]:
    return [v.strip() for item in values or [] for v in item.split(",") if v.strip()]


def has_feature_options(args: argparse.Namespace) -> bool:
    return bool(args.feature_set or _names(args.features) or args.prefix)


def features_from_args(df, args: argparse.Namespace, columns: Columns, source: str
                       ) -> list[str]:
    return select_features(df, columns, names=_names(args.features), prefixes=args.prefix,
                           feature_set=args.feature_set, source=source)


def features_for_model(df, args: argparse.Namespace, columns: Columns, model: Any,
                       meta: dict[str, Any], source: str, model_path: str) -> list[str]:
    """The feature columns a fitted model reads: the options, else the model file's."""
    if has_feature_options(args):
        feats = features_from_args(df, args, columns, source)
    elif meta.get("features"):
        feats = list(meta["features"])
        missing = [c for c in feats if c not in df.columns]
        if missing:
            raise TableError(f"{source}: missing feature column(s) {missing} that model "
                             f"{model_path!r} was trained on")
    else:
        raise TableError(f"model {model_path!r} does not record its feature columns (saved "
                         "from Python?); select them with --features, --prefix or "
                         "--feature-set")
    if len(feats) != model.n_features_in_:
        raise TableError(f"{source}: {len(feats)} feature column(s) selected but model "
                         f"{model_path!r} was trained on {model.n_features_in_}")
    return feats


def read_sequences(path: str, features: Callable[[Any], list[str]], columns: Columns,
                   **kwargs: Any) -> SequenceTable:
    """Read a table and split it into sequences; ``features(df)`` picks the columns."""
    df = read_table(path)
    return to_sequences(df, features(df), columns, source=path, **kwargs)


def training_sequences(args: argparse.Namespace, columns: Columns) -> SequenceTable:
    """The labelled sequences of ``args.table`` with the columns of the feature options,
    checked to be trainable (two classes, ...)."""
    data = read_sequences(args.table,
                          lambda df: features_from_args(df, args, columns, args.table),
                          columns, labels="required", events="ignore")
    data.check_trainable()
    check_standardizable(data, getattr(args, "no_standardize", False))
    return data


def check_standardizable(data: SequenceTable, skip: bool = False) -> None:
    """TableError naming the feature column whose values are too large to standardise
    (finite values near +-1e308 whose variance overflows), before any fit."""
    if skip or not data.X:
        return
    import numpy as np

    from pystanfldcrf.estimator import FeatureScaleError, weighted_standardization

    try:
        weighted_standardization(data.X, np.ones(len(data.X)))
    except FeatureScaleError as exc:
        raise TableError(f"{data.source}: feature column {data.features[exc.feature]!r} holds "
                         f"values up to {exc.largest:g}, too large to standardise in float64 "
                         "(its variance overflows); rescale the column") from None


def model_sequences(args: argparse.Namespace, **kwargs: Any) -> tuple[Any, SequenceTable]:
    """(model, sequences): the model file ``args.model`` and the sequences of ``args.table``
    with the columns it was trained on (or those of the options); ``kwargs`` as for
    :func:`pystanfldcrf.frame_tables.to_sequences` (labels, events)."""
    model, meta = load_model(args.model)
    columns = columns_from_args(args, meta.get("columns"))
    data = read_sequences(
        args.table,
        lambda df: features_for_model(df, args, columns, model, meta, args.table, args.model),
        columns, **kwargs)
    return model, data


# --------------------------------------------------------------- model file
def save_model(model: Any, path: Path, table: dict[str, Any]) -> None:
    """FLDCRF.save with the table layout (feature and key column names) as metadata."""
    model.save(path, metadata={TABLE_KEY: table})


def load_model(path: str) -> tuple[Any, dict[str, Any]]:
    """(FLDCRF, table layout dict or {}) from a model file; errors name the file."""
    from pystanfldcrf import FLDCRF
    if not Path(path).is_file():
        raise TableError(f"model file {path!r} does not exist")
    try:
        model = FLDCRF.load(path)
    except (KeyError, TypeError) as exc:
        raise TableError(f"model file {path!r} is damaged or incomplete ({exc!r})") from None
    except UnicodeDecodeError:
        raise TableError(f"model file {path!r} is not an FLDCRF model file") from None
    meta = getattr(model, "metadata_", {}).get(TABLE_KEY)
    if meta is None:  # files written before the metadata field kept it at the top level
        meta = json.loads(Path(path).read_text()).get(TABLE_KEY) or {}
    return model, meta if isinstance(meta, dict) else {}


# ------------------------------------------------------------------ errors
def reports_errors(func: Callable[[argparse.Namespace], int]
                   ) -> Callable[[argparse.Namespace], int]:
    """Print ``error: <message>`` and return 1 for bad input instead of a traceback."""
    @functools.wraps(func)
    def wrapper(args: argparse.Namespace) -> int:
        if getattr(args, "verbose", 0) < 1:
            logging.getLogger("cmdstanpy").setLevel(logging.WARNING)
        try:
            return func(args)
        except (ValueError, OSError, RuntimeError) as exc:
            if getattr(args, "verbose", 0) >= 2:
                raise
            print(f"error: {exc}", file=sys.stderr)
            return 1
    return wrapper
