"""Per-step timing statistics, as every benchmark and report prints them."""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ['timing_stats']


def timing_stats(seconds: Sequence[float]) -> dict[str, float]:
    """Summarise per-step times given in seconds as ``mean_ms, p50_ms, p99_ms, max_ms, n``."""
    ms = np.asarray(seconds, dtype=float) * 1e3
    if ms.size == 0:
        return {'mean_ms': float('nan'), 'p50_ms': float('nan'), 'p99_ms': float('nan'),
                'max_ms': float('nan'), 'n': 0}
    return {'mean_ms': float(ms.mean()), 'p50_ms': float(np.percentile(ms, 50)),
            'p99_ms': float(np.percentile(ms, 99)), 'max_ms': float(ms.max()),
            'n': int(ms.size)}
