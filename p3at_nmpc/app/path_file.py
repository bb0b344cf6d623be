"""
Path files: a route written down, for ``path.file``, ``p3at path send`` and ``--path``.

Two formats, told apart by the file's suffix (``.csv``, else YAML):

- YAML: a list of points ``[x, y]`` or poses ``[x, y, yaw]``, either at the top level or
  under ``poses:``; or ``x: [...]`` and ``y: [...]`` (and optionally ``yaw: [...]``) lists;
  an optional ``frame_id:`` (default ``odom``).  Read under the parameter files' limits
  (:mod:`.params_file`: 1 MiB, lists of 10,000).
- CSV: one ``x, y[, yaw]`` row per pose; ``#`` comments and a header row are skipped.

A pose without a heading points along the route (to the next point; the last one along the
last leg).  Values are checked as a planner's path is (:func:`~p3at_nmpc.paths.route.check_route`)
when the controller receives them; here only that they are numbers.
"""

from __future__ import annotations

import csv
import io
import os
from typing import Any

import numpy as np

from .params_file import check_yaml_text, LIMITS, load_yaml, read_text_file
from ..config import ConfigError

__all__ = ['read_path_file', 'offer_path_file', 'parse_points', 'with_headings']


def with_headings(points: np.ndarray) -> np.ndarray:
    """Return poses (n, 3) for points (n, 2): each heading along the route's next leg."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(points) < 2:
        return np.column_stack([points, np.zeros(len(points))])
    legs = np.diff(points, axis=0)
    yaw = np.arctan2(legs[:, 1], legs[:, 0])
    return np.column_stack([points, np.concatenate([yaw, yaw[-1:]])])


def _poses(rows: list[Any], source: str) -> np.ndarray:
    """Return poses (n, 3) from rows of 2 or 3 numbers (all alike)."""
    widths = {len(r) if isinstance(r, (list, tuple)) else -1 for r in rows}
    if not rows:
        return np.zeros((0, 3))
    if len(widths) != 1 or widths.pop() not in (2, 3):
        raise ConfigError(f'{source}: every pose must be [x, y] or [x, y, yaw], all alike')
    for row in rows:  # numpy would read '1' and true as numbers
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in row):
            raise ConfigError(f'{source}: a pose holds something that is not a number: '
                              f'{_shown(row)}')
    try:
        values = np.array(rows, dtype=float)
    except OverflowError:
        raise ConfigError(f'{source}: a pose holds a number too large for a float') from None
    return values if values.shape[1] == 3 else with_headings(values)


def _shown(row: Any) -> str:
    """Return a pose as one short line (for an error message)."""
    text = ' '.join(repr(list(row)).split())
    return text if len(text) <= 60 else text[:57] + '...'


def parse_points(texts: list[str], source: str = 'points') -> np.ndarray:
    """Return poses from ``'x,y[,yaw]'`` texts (the command line's points)."""
    rows = []
    for text in texts:
        try:
            rows.append([float(v) for v in text.split(',')])
        except ValueError:
            raise ConfigError(f'{source}: {text!r} is not x,y or x,y,yaw') from None
    return _poses(rows, source)


def _from_yaml(data: Any, source: str) -> tuple[np.ndarray, str]:
    frame = 'odom'
    if isinstance(data, dict):
        frame = data.get('frame_id', frame)
        if not isinstance(frame, str):
            raise ConfigError(f'{source}: frame_id must be a string')
        if 'poses' in data:
            data = data['poses']
        elif 'x' in data and 'y' in data:
            columns = [data['x'], data['y']] + ([data['yaw']] if 'yaw' in data else [])
            if not all(isinstance(c, list) for c in columns) or \
                    len({len(c) for c in columns}) != 1:
                raise ConfigError(f'{source}: x, y (and yaw) must be lists of one length')
            data = [list(r) for r in zip(*columns)]
        else:
            raise ConfigError(f'{source}: expected a list of poses, poses:, or x: and y:')
    if not isinstance(data, list):
        raise ConfigError(f'{source}: expected a list of poses')
    return _poses(data, source), frame


def _from_csv(text: str, source: str) -> np.ndarray:
    try:
        rows = _csv_rows(text, source)
    except csv.Error as err:  # a NUL byte, a cell over the csv module's field limit
        raise ConfigError(f'{source}: not CSV: {err}') from None
    return _poses(rows, source)


def _csv_rows(text: str, source: str) -> list[list[float]]:
    rows: list[list[float]] = []
    for number, row in enumerate(csv.reader(io.StringIO(text)), start=1):
        cells = [c.strip() for c in row]
        if not cells or not cells[0] or cells[0].startswith('#'):
            continue
        try:
            rows.append([float(c) for c in cells if c])
        except ValueError:
            if rows:
                raise ConfigError(f'{source}:{number}: {",".join(cells)!r} is not '
                                  'x,y[,yaw]') from None
            continue  # a header row
        if len(rows) > LIMITS.max_list_length:
            raise ConfigError(f'{source}: more than {LIMITS.max_list_length} poses')
    return rows


def read_path_file(path: str | os.PathLike[str]) -> tuple[np.ndarray, str]:
    """Return the poses (n, 3) ``[x, y, yaw]`` and the frame of a path file (ConfigError)."""
    source = os.fspath(path)
    text = read_text_file(source, 'path file')
    if source.lower().endswith('.csv'):
        return _from_csv(text, source), 'odom'
    check_yaml_text(text, source)
    return _from_yaml(load_yaml(text, source), source)


def offer_path_file(loop: Any, path: str) -> None:
    """Give a control loop the route of ``path.file`` (ConfigError naming it if refused)."""
    poses, frame = read_path_file(path)
    reason = loop.on_path(poses, frame)
    if reason is not None:
        raise ConfigError(f"parameter 'path.file' = {path!r}: {reason}")
