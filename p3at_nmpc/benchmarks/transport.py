"""
The transport of a recorded DDS run, in the terms of the simulation's model.

The model is :mod:`p3at_nmpc.loop.transport`.

The recorder stores every message with its receive time (the MCAP log time) and its DDS
source timestamp (the MCAP publish time).  From a bag of ``p3at launch``:

- ``sensors``: the sample to the estimate published -- an ``odometry/filtered`` message's
  publish time minus its header stamp (the sample it fused);
- ``odometry``: the estimate to a subscriber -- its log time minus its publish time;
- ``cmd_vel``: the controller's tick to a subscriber -- a ``cmd_vel`` message's publish time
  minus the stamp of the ``reference/current`` of the same tick (the tick's time), plus its
  own log time minus publish time;
- the controller's phase: the tick's time after the latest sample, as a fraction of dt.

Each link is given as the model takes it: ``delay`` is the 5th percentile (the part every
message pays) and ``jitter`` the mean of what lies above it (the exponential tail).

``python -m p3at_nmpc.benchmarks.transport BAG_DIR [--namespace NS]`` prints them.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np

__all__ = ['measure', 'main']


def _streams(bag_dir: Path, topics: set[str]) -> dict[str, list[tuple[int, int, object]]]:
    """Return ``topic -> [(log_ns, publish_ns, message)]`` read straight from the MCAP file."""
    out: dict[str, list] = {t: [] for t in topics}
    files = sorted(bag_dir.glob('*.mcap'))
    if not files:
        raise FileNotFoundError(f'no .mcap file in {bag_dir}')
    with open(files[0], 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=sorted(topics)):
            out[channel.topic].append((message.log_time, message.publish_time, decoded))
    return out


def _link(seconds: np.ndarray) -> dict[str, float]:
    base = float(np.percentile(seconds, 5))
    return {'delay': base, 'jitter': float(np.mean(seconds - base)),
            'p50': float(np.median(seconds)), 'p99': float(np.percentile(seconds, 99)),
            'n': int(seconds.size)}


def _stamp(msg: object) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def measure(bag_dir: Path, namespace: str = '') -> dict[str, dict[str, float]]:
    """Return the links' figures of the module text, in seconds."""
    prefix = f'/{namespace.strip("/")}/' if namespace.strip('/') else '/'
    names = {key: prefix + key for key in ('odometry/filtered', 'cmd_vel', 'reference/current',
                                           'ground_truth/odom')}
    s = _streams(Path(bag_dir), set(names.values()))
    odom = s[names['odometry/filtered']]
    sensors = np.array([(pub - _stamp(m)) for _, pub, m in odom]) * 1e-9
    odometry = np.array([(log - pub) for log, pub, _ in odom]) * 1e-9
    ticks = [_stamp(m) for _, _, m in s[names['reference/current']]]
    commands = s[names['cmd_vel']]
    start = max(0, len(commands) - len(ticks))  # commands sent before the first reference
    pairs = list(zip(commands[start:], ticks))
    cmd = np.array([(pub - tick) + (log - pub) for (log, pub, _), tick in pairs]) * 1e-9
    samples = np.array(sorted(_stamp(m) for _, _, m in s[names['ground_truth/odom']]))
    dt = float(np.median(np.diff(samples))) * 1e-9
    latest = samples[np.searchsorted(samples, ticks, side='right') - 1]
    phase = ((np.array(ticks) - latest) * 1e-9) / dt
    return {'sensors': _link(sensors), 'odometry': _link(odometry), 'cmd_vel': _link(cmd),
            'controller_phase': {'median': float(np.median(phase)),
                                 'spread': float(np.percentile(phase, 95) -
                                                 np.percentile(phase, 5))}}


def main(argv: list[str] | None = None) -> int:
    """Print the figures of a bag (milliseconds)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('bag', type=Path)
    parser.add_argument('--namespace', default='')
    args = parser.parse_args(argv)
    for name, figures in measure(args.bag, args.namespace).items():
        scale = 1.0 if name == 'controller_phase' else 1e3
        print(f'{name:17s} ' + '  '.join(
            f'{k} {v * scale:.3f}' if k != 'n' else f'n {v}' for k, v in figures.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
