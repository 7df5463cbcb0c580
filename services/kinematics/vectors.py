"""Request vectors as numpy arrays, checked against the chain: a length error names the joints."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from velkin.transport.rpc import ServiceError

Array = NDArray[np.float64]


def joint_rows(values: Sequence[Any], name: str, names: Sequence[str]) -> Array:
    """One value per joint (N,) or a batch (M, N), N = len(names); ServiceError naming the joints
    and the length expected otherwise. (The schema has checked that values is flat or nested.)"""
    width = len(names)
    nested = bool(values) and isinstance(values[0], list)
    lengths = [len(row) for row in values] if nested else [len(values)]
    for index, length in enumerate(lengths):
        if length != width:
            where = f"`{name}[{index}]` has" if nested else "got"
            raise ServiceError(
                f"`{name}` must be {width} numbers, one per joint ({', '.join(names)}), or a "
                f"batch of such rows: {where} {length}"
            )
    return np.asarray(values, dtype=np.float64)


def rows_of(values: Sequence[Any]) -> Array:
    """A vector (k,) or a batch (M, k) whose width the schema has checked."""
    return np.asarray(values, dtype=np.float64)


def count(q: Array) -> int:
    """How many configurations: 1 for one (N,), M for a batch (M, N)."""
    return 1 if q.ndim == 1 else int(q.shape[0])


def matching(rows: Array, name: str, like: Array, what: str = "q") -> Array:
    """rows (k,) or (M, k) going with `like` (one or M of them): (M, k), one row for each.

    One row goes with every one of a batch; a batch must have a row for each."""
    total = count(like)
    if rows.ndim == 2 and (like.ndim == 1 or rows.shape[0] != total):
        raise ServiceError(f"{name} has {rows.shape[0]} rows, {what} has {total}")
    return np.ascontiguousarray(np.broadcast_to(rows, (total, rows.shape[-1])))


def batch(values: Array) -> Array:
    """(M, ...) whether one item or a batch was given (a view)."""
    return values if values.ndim == 2 else values[np.newaxis]


def unbatched(values: Array | list[Any], batched: bool) -> Any:
    """What a reply carries: the whole batch as lists, or its one item."""
    items = values.tolist() if isinstance(values, np.ndarray) else values
    return items if batched else items[0]


def nullable(values: Array) -> Any:
    """Numbers as JSON, infinities as null (a singular configuration's condition number)."""
    if np.ndim(values) == 0:
        return float(values) if np.isfinite(values) else None
    return [float(v) if np.isfinite(v) else None for v in values]
