"""
The transport figures of a recorded run, from a bag whose every delay is known.

The bag is written as the recorder writes one (receive time as the MCAP log time, the DDS
source time as the publish time) with chosen delays per message; the figures must be the
module's reductions of those delays (``delay``: their 5th percentile, ``jitter``: the mean
above it) and the controller's phase the tick's offset after the latest sample.
"""

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
from p3at_nmpc.bag.metadata import TopicInfo
from p3at_nmpc.bag.msgdefs import message_definition
from p3at_nmpc.bag.writer import BagWriter
from p3at_nmpc.benchmarks.transport import main, measure
import pytest
from rclpy.serialization import serialize_message

MS = 1_000_000
T0 = 1_000 * 1_000_000_000
DT = 100 * MS
K = 60
PHASE = 0.3


def _odometry(stamp_ns: int) -> bytes:
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return serialize_message(msg)


def _delays(k: int, base_ms: float, spread_ms: float) -> int:
    """Return a delay [ns] cycling over base, base + spread / 4, ..., base + spread."""
    return int(round((base_ms + spread_ms * (k % 5) / 4) * MS))


def _write(bag_dir, namespace: str = '', early_commands: int = 2) -> dict[str, np.ndarray]:
    """Write K samples; return the delays written per link [s]."""
    prefix = f'/{namespace}/' if namespace else '/'
    odom = message_definition('nav_msgs/msg/Odometry')
    twist = message_definition('geometry_msgs/msg/Twist')
    delays = {'sensors': [], 'odometry': [], 'cmd_vel': []}
    with BagWriter(bag_dir) as writer:
        for name, definition in (('ground_truth/odom', odom), ('odometry/filtered', odom),
                                 ('reference/current', odom), ('cmd_vel', twist)):
            writer.add_topic(TopicInfo(prefix + name, definition))
        for k in range(early_commands):  # sent before the first reference: not a tick's
            writer.write(prefix + 'cmd_vel', T0 - 50 * MS + k, serialize_message(Twist()),
                         publish_time_ns=T0 - 60 * MS)
        for k in range(K):
            t = T0 + k * DT
            writer.write(prefix + 'ground_truth/odom', t + MS, _odometry(t), publish_time_ns=t)
            sensors, odometry = _delays(k, 3.0, 4.0), _delays(k + 2, 0.4, 2.0)
            writer.write(prefix + 'odometry/filtered', t + sensors + odometry, _odometry(t),
                         publish_time_ns=t + sensors)
            tick = t + int(PHASE * DT)
            writer.write(prefix + 'reference/current', tick + MS, _odometry(tick),
                         publish_time_ns=tick)
            solve, wire = _delays(k + 1, 1.5, 1.0), _delays(k + 3, 0.2, 0.8)
            writer.write(prefix + 'cmd_vel', tick + solve + wire, serialize_message(Twist()),
                         publish_time_ns=tick + solve)
            delays['sensors'].append(sensors)
            delays['odometry'].append(odometry)
            delays['cmd_vel'].append(solve + wire)
    return {name: np.array(v) * 1e-9 for name, v in delays.items()}


@pytest.mark.parametrize('namespace', ['', 'robot1'])
def test_each_link_is_its_delays_5th_percentile_and_the_mean_above_it(tmp_path, namespace):
    written = _write(tmp_path / 'bag', namespace)
    figures = measure(tmp_path / 'bag', namespace)
    for link, seconds in written.items():
        base = np.percentile(seconds, 5)
        got = figures[link]
        assert got['n'] == K, link
        assert got['delay'] == pytest.approx(base, abs=1e-12), link
        assert got['jitter'] == pytest.approx(np.mean(seconds - base), abs=1e-12), link
        assert got['p50'] == pytest.approx(np.median(seconds), abs=1e-12), link
        assert got['delay'] <= got['p50'] <= got['p99'] <= seconds.max() + 1e-12
    assert figures['controller_phase']['median'] == pytest.approx(PHASE, abs=1e-9)
    assert figures['controller_phase']['spread'] == pytest.approx(0.0, abs=1e-9)


def test_the_commands_before_the_first_tick_are_not_paired_with_one(tmp_path):
    # Paired from the start instead, every command would take the previous tick's time:
    # 100 ms more than it took.
    _write(tmp_path / 'bag', early_commands=1)
    assert measure(tmp_path / 'bag')['cmd_vel']['p99'] < 0.01


def test_main_prints_the_links_in_milliseconds(tmp_path, capsys):
    _write(tmp_path / 'bag')
    assert main([str(tmp_path / 'bag')]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == ['sensors', 'odometry', 'cmd_vel',
                                                   'controller_phase']
    assert lines[0].split()[1:3] == ['delay', '3.000']  # 3 ms, the least sensors delay
    assert f'n {K}' in lines[0]
    assert lines[3].split()[1:3] == ['median', f'{PHASE:.3f}']


def test_a_directory_without_a_bag_file_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match='no .mcap file'):
        measure(tmp_path)
