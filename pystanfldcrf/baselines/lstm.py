"""Unidirectional LSTM baseline with a per-frame softmax (PyTorch, CPU).

The paper compares FLDCRF with an LSTM over the same per-frame features. This module
gives that baseline the FLDCRF interface: ``fit(X, y)`` on lists of ``(T_i, D)``
sequences (or a concatenated array with ``lengths``), ``predict_proba(X, mode="filter")``,
``predict``, ``classes_``, ``save`` / ``load``. The LSTM only looks backwards, so the
probability at frame t depends on frames ``0..t`` only (the online setting of the
filtered FLDCRF); there is no smoothing mode.

Training follows the paper: one sequence per batch, Adam with its default settings,
a fixed number of epochs, and a checkpoint every ``eval_every`` epochs so that the
model selection can treat the checkpoint as part of the setting
(:meth:`LSTMClassifier.predict_proba` with ``checkpoint=``, :meth:`select_checkpoint`).

PyTorch is optional (``pip install "pystanfldcrf[lstm]"``) and only imported when a
model is built, trained, loaded or run.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import logging
import os
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pystanfldcrf.atomic import atomic_open
from pystanfldcrf.sequences import as_label_sequences, as_sequences, restore_container

logger = logging.getLogger(__name__)

FORMAT_NAME = "pystanfldcrf.LSTMClassifier"
FORMAT_VERSION = 1
INSTALL_HINT = (
    'the LSTM baseline needs PyTorch: pip install "pystanfldcrf[lstm]" '
    "(or pip install torch==2.13.0)"
)


def import_torch() -> Any:
    """Import and return ``torch``, or raise ImportError saying how to install it."""
    try:
        import torch
    except ImportError as exc:  # pragma: no cover - exercised only without torch
        raise ImportError(INSTALL_HINT) from exc
    return torch


def torch_available() -> bool:
    """True when PyTorch can be imported."""
    try:
        import_torch()
    except ImportError:
        return False
    return True


@contextlib.contextmanager
def _torch_threads(torch: Any, n_threads: int) -> Iterator[None]:
    """Use ``n_threads`` intra-op threads inside the block (torch's setting is global)."""
    old = torch.get_num_threads()
    torch.set_num_threads(max(1, int(n_threads)))
    try:
        yield
    finally:
        torch.set_num_threads(old)


# --------------------------------------------------------------------------- model


class LSTMClassifier:
    """Unidirectional LSTM followed by a per-frame softmax over the labels.

    Parameters
    ----------
    hidden_size : int, default 20
        LSTM hidden units (the paper's grid: 2, 5, 10, 20, 50, 150, 300, 500).
    epochs : int, default 1000
        Passes over the training sequences (the paper: 1000).
    eval_every : int, default 100
        A checkpoint of the weights is kept every ``eval_every`` epochs and after the
        last epoch (the paper evaluates every 100 epochs).
    lr, betas, eps : float, (float, float), float
        Adam's settings; the defaults are Adam's defaults.
    standardize : bool, default True
        z-score the inputs with the training mean and standard deviation.
    random_state : int or None, default 0
        Seed for the initial weights and the order of sequences in each epoch.
    n_threads : int, default 1
        PyTorch intra-op threads used while training and predicting.
    keep_checkpoints : bool, default True
        Keep the weights of every checkpoint (``checkpoints_``); if False only the
        final weights are kept.

    Attributes
    ----------
    classes_ : ndarray
        Sorted labels.
    n_features_in_ : int
        Features per frame.
    mean_, scale_ : ndarray
        Input standardisation.
    checkpoint_epochs_ : list of int
        Epochs of the kept checkpoints; ``epoch_`` is that of the weights in use.
    loss_curve_ : list of float
        Mean per-frame training cross-entropy per epoch.
    train_seconds_ : float
        Training wall time.

    Raises
    ------
    ValueError
        From :meth:`fit` when a setting is out of range or the input is bad.
    ImportError
        When PyTorch is not installed (the ``lstm`` extra).
    """

    def __init__(
        self,
        hidden_size: int = 20,
        epochs: int = 1000,
        eval_every: int = 100,
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        standardize: bool = True,
        random_state: int | None = 0,
        n_threads: int = 1,
        keep_checkpoints: bool = True,
    ) -> None:
        given = locals()        # every argument is stored as given (scikit-learn convention)
        for name in inspect.signature(LSTMClassifier.__init__).parameters:
            if name != "self":
                setattr(self, name, given[name])

    # ------------------------------------------------------------------ settings

    def _check_settings(self) -> None:
        for name in ("hidden_size", "epochs", "eval_every", "n_threads"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if not (float(self.lr) > 0):
            raise ValueError(f"lr must be positive, got {self.lr!r}")
        if len(tuple(self.betas)) != 2 or not all(0 <= b < 1 for b in self.betas):
            raise ValueError(f"betas must be two numbers in [0, 1), got {self.betas!r}")

    def get_params(self) -> dict[str, Any]:
        """The constructor settings (JSON-able)."""
        return {
            "hidden_size": int(self.hidden_size),
            "epochs": int(self.epochs),
            "eval_every": int(self.eval_every),
            "lr": float(self.lr),
            "betas": [float(b) for b in self.betas],
            "eps": float(self.eps),
            "standardize": bool(self.standardize),
            "random_state": None if self.random_state is None else int(self.random_state),
            "n_threads": int(self.n_threads),
            "keep_checkpoints": bool(self.keep_checkpoints),
        }

    # ------------------------------------------------------------------ network

    def _build_network(self, torch: Any) -> Any:
        nn = torch.nn
        return nn.ModuleDict(
            {
                "lstm": nn.LSTM(
                    input_size=self.n_features_in_,
                    hidden_size=int(self.hidden_size),
                    batch_first=True,
                ),
                "head": nn.Linear(int(self.hidden_size), len(self.classes_)),
            }
        )

    def _adam(self, torch: Any, net: Any) -> Any:
        """Adam with this model's settings; the fused CPU kernel when torch has it (the
        same update in one kernel: per-step optimizer time 0.12 ms instead of 0.46 ms for
        a 20-unit LSTM, which matters with one short sequence per step)."""
        kwargs = {"lr": float(self.lr), "betas": tuple(self.betas), "eps": float(self.eps)}
        try:
            return torch.optim.Adam(net.parameters(), fused=True, **kwargs)
        except (RuntimeError, TypeError, ValueError):  # pragma: no cover - older torch
            return torch.optim.Adam(net.parameters(), **kwargs)

    @staticmethod
    def _logits(net: Any, x: Any) -> Any:
        """(1, T, D) tensor -> (T, K) logits."""
        out, _ = net["lstm"](x)
        return net["head"](out[0])

    def _transform(self, seqs: list[np.ndarray]) -> list[np.ndarray]:
        return [((s - self.mean_) / self.scale_).astype(np.float32) for s in seqs]

    # ------------------------------------------------------------------ fit

    def fit(self, X: Any, y: Any, lengths: Sequence[int] | None = None,
            sample_weight: Any = None) -> LSTMClassifier:
        """Train on sequences ``X`` with per-frame labels ``y``.

        Parameters
        ----------
        X, y, lengths
            Sequences, per-frame labels and (for one concatenated array) the lengths, as
            for :meth:`pystanfldcrf.FLDCRF.fit` (see :mod:`pystanfldcrf.sequences`).
        sample_weight : array-like of shape (n_sequences,), optional
            One weight w_n >= 0 per sequence (default all 1), as in
            :meth:`pystanfldcrf.FLDCRF.fit`: sequence n's loss is multiplied by
            w_n / mean(w) (class weights of imbalanced data; all-equal weights change
            nothing).

        Returns
        -------
        self
            The fitted classifier.

        Raises
        ------
        ValueError
            On a bad setting, bad input or fewer than two classes.
        ImportError
            When PyTorch is not installed.
        """
        self._check_settings()
        inp = as_sequences(X, lengths)
        seqs = inp.sequences
        labels = as_label_sequences(y, inp.lengths)
        all_labels = np.concatenate(labels)
        classes = np.unique(all_labels)
        if classes.size < 2:
            raise ValueError(f"y needs at least 2 distinct labels, got {classes.tolist()}")
        torch = import_torch()

        self.classes_ = classes
        self.n_features_in_ = int(seqs[0].shape[1])
        frames = np.concatenate(seqs, axis=0)
        if self.standardize:
            self.mean_ = frames.mean(axis=0)
            std = frames.std(axis=0)
            self.scale_ = np.where(std > 0, std, 1.0)
        else:
            self.mean_ = np.zeros(self.n_features_in_)
            self.scale_ = np.ones(self.n_features_in_)

        from pystanfldcrf.estimator import check_sample_weight

        w = check_sample_weight(sample_weight, len(seqs))
        w = w / w.mean()
        xs = [torch.from_numpy(s)[None] for s in self._transform(seqs)]
        ys = [torch.from_numpy(np.searchsorted(classes, lab).astype(np.int64)) for lab in labels]
        order_rng = np.random.default_rng(self.random_state)
        checkpoint_at = set(range(self.eval_every, self.epochs + 1, self.eval_every))
        checkpoint_at.add(int(self.epochs))

        self.checkpoints_: dict[int, dict[str, np.ndarray]] = {}
        self.loss_curve_: list[float] = []
        start = time.perf_counter()
        with _torch_threads(torch, self.n_threads), torch.random.fork_rng(devices=[]):
            if self.random_state is not None:
                torch.manual_seed(int(self.random_state))
            net = self._build_network(torch)
            opt = self._adam(torch, net)
            loss_fn = torch.nn.CrossEntropyLoss()
            net.train()
            for epoch in range(1, int(self.epochs) + 1):
                total, n_frames = 0.0, 0
                for i in order_rng.permutation(len(xs)):
                    opt.zero_grad()
                    loss = loss_fn(self._logits(net, xs[i]), ys[i])
                    if w[i] != 1.0:
                        loss = loss * float(w[i])
                    loss.backward()
                    opt.step()
                    total += float(loss.detach()) * len(ys[i])
                    n_frames += len(ys[i])
                self.loss_curve_.append(total / n_frames)
                if epoch in checkpoint_at and (self.keep_checkpoints or epoch == self.epochs):
                    self.checkpoints_[epoch] = {
                        k: v.detach().numpy().copy() for k, v in net.state_dict().items()
                    }
                    logger.debug("epoch %d: training loss %.4f", epoch, self.loss_curve_[-1])
        self.train_seconds_ = time.perf_counter() - start
        self.checkpoint_epochs_ = sorted(self.checkpoints_)
        self._net = net.eval()
        self.epoch_ = int(self.epochs)
        logger.info(
            "LSTM(hidden=%d) trained %d epochs on %d sequences in %.1f s (final loss %.4f)",
            self.hidden_size, self.epochs, len(xs), self.train_seconds_, self.loss_curve_[-1],
        )
        return self

    # ------------------------------------------------------------------ inference

    def _check_fitted(self) -> None:
        if not hasattr(self, "_net"):
            raise RuntimeError("this LSTMClassifier is not fitted yet: call fit() or load()")

    def _network_at(self, checkpoint: int | None) -> Any:
        self._check_fitted()
        if checkpoint is None or int(checkpoint) == self.epoch_:
            return self._net
        cps = getattr(self, "checkpoints_", {})
        if int(checkpoint) not in cps:
            raise ValueError(
                f"no checkpoint at epoch {checkpoint}; available: {sorted(cps) or [self.epoch_]}"
            )
        torch = import_torch()
        net = self._build_network(torch)
        net.load_state_dict({k: torch.from_numpy(v) for k, v in cps[int(checkpoint)].items()})
        return net.eval()

    def predict_proba(
        self,
        X: Any,
        mode: str = "filter",
        lengths: Sequence[int] | None = None,
        checkpoint: int | None = None,
    ) -> Any:
        """Per-frame label probabilities.

        Parameters
        ----------
        X, lengths
            As for :meth:`fit`.
        mode : {"filter"}
            Only ``"filter"`` exists: the LSTM is unidirectional, so the probability at
            frame t uses frames up to t only.
        checkpoint : int, optional
            Use the weights saved at that epoch (default: the weights in use, see
            :meth:`use_checkpoint`).

        Returns
        -------
        probabilities
            (T_i, K) per sequence, in the container of ``X``.

        Raises
        ------
        ValueError
            For another ``mode``, an unknown checkpoint or bad input.
        RuntimeError
            When the classifier is not fitted.
        """
        if mode != "filter":
            raise ValueError(
                f"mode={mode!r} is not available: the unidirectional LSTM only has the "
                "causal mode 'filter'"
            )
        net = self._network_at(checkpoint)
        inp = as_sequences(X, lengths, n_features=self.n_features_in_)
        torch = import_torch()
        out = []
        with _torch_threads(torch, self.n_threads), torch.inference_mode():
            for s in self._transform(inp.sequences):
                logits = self._logits(net, torch.from_numpy(s)[None])
                out.append(torch.softmax(logits, dim=-1).double().numpy())
        return restore_container(out, inp.kind)

    def predict(self, X: Any, mode: str = "filter", lengths: Sequence[int] | None = None,
                checkpoint: int | None = None) -> Any:
        """Most probable label per frame (``classes_`` values), same container as ``X``."""
        proba = self.predict_proba(X, mode=mode, lengths=lengths, checkpoint=checkpoint)
        if isinstance(proba, list):
            return [self.classes_[p.argmax(axis=1)] for p in proba]
        return self.classes_[proba.argmax(axis=-1)]

    def iter_checkpoints(self, X: Any, lengths: Sequence[int] | None = None
                         ) -> Iterator[tuple[int, Any]]:
        """Yield ``(epoch, predict_proba(X, checkpoint=epoch))`` for every checkpoint."""
        self._check_fitted()
        for epoch in getattr(self, "checkpoint_epochs_", [self.epoch_]):
            yield epoch, self.predict_proba(X, lengths=lengths, checkpoint=epoch)

    def use_checkpoint(self, epoch: int) -> LSTMClassifier:
        """Make the weights saved at ``epoch`` the ones used by default (and by save)."""
        self._net = self._network_at(epoch)
        self.epoch_ = int(epoch)
        return self

    def select_checkpoint(
        self,
        X_val: Any,
        score: Callable[[Any], float],
        lengths: Sequence[int] | None = None,
    ) -> int:
        """Use the checkpoint whose filtered probabilities on ``X_val`` score highest.

        ``score`` maps ``predict_proba(X_val)`` to a number, higher is better (e.g. the
        paper's mt). Ties go to the earliest checkpoint. Returns the chosen epoch and
        stores every checkpoint's score in ``checkpoint_scores_``.
        """
        self.checkpoint_scores_ = {
            epoch: float(score(proba)) for epoch, proba in self.iter_checkpoints(X_val, lengths)
        }
        best = max(self.checkpoint_scores_, key=lambda e: (self.checkpoint_scores_[e], -e))
        self.use_checkpoint(best)
        return best

    def online_filter(self) -> OnlineLSTMFilter:
        """A streaming filter: ``update(x_t) -> (K,)`` probabilities, constant time per frame."""
        self._check_fitted()
        return OnlineLSTMFilter(self)

    # ------------------------------------------------------------------ persistence

    def _metadata(self) -> dict[str, Any]:
        classes = np.asarray(self.classes_)
        if classes.dtype.kind not in "iubfU":
            raise ValueError(
                f"cannot save labels of dtype {classes.dtype}: use integer or string labels"
            )
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "params": self.get_params(),
            "classes": classes.tolist(),
            "classes_dtype": classes.dtype.str,
            "n_features_in": self.n_features_in_,
            "mean": np.asarray(self.mean_, dtype=float).tolist(),
            "scale": np.asarray(self.scale_, dtype=float).tolist(),
            "epoch": int(self.epoch_),
            "train_seconds": float(getattr(self, "train_seconds_", float("nan"))),
            "loss_curve": [float(v) for v in getattr(self, "loss_curve_", [])],
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the weights in use and the metadata to ``path`` (atomically).

        The file is a ``torch.save`` archive holding only tensors and a JSON string (a
        state_dict and metadata, no pickled code); :meth:`load` reads it with
        ``weights_only=True``. Other checkpoints are not saved.
        """
        self._check_fitted()
        torch = import_torch()
        payload = {
            "metadata_json": json.dumps(self._metadata()),
            "state_dict": {k: v.detach().clone() for k, v in self._net.state_dict().items()},
        }
        with atomic_open(path, "wb") as fh:
            torch.save(payload, fh)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> LSTMClassifier:
        """Read a model written by :meth:`save`."""
        torch = import_torch()
        path = Path(path)
        try:
            payload = torch.load(path, map_location="cpu", weights_only=True)
            meta = json.loads(payload["metadata_json"])
            state = payload["state_dict"]
        except FileNotFoundError:
            raise
        except Exception as exc:
            raise ValueError(f"{path}: not an LSTMClassifier file ({exc})") from exc
        if meta.get("format") != FORMAT_NAME:
            raise ValueError(f"{path}: not an LSTMClassifier file (format {meta.get('format')!r})")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(
                f"{path}: LSTMClassifier file format version {meta.get('format_version')!r}, "
                f"this version of pystanfldcrf reads version {FORMAT_VERSION}"
            )
        params = dict(meta["params"])
        params["betas"] = tuple(params["betas"])
        model = cls(**params)
        model.classes_ = np.asarray(meta["classes"], dtype=np.dtype(meta["classes_dtype"]))
        model.n_features_in_ = int(meta["n_features_in"])
        model.mean_ = np.asarray(meta["mean"], dtype=float)
        model.scale_ = np.asarray(meta["scale"], dtype=float)
        model.epoch_ = int(meta["epoch"])
        model.train_seconds_ = float(meta["train_seconds"])
        model.loss_curve_ = list(meta["loss_curve"])
        net = model._build_network(torch)
        net.load_state_dict(state)
        model._net = net.eval()
        model.checkpoints_ = {}
        model.checkpoint_epochs_ = [model.epoch_]
        return model


class OnlineLSTMFilter:
    """Frame-by-frame filtering with a fitted :class:`LSTMClassifier` (keeps h, c)."""

    def __init__(self, model: LSTMClassifier) -> None:
        self._model = model
        self._torch = import_torch()
        self.reset()

    def reset(self) -> None:
        """Start a new sequence."""
        self._state = None

    def update(self, x_t: Any) -> np.ndarray:
        """Feed one frame (D,) and return the (K,) label probabilities at that frame."""
        m, torch = self._model, self._torch
        x = np.asarray(x_t, dtype=float)
        if x.shape != (m.n_features_in_,):
            raise ValueError(f"x_t must have shape ({m.n_features_in_},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("x_t contains NaN or infinite features")
        z = torch.from_numpy(((x - m.mean_) / m.scale_).astype(np.float32))[None, None]
        with _torch_threads(torch, m.n_threads), torch.inference_mode():
            out, self._state = m._net["lstm"](z, self._state)
            p = torch.softmax(m._net["head"](out[0, 0]), dim=-1)
        return p.double().numpy()


# --------------------------------------------------------------------------- family

#: The paper's selection grid (hidden units; 1000 epochs, evaluated every 100).
PAPER_LSTM_GRID: list[dict[str, int]] = [
    {"hidden_size": h, "epochs": 1000, "eval_every": 100}
    for h in (2, 5, 10, 20, 50, 150, 300, 500)
]
#: The reduced grid run here (``settings(quick=False)``): the paper's grid costs about
#: 15 h of CPU time for LSTM-(mtn) and LSTM-(mtn+veh) in the 5 x 4 nested CV on this
#: 2-core machine (reports/lstm-timing.md). This keeps the three smallest useful sizes of
#: the paper's grid (2, 5, 20; the larger ones cost 2-10x more per epoch) and 200 epochs
#: instead of 1000, with a checkpoint every 10 epochs instead of 100. Why the small end:
#: on one JAAD split (reports/lstm-checkpoints.md) the training loss keeps falling to
#: epoch 400 while the held-out mt is highest at epoch 50 for 20 and 50 units, and a full
#: LSTM-(mtn+veh) nested CV over hidden 5/20/50 with checkpoints every 25 epochs chose 5
#: units in all 5 outer folds and epoch 25 in 4 of them - the smallest size and earliest
#: checkpoint of that grid. The LSTM overfits early, so the later epochs and larger sizes
#: of the paper's schedule mostly add cost, and the denser checkpoints (one prediction
#: pass each) keep the early epochs selectable.
LSTM_GRID: list[dict[str, int]] = [
    {"hidden_size": h, "epochs": 200, "eval_every": 10} for h in (2, 5, 20)
]
#: The grid of --quick runs (CI): every stage runs, nothing is meant to be accurate.
LSTM_QUICK_GRID: list[dict[str, int]] = [
    {"hidden_size": h, "epochs": 10, "eval_every": 5} for h in (5, 20)
]


class LSTMFamily:
    """The LSTM baseline as a model family of :func:`pystanfldcrf.evaluation.run_nested_cv`.

    Settings are ``{"hidden_size": H, "epochs": E, "eval_every": k}``; one fit returns one
    variant per checkpoint, keyed ``"epoch=<e>"`` (so the checkpoint is part of the
    selected setting, as in the paper). Constructing it without PyTorch raises ImportError
    with the install command. ``grid`` replaces the default full grid
    (:data:`LSTM_GRID`; the paper's is :data:`PAPER_LSTM_GRID`); the other arguments go
    to :class:`LSTMClassifier`.
    """

    name = "lstm"

    def __init__(self, grid: list[dict[str, int]] | None = None,
                 quick_grid: list[dict[str, int]] | None = None, lr: float = 1e-3,
                 n_threads: int = 1) -> None:
        import_torch()  # fail here, with the install hint, not later inside worker processes
        self.grid = [dict(s) for s in (LSTM_GRID if grid is None else grid)]
        self.quick_grid = [dict(s) for s in (LSTM_QUICK_GRID if quick_grid is None
                                             else quick_grid)]
        self.lr = lr
        self.n_threads = n_threads

    def settings(self, quick: bool) -> list[dict]:
        """The reduced grid of the full runs, or the quick grid."""
        return [dict(s) for s in (self.quick_grid if quick else self.grid)]

    @staticmethod
    def variant_key(epoch: int) -> str:
        return f"epoch={int(epoch)}"

    def fit_predict(self, setting: dict, X_train, y_train, X_eval, seed: int):
        """Train one LSTM and return the filtered probabilities at every checkpoint."""
        from pystanfldcrf.evaluation.protocol import FitResult

        unknown = set(setting) - {"hidden_size", "epochs", "eval_every"}
        if unknown:
            raise ValueError(f"unknown LSTM setting(s) {sorted(unknown)} in {setting}")
        model = LSTMClassifier(
            hidden_size=int(setting["hidden_size"]), epochs=int(setting["epochs"]),
            eval_every=int(setting.get("eval_every", setting["epochs"])), lr=self.lr,
            standardize=True, random_state=int(seed), n_threads=self.n_threads,
        )
        model.fit(X_train, y_train)
        proba, seconds = {}, []
        for epoch in model.checkpoint_epochs_:
            t0 = time.perf_counter()
            proba[self.variant_key(epoch)] = model.predict_proba(X_eval, checkpoint=epoch)
            seconds.append(time.perf_counter() - t0)
        n_frames = max(1, sum(len(x) for x in X_eval))
        info = {
            "hidden_size": model.hidden_size,
            "epochs": model.epochs,
            "checkpoint_loss": {self.variant_key(e): model.loss_curve_[e - 1]
                                for e in model.checkpoint_epochs_},
            "n_threads": model.n_threads,
        }
        # inference time of one model: the median over the checkpoints' prediction passes
        return FitResult(proba, model.train_seconds_, float(np.median(seconds)) / n_frames,
                         [int(c) for c in model.classes_], info)
