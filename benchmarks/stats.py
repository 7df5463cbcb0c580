"""Summaries for the benchmarks: median and p99, in the same run, as ratios to a baseline."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np


def latency_summary(samples_s: Sequence[float]) -> dict[str, float]:
    """Median and p99 in microseconds."""
    values = np.array(samples_s) * 1e6
    return {"median_us": float(np.median(values)), "p99_us": float(np.percentile(values, 99))}


def latency_text(summary: dict[str, float], *, digits: int = 0, width: int = 0) -> str:
    """A latency_summary as a table shows it: `median 93 us, p99 168 us`."""
    median, p99 = summary["median_us"], summary["p99_us"]
    return f"median {median:{width}.{digits}f} us, p99 {p99:{width}.{digits}f} us"


def print_table(title: str, rows: list[tuple[str, str]]) -> None:
    """Aligned `name  value` lines under a title."""
    width = max(len(name) for name, _ in rows)
    print(f"\n{title}")
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")


def print_json(result: dict[str, Any]) -> None:
    print(json.dumps(result, indent=2))
