"""
Benchmarks behind ``p3at bench``: per-step solve times beside baselines of the same run.

Each benchmark module exposes ``run(quick: bool = False) -> dict[str, dict[str, float]]``
mapping a setup name to the :func:`p3at_nmpc.evaluation.timing.timing_stats` figures of that setup
(plus any extra figures, such as a ratio to the baseline or a tracking RMS).
"""

from __future__ import annotations

from typing import Mapping

__all__ = ['format_table']


def format_table(results: Mapping[str, Mapping[str, float]], title: str = '') -> str:
    """Render benchmark results as a Markdown table (mean, p50, p99, max in ms, extras)."""
    base = ['mean_ms', 'p50_ms', 'p99_ms', 'max_ms']
    extras = sorted({k for r in results.values() for k in r} - set(base) - {'n'})
    header = ['setup'] + base + extras
    lines = [f'### {title}', ''] if title else []
    lines += ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for name, r in results.items():
        cells = [name] + [_fmt(r.get(k)) for k in base + extras]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _fmt(value: object) -> str:
    if value is None:
        return ''
    if isinstance(value, float):
        return f'{value:.4g}'
    return str(value)
