"""``p3at bench``: every benchmark's per-step figures, printed and optionally saved as JSON."""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

from ..benchmarks import format_table

__all__ = ['add_arguments', 'run']

#: Benchmark name -> module with ``run(quick) -> {setup: figures}``.
BENCHMARKS = {'control': 'p3at_nmpc.benchmarks.control',
              'estimation': 'p3at_nmpc.benchmarks.estimation'}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Return the options of ``p3at bench`` (docs/design.md, sections 3 and 6)."""
    parser.add_argument('--json', type=Path, default=None,
                        help='also write {setup: {mean_ms, p50_ms, p99_ms, max_ms, ...}}')
    parser.add_argument('--only', choices=sorted(BENCHMARKS), action='append', default=None,
                        help='run only this benchmark (repeatable)')
    parser.add_argument('--quick', action='store_true',
                        help='fewer steps: a smoke run, not figures to quote')


def run(args: argparse.Namespace) -> int:
    """Run the benchmarks in turn and print one Markdown table each."""
    results: dict[str, dict] = {}
    for name in args.only or list(BENCHMARKS):
        figures = importlib.import_module(BENCHMARKS[name]).run(quick=args.quick)
        print(format_table(figures, title=name), flush=True)
        print()
        results.update(figures)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
        print(f'wrote {args.json}')
    return 0
