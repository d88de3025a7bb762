"""Label constants and sequence types shared by every evaluation in the project.

Labels are plain ints everywhere (training labels, predictions, ``classes_``):

- ``NOT_CROSSING = 0`` (the paper's "stopping" / not-crossing class),
- ``CROSSING = 1``.

A sequence has one of the paper's four types, each with an *event* frame (the crossing,
stopping or starting instant, or the critical point of a standing pedestrian) and an
*appropriate class*: the label a good predictor should output around and after the event.

=============  =================================================  =================
type           behaviour                                          appropriate class
=============  =================================================  =================
``crossing``   walking throughout, not-crossing then crossing     ``CROSSING``
``stopping``   walking, then standing before crossing              ``NOT_CROSSING``
``starting``   standing, then walking and crossing                 ``CROSSING``
``standing``   standing and not crossing throughout                ``NOT_CROSSING``
=============  =================================================  =================

Training labels (:func:`training_labels`, JAAD and the simulated experiment alike): the
appropriate class throughout for crossing and standing; for stopping and starting the
label before the change until ``pred_ahead`` frames before the event, the appropriate
class from there on (the paper trains to anticipate the event by ``pred_ahead``).
"""

from __future__ import annotations

import numpy as np

NOT_CROSSING: int = 0
CROSSING: int = 1
LABEL_NAMES: dict[int, str] = {NOT_CROSSING: "not-crossing", CROSSING: "crossing"}

#: frame rate of every evaluated sequence (JAAD 30 fps clips are sub-sampled to 15 fps)
FPS: float = 15.0

SEQUENCE_TYPES: tuple[str, ...] = ("crossing", "stopping", "starting", "standing")

APPROPRIATE_CLASS: dict[str, int] = {
    "crossing": CROSSING,
    "stopping": NOT_CROSSING,
    "starting": CROSSING,
    "standing": NOT_CROSSING,
}

#: the paper's two window tables group the types pairwise; "overall" pools all four
WINDOW_GROUPS: dict[str, tuple[str, ...]] = {
    "stand_start": ("standing", "starting"),
    "cross_stop": ("crossing", "stopping"),
    "overall": SEQUENCE_TYPES,
}


def appropriate_class(seq_type: str) -> int:
    """The appropriate class of a sequence type (ValueError for an unknown type)."""
    try:
        return APPROPRIATE_CLASS[seq_type]
    except KeyError:
        raise ValueError(
            f"unknown sequence type {seq_type!r}; expected one of {SEQUENCE_TYPES}"
        ) from None


def training_labels(seq_type: str, n_frames: int, event: int, pred_ahead: int) -> np.ndarray:
    """Per-frame training labels of a sequence of ``n_frames`` with its event at frame
    ``event`` (see the module docstring)."""
    t = np.arange(n_frames)
    if seq_type == "crossing":
        return np.full(n_frames, CROSSING)
    if seq_type == "standing":
        return np.full(n_frames, NOT_CROSSING)
    switch = event - pred_ahead
    if seq_type == "stopping":
        return np.where(t < switch, CROSSING, NOT_CROSSING)
    if seq_type == "starting":
        return np.where(t < switch, NOT_CROSSING, CROSSING)
    raise ValueError(f"unknown sequence type {seq_type!r}; expected one of {SEQUENCE_TYPES}")
