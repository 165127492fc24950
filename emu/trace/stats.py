"""Distribution summaries for the analysis: exact nearest-rank percentiles over integer samples."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

#: the percentiles every distribution reports
PERCENTILES: tuple[int, ...] = (50, 99)


def percentile(sorted_values: Sequence[int], p: float) -> int:
    """Nearest-rank percentile: the smallest sample with at least ``p`` % of samples <= it."""
    n = len(sorted_values)
    if n == 0:
        raise ValueError("percentile of no samples")
    return sorted_values[max(0, math.ceil(p / 100.0 * n) - 1)]


def dist(values: Sequence[int]) -> dict[str, Any] | None:
    """``{n, min, p50, p99, max, mean, total}`` of integer samples (ns), or None if empty."""
    if not len(values):
        return None
    v = sorted(values)
    total = sum(v)
    out: dict[str, Any] = {"n": len(v), "min": v[0]}
    for p in PERCENTILES:
        out[f"p{p}"] = percentile(v, p)
    out["max"] = v[-1]
    out["mean"] = round(total / len(v), 1)
    out["total"] = total
    return out
