"""JSON text of a Stan data dict, fast and exact.

A JAAD-sized fit's data (15,000 frames x 29 features) is 435,000 floats; the standard
library's encoder formats each with ``float.__repr__``: 0.23 s of CPU (0.25-0.6 s wall)
of every fit, up to half of a small fit's wall time. orjson (when installed) formats
them in C in 11 ms. Both write every float as its shortest round-trip decimal string and
Stan's JSON reader parses with full precision, so the program reads exactly the same
doubles either way (the two may print a float differently, e.g. ``1e-05`` and ``1e-5``,
never as another value). Non-finite floats (which Stan reads as NaN/Infinity and orjson
would write as null) take the standard library's path.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

try:
    import orjson
except ImportError:   # optional speed-up; the standard library gives the same doubles
    orjson = None

__all__ = ["dumps_stan_data"]


def _plain(value: Any) -> Any:
    """numpy arrays in the forms orjson serialises natively (C-contiguous float64/int64),
    numpy scalars as Python numbers, everything else as it is."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            return np.ascontiguousarray(value, dtype=np.float64)
        if value.dtype.kind in "iub":
            return np.ascontiguousarray(value, dtype=np.int64)
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def dumps_stan_data(data: dict[str, Any]) -> bytes:
    """UTF-8 JSON text of ``data`` (values: numbers, nested lists, numpy arrays)."""
    if orjson is not None:
        text = orjson.dumps({k: _plain(v) for k, v in data.items()},
                            option=orjson.OPT_SERIALIZE_NUMPY)
        if b"null" not in text:   # orjson writes NaN and infinities as null
            return text
    doc = {k: (v.tolist() if isinstance(v, (np.ndarray, np.generic)) else v)
           for k, v in data.items()}
    return json.dumps(doc).encode()
