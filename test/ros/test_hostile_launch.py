"""
``p3at launch`` owns its nodes, also when it is signalled or killed (issue 16, finding 1).

Measured before: SIGTERM or SIGHUP ended the launcher in 0.12 s (status 143 / 129) and left
the recorder, plant, estimator and controller running, re-parented to PID 1; Ctrl-C worked
but printed a traceback.  Each test runs the real launcher with real nodes over real DDS,
signals it once it runs, and asserts from outside: which processes are left (found by the
launcher's pid in their environment), the exit status, the launcher's output, and the bag,
read by the independent reader.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from p3at_nmpc.app.launcher import PARENT_PID_ENV
from p3at_nmpc.bag.reader import read_bag
import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: A bound that tells "the nodes stopped" from "they were left running" (measured below).
GONE_BOUND = 30.0


def _alive(pid: int) -> bool:
    """Return whether process ``pid`` runs (a zombie, dead but not reaped, does not)."""
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != 'Z'


def _children(launcher: int) -> dict[int, str]:
    """Return the node processes started by ``launcher``: pid -> module, from /proc."""
    mark = f'{PARENT_PID_ENV}={launcher}'.encode()
    found = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / 'environ').read_bytes().split(b'\0')
            cmdline = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if mark in environ and b'-m' in cmdline:
            found[int(entry.name)] = cmdline[cmdline.index(b'-m') + 1].decode()
    return found


class Launch:
    """A ``p3at launch`` process, its output in files."""

    def __init__(self, out: Path, *options: str) -> None:
        """Start ``p3at launch --out OUT --no-report OPTIONS``."""
        self.out = out
        self.log = out.parent / (out.name + '.launch.log')
        with open(self.log, 'wb') as log:
            self.process = subprocess.Popen(
                [sys.executable, '-m', 'p3at_nmpc.app.cli', 'launch', '--out', str(out),
                 '--no-report', *options], stdout=log, stderr=subprocess.STDOUT)

    def output(self) -> str:
        return self.log.read_text(errors='replace')

    def wait_running(self, timeout: float = 180.0) -> dict[int, str]:
        """Wait until every node is up and the run started; return the node processes."""
        deadline = time.monotonic() + timeout
        while 'every node is up' not in self.output():
            assert self.process.poll() is None, self.output()
            assert time.monotonic() < deadline, self.output()
            time.sleep(0.1)
        time.sleep(2.0)  # the robot drives, the recorder records
        children = _children(self.process.pid)
        assert sorted(children.values()) == sorted(
            f'p3at_nmpc.ros.{name}' for name in ('recorder_node', 'plant_node', 'mhe_node',
                                                 'nmpc_node')), children
        return children

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()


@pytest.fixture
def launch(tmp_path):
    """Return a function starting ``p3at launch``; whatever it left is killed afterwards."""
    started = []

    def start(*options: str) -> Launch:
        started.append(Launch(tmp_path / f'run{len(started)}', *options))
        return started[-1]

    yield start
    for run in started:
        children = _children(run.process.pid)
        run.stop()
        for pid in children:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def _wait_gone(pids, timeout: float) -> float:
    """Wait until no process of ``pids`` runs; return the seconds it took (inf: never)."""
    start = time.monotonic()
    while any(_alive(pid) for pid in pids):
        if time.monotonic() - start > timeout:
            return float('inf')
        time.sleep(0.05)
    return time.monotonic() - start


def _check_bag(bag: Path) -> dict[str, int]:
    """Assert a closed, valid v9 bag whose counts the independent reader confirms."""
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert info['version'] == 9 and info['relative_file_paths'] == ['bag_0.mcap']
    read = read_bag(bag)
    assert {topic: len(messages) for topic, messages in read.items()} == counts
    for topic in ('/cmd_vel', '/ground_truth/odom', '/odometry/filtered'):
        assert counts.get(topic, 0) > 10, counts
    return counts


def test_a_launcher_killed_with_9_leaves_nodes_that_stop_themselves(launch):
    run = launch('--duration', '120')
    children = run.wait_running()
    run.process.kill()
    run.process.wait()
    took = _wait_gone(children, GONE_BOUND)
    print(f'\nkill -9: the {len(children)} nodes stopped themselves within {took:.2f} s')
    assert took < GONE_BOUND, {pid: name for pid, name in children.items() if _alive(pid)}
    logs = {p.name: p.read_text(errors='replace') for p in (run.out / 'logs').glob('*.log')}
    assert not any('Traceback' in log for log in logs.values()), logs
    assert all('the launcher (process' in log for log in logs.values()), logs
    _check_bag(run.out / 'bag')


@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signalled_launcher_stops_every_node_in_order_and_closes_the_bag(launch, signum):
    run = launch('--duration', '120')
    children = run.wait_running()
    signalled = time.monotonic()
    run.process.send_signal(signum)
    if signum == signal.SIGTERM:  # more signals while it stops the nodes: ignored
        time.sleep(0.3)
        run.process.send_signal(signal.SIGINT)
        run.process.send_signal(signal.SIGHUP)
    status = run.process.wait(timeout=GONE_BOUND)
    took = time.monotonic() - signalled
    name = signal.Signals(signum).name
    print(f'\n{name}: p3at launch exited {status} after {took:.2f} s')
    output = run.output()
    assert status == 128 + signum, output
    assert not [pid for pid in children if _alive(pid)], children
    assert 'Traceback' not in output, output
    assert f'stopped by {name}: every node stopped, the bag is closed' in output, output
    counts = _check_bag(run.out / 'bag')
    read = read_bag(run.out / 'bag', ['/cmd_vel', '/ground_truth/odom'])
    last_command_at, last_command = read['/cmd_vel'][-1]
    assert (last_command.linear.x, last_command.angular.z) == (0.0, 0.0), last_command
    # The controller stopped first: the plant ran on after its zero command, and the
    # recorder, stopped last, recorded both.
    assert read['/ground_truth/odom'][-1][0] > last_command_at, counts
