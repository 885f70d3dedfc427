"""Checks that keep a bad number from ever becoming a score.

A coordinate is *bad* when it is NaN, infinite or beyond `MAX_ABS_COORD_M` in magnitude
(no city frame of any dataset spans a million metres, so 1e308 is corruption, not data).
Adapters call `check_coordinates` where they read positions; the metric functions call
`require_finite` on their inputs; JSON output goes through `dumps_strict`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np

from bench.core.errors import NonFiniteError
from bench.core.typing import NDArrayAny, NDArrayBool

MAX_ABS_COORD_M: Final = 1e6


def describe_value(value: float) -> str:
    """`NaN`, `inf`, `-inf`, or the number with the limit it breaks."""
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:g} (beyond {MAX_ABS_COORD_M:g} m)"


def bad_coordinate_rows(xy: NDArrayAny, limit: float = MAX_ABS_COORD_M) -> NDArrayBool:
    """(N,) rows of the (N, D) array holding a non-finite value or one beyond `limit`."""
    a = np.asarray(xy, dtype=np.float64)
    a = a.reshape(a.shape[0], int(np.prod(a.shape[1:]))) if a.ndim > 1 else a[:, None]  # also with no rows
    with np.errstate(invalid="ignore"):
        return np.asarray(~np.isfinite(a).all(1) | (np.abs(a) > limit).any(1))


def check_coordinates(
    xy: NDArrayAny,
    *,
    what: str,
    rows: Sequence[Any] | NDArrayAny | None = None,
    columns: Sequence[str] = ("x", "y"),
    dataset: str | None = None,
    path: Path | str | None = None,
    limit: float = MAX_ABS_COORD_M,
) -> None:
    """Raise `NonFiniteError` naming the first bad row of the (N, D) coordinates `xy`.

    `what` names the track ("track 00000000-...-0001"); `rows` gives each row's name in the
    file (CSV line, timestep, frame index; default: its position).
    """
    bad = bad_coordinate_rows(xy, limit)
    if not bad.any():
        return
    i = int(np.argmax(bad))
    a = np.asarray(xy, dtype=np.float64)
    row = a[i].reshape(-1)
    j = next(j for j, v in enumerate(row) if not math.isfinite(v) or abs(v) > limit)
    col = columns[j] if j < len(columns) else f"column {j}"
    where = rows[i] if rows is not None else i
    more = f" ({int(bad.sum())} bad rows in all)" if bad.sum() > 1 else ""
    raise NonFiniteError(
        f"{what}, row {where}: {col} = {describe_value(float(row[j]))}{more}", dataset=dataset, path=path
    )


def _bad_mask(values: NDArrayAny, limit: float | None, mask: NDArrayBool | None) -> tuple[NDArrayAny, NDArrayBool]:
    """(values as float64, where they are NaN, infinite or beyond `limit`, restricted to
    `mask` broadcast over the leading axes). One vectorised pass: `|v| <= limit` is False
    for NaN and infinities."""
    a = np.asarray(values, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(a) if limit is None else ~(np.abs(a) <= limit)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        bad &= m.reshape(m.shape + (1,) * (a.ndim - m.ndim))
    return a, bad


def within(values: NDArrayAny, limit: float | None = None) -> bool:
    """Whether every entry of `values` is finite (and, with `limit`, of magnitude <= `limit`),
    in two reductions: NaN propagates through min and max, and fails every comparison."""
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return True
    lo, hi = float(a.min()), float(a.max())
    bound = math.inf if limit is None else limit
    return -bound <= lo and hi <= bound and math.isfinite(lo) and math.isfinite(hi)


def _all_good(values: NDArrayAny, limit: float | None, mask: NDArrayBool | None) -> bool:
    """The fast path of `require_finite`: `within`, where every entry counts."""
    if mask is not None and not np.all(mask):
        return False  # padded entries may hold anything: look where the mask says
    return within(values, limit)


def all_finite(values: NDArrayAny, mask: NDArrayBool | None = None, *, limit: float | None = None) -> bool:
    """Whether `require_finite` would pass on `values` (where `mask`, broadcast to its leading
    axes, is True): no NaN, no infinity and, with `limit`, no magnitude beyond it."""
    return _all_good(values, limit, mask) or not _bad_mask(values, limit, mask)[1].any()


def first_bad_index(
    values: NDArrayAny, *, limit: float | None = None, mask: NDArrayBool | None = None
) -> tuple[int, ...] | None:
    """The index of the first NaN, infinity or (with `limit`) magnitude beyond `limit` in
    `values`, looking only where `mask` (broadcast over the leading axes) is True; None when
    there is none."""
    a, bad = _bad_mask(values, limit, mask)
    if not bad.any():
        return None
    return tuple(int(i) for i in np.unravel_index(int(np.argmax(bad)), a.shape))


def require_finite(
    name: str, array: NDArrayAny, mask: NDArrayBool | None = None, *, limit: float | None = None
) -> None:
    """Raise `NonFiniteError` when `array` (where `mask`, broadcast to its leading axes, is
    True) holds a NaN or an infinity, or a magnitude beyond `limit`; names the first index."""
    if _all_good(array, limit, mask):
        return
    a, bad = _bad_mask(array, limit, mask)
    if not bad.any():
        return
    index = tuple(int(v) for v in np.unravel_index(int(np.argmax(bad)), a.shape))
    raise NonFiniteError(
        f"{name} holds {describe_value(float(a[index]))} at index {list(index)} "
        f"({int(bad.sum())} bad values); refusing to score it"
    )


def json_safe(obj: Any) -> Any:
    """`obj` with every non-finite float replaced by None (numpy scalars and arrays made plain)."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps_strict(obj: Any, **kwargs: Any) -> str:
    """Strict JSON (RFC 8259): no bare NaN / Infinity tokens; non-finite values become null."""
    return json.dumps(json_safe(obj), allow_nan=False, **kwargs)
