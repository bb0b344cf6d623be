"""
Bad-input fuzzing of every message handler of the nodes (issue 6).

The real node classes run in this process with ``config/p3at.yaml`` and ``use_sim_time``
(the test owns the clock, so that pairing timeouts, watchdogs and odometry ages are
deterministic); their subscription callbacks are called directly with generated messages
(:mod:`fuzz_strategies`), and after every input the node's observable state must stay sane:

- plant: a command with a non-finite v or w is rejected and counted, and the held command
  is zero; the held command is finite and clipped into the bounds (15) when integrated;
  the true state stays finite; its counters only grow;
- estimators (EKF, MHE): the estimate is finite and its covariance symmetric positive
  definite; messages_rejected, points_skipped and the estimator's counters only grow;
- controllers (NMPC, DFL): a bad odometry is rejected and counted; after it, one control
  tick, whose ``cmd_vel`` (received over DDS) is finite and within the bounds (15), or
  zero, and whose ``reference/current`` and predicted path are finite;
- recorder: whatever bytes and message info arrive are written, and read back;
- every node: no exception escapes a callback, and its diagnostics' numbers are finite.

Each example hands a handler two inputs: the drawn message and a variant of it with a few
leaves replaced (:func:`fuzz_strategies.variant`).  A node keeps its state from one input
to the next (that is what a handler meets in the field) and is built anew every 1000
inputs, so that one poisoned state does not hide the others.  Without shrinking (a shrunk
example would meet another state), a failure reports the inputs since the node was built;
``FUZZ_DUMP=FILE`` pickles them all for a replay.  The slow variants hand at least 10,000
inputs to every handler; ``pytest -s`` prints the counts.

The last section holds the minimal reproducers of what the fuzzing found.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
import time
from typing import Any, Callable

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist, TwistStamped
from hypothesis import strategies as st
from mcap.exceptions import EndOfFile
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from nav_msgs.msg import Odometry
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.ekf import Ekf
from p3at_nmpc.estimation.mhe import Mhe
from p3at_nmpc.interfaces import Measurement
from p3at_nmpc.model import landmark_measurement_np
from p3at_nmpc.ros.conversions import MessageError, odometry_msg, pose_from_odometry
from p3at_nmpc.ros.dfl_node import DflNode
from p3at_nmpc.ros.ekf_node import EkfNode
from p3at_nmpc.ros.mhe_node import MheNode
from p3at_nmpc.ros.nmpc_node import NmpcNode
from p3at_nmpc.ros.plant_node import PlantNode
from p3at_nmpc.ros.recorder_node import RecorderNode
import pytest
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rclpy.time import Time as RosTime
from std_msgs.msg import String
from support.fuzz_strategies import (BUDGETS, check_counters, check_diagnostics,
                                     check_estimate, cloud64, clouds, fuzz_until, Harness, imus,
                                     INPUTS, NS, odometries, Outputs, ros_session, Stamp,
                                     stamps, T0, twist_stampeds, twists, valid_heading,
                                     valid_landmarks, variant)

pytestmark = pytest.mark.ros

#: Every node runs in this namespace, so no other test process's topics can mix in.
NAMESPACE = f'fuzz_{os.getpid()}'
#: Seeds of the variants and of the plausible partners.
SEEDS = st.integers(0, 2 ** 32 - 1)
#: Gaps between two inputs [s]: mostly a sample, sometimes none, a stall, or time backwards.
GAPS = st.sampled_from((0.1,) * 8 + (0.0, 0.01, 0.05, 0.6, 3.0, -0.3))


@pytest.fixture(scope='module', autouse=True)
def ros():
    """Run this module's nodes on the shipped parameters and on the test's clock."""
    with ros_session('-p', 'use_sim_time:=true', '-r', f'__ns:=/{NAMESPACE}'):
        yield
    print('\ninputs per handler:')
    for key, count in sorted(INPUTS.items()):
        print(f'  {key}: {count}')


def run_handler(harness: Harness, key: str, budget: int, strategy: st.SearchStrategy,
                body: Callable[[Any], None]) -> None:
    """Fuzz one handler (two inputs per example) and check that it met ``budget`` inputs."""
    if harness.failed:  # an earlier test left it in a failed state
        harness.renew()
    start_rejected, began = INPUTS[key + ' (rejected)'], time.perf_counter()
    count = fuzz_until(key, budget, lambda: INPUTS[key], 2, strategy, body)
    rejected = INPUTS[key + ' (rejected)'] - start_rejected
    print(f'\n{key}: {count} inputs ({rejected} rejected) in '
          f'{time.perf_counter() - began:.1f} s')
    assert count >= budget


# --- plant_node ----------------------------------------------------------------------------------


@pytest.fixture(scope='module')
def plant() -> Harness:
    """Return the plant node under fuzz."""
    return Harness(PlantNode)


@dataclass
class PlantStep:
    """One command to the plant, after a gap, then one integration tick."""

    msg: Twist | TwistStamped
    gap: float
    seed: int  # of the variant


def plant_counters(node: PlantNode) -> dict[str, int]:
    """Return the plant's counters."""
    return {'cmd_vel_rejected': node.loop.cmd_vel_rejected,
            'cmd_vel_stale': node.loop.mux.commands_stale,
            'watchdog_stops': node.loop.watchdog_stops, 'collisions': node.plant.collisions}


@pytest.mark.parametrize('budget', BUDGETS)
def test_plant_cmd_vel(budget, plant):
    """A bad cmd_vel is rejected, a stale one refused, each counted; the command stays sane."""
    h = plant

    def one(node: PlantNode, msg: Twist | TwistStamped) -> None:
        before = plant_counters(node)
        held = node.loop.mux.command_of(0).copy()
        h.deliver('p3at_plant.cmd_vel', lambda m: node._on_command(0, m, None), msg)
        twist = msg.twist if isinstance(msg, TwistStamped) else msg
        stamp = (msg.header.stamp.sec * NS + msg.header.stamp.nanosec
                 if isinstance(msg, TwistStamped) else 0)
        stale = stamp != 0 and h.now - stamp > node.config('plant').cmd_vel_timeout * NS
        bad = not stale and not (math.isfinite(twist.linear.x) and math.isfinite(twist.angular.z))
        INPUTS['p3at_plant.cmd_vel (rejected)'] += bad
        INPUTS['p3at_plant.cmd_vel (stale)'] += stale
        h.check(node.loop.cmd_vel_rejected == before['cmd_vel_rejected'] + bad,
                lambda: (f'cmd_vel_rejected {before["cmd_vel_rejected"]} -> '
                         f'{node.loop.cmd_vel_rejected} for a {"bad" if bad else "good"} command'))
        h.check(node.loop.mux.commands_stale == before['cmd_vel_stale'] + stale,
                lambda: (f'cmd_vel_stale {before["cmd_vel_stale"]} -> '
                         f'{node.loop.mux.commands_stale} for a command stamped {stamp} ns '
                         f'at {h.now} ns'))
        expected = (held if stale else [0.0, 0.0] if bad
                    else [twist.linear.x, twist.angular.z])
        h.check(np.array_equal(node.loop.mux.command_of(0), expected),
                lambda: f'held command {node.loop.mux.command_of(0)}, expected {expected}')
        h.advance(0.01)
        h.call('p3at_plant._tick', node._tick)
        h.check(np.all(np.isfinite(node.loop.mux.command_of(0))),
                lambda: f'held command {node.loop.mux.command_of(0)}')
        shared = node.config('shared')
        u = node.plant.clip(node.loop.mux.command_of(0))
        h.check(shared.v_min <= u[0] <= shared.v_max and abs(u[1]) <= shared.w_max,
                lambda: f'clipped command {u} outside the bounds')
        p = node.plant
        h.check(np.all(np.isfinite(p.state)) and math.isfinite(p.t) and
                np.all(np.isfinite(p.velocity())),
                lambda: f'plant state {p.state}, t {p.t}, velocity {p.velocity()}')
        check_counters(h, before, plant_counters(node))
        check_diagnostics(h)

    def body(step: PlantStep) -> None:
        node = h.begin()
        h.advance(step.gap)
        one(node, step.msg)
        h.advance(0.09)
        one(node, variant(step.msg, step.seed))

    steps = st.builds(PlantStep, msg=st.one_of(twists(), twist_stampeds()), gap=GAPS,
                      seed=SEEDS)
    run_handler(h, 'p3at_plant.cmd_vel', budget, steps, body)


# --- ekf_node, mhe_node --------------------------------------------------------------------------


@pytest.fixture(scope='module')
def ekf() -> Harness:
    """Return the EKF node under fuzz."""
    return Harness(EkfNode)


@pytest.fixture(scope='module')
def mhe() -> Harness:
    """Return the MHE node under fuzz."""
    return Harness(MheNode)


@dataclass
class EstimatorStep:
    """A fuzzed message for one handler, with a plausible command and partner around it."""

    msg: Any
    stamp: Stamp
    gap: float
    command: float | None  # a plausible forward speed commanded first, or none
    partner: bool  # the other sensor's plausible message of the same stamp follows
    seed: int  # of the partner's values


def estimator_steps(handler: str) -> st.SearchStrategy[EstimatorStep]:
    """Return steps for one of the estimator's handlers."""
    msgs = {'cmd_vel': st.one_of(twists(), twist_stampeds()), 'sensors/heading': imus(),
            'sensors/landmarks': clouds()}[handler]
    return st.builds(
        EstimatorStep, msg=msgs, stamp=stamps(), gap=GAPS,
        command=st.one_of(st.none(), st.floats(0.0, 2.0)), partner=st.booleans(),
        seed=SEEDS)


def estimator_counters(node: Any) -> dict[str, int]:
    """Return the estimator node's counters."""
    stats = node.estimator.stats
    return {'messages_rejected': node.loop.messages_rejected,
            'points_skipped': node.loop.points_skipped,
            'measurements_used': stats.measurements_used,
            'elements_skipped': stats.elements_skipped,
            'measurements_dropped': stats.measurements_dropped}


def estimator_body(h: Harness, handler: str) -> Callable[[EstimatorStep], None]:
    """Return the fuzz body of one estimator handler: the drawn message, then a variant."""
    name = h.node.get_name()
    key = f'{name}.{handler}'

    def one(node: Any, step: EstimatorStep, msg: Any, stamp: Time) -> None:
        callbacks = {'cmd_vel': lambda m: node._on_cmd_vel(0, m, None),
                     'sensors/heading': node._on_heading, 'sensors/landmarks': node._on_landmarks}
        before = estimator_counters(node)
        rejected = node.loop.messages_rejected
        h.deliver(key, callbacks[handler], msg)
        INPUTS[f'{key} (rejected)'] += node.loop.messages_rejected > rejected
        if step.partner:
            rng = np.random.default_rng(step.seed)
            if handler != 'sensors/heading':
                h.call(f'{name}._on_heading (plausible)', node._on_heading,
                       valid_heading(stamp, rng.uniform(-math.pi, math.pi)))
            if handler != 'sensors/landmarks':
                h.call(f'{name}._on_landmarks (plausible)', node._on_landmarks,
                       valid_landmarks(stamp, rng.random(4) < 0.7, rng.uniform(0.5, 12.0, 4),
                                       rng.uniform(-math.pi, math.pi, 4)))
        h.advance(0.06)
        h.call(f'{name}._fuse_waiting', node._fuse_waiting)
        check_estimate(h)
        check_counters(h, before, estimator_counters(node))
        check_diagnostics(h)

    def body(step: EstimatorStep) -> None:
        node = h.begin()
        h.advance(step.gap)
        if step.command is not None:
            command = Twist()
            command.linear.x, command.angular.z = step.command, 0.3
            h.call(f'{name}._on_cmd_vel (plausible)', lambda m: node._on_cmd_vel(0, m, None),
                   command)
        msg = step.msg
        if handler == 'cmd_vel':
            if isinstance(msg, TwistStamped):
                msg.header.stamp = h.stamp(step.stamp)
            stamp = h.stamp(Stamp())
        else:
            msg.header.stamp = stamp = h.stamp(step.stamp)
        one(node, step, msg, stamp)
        h.advance(0.04)
        again = variant(msg, step.seed)
        one(node, step, again, again.header.stamp if handler != 'cmd_vel' else
            h.stamp(Stamp()))

    return body


HANDLERS = ('cmd_vel', 'sensors/heading', 'sensors/landmarks')


@pytest.mark.parametrize('budget', BUDGETS)
@pytest.mark.parametrize('handler', HANDLERS)
def test_ekf_handlers(budget, handler, ekf):
    """Whatever arrives, the EKF's estimate stays finite with a definite covariance."""
    run_handler(ekf, f'ekf_estimator.{handler}', budget, estimator_steps(handler),
                estimator_body(ekf, handler))


@pytest.mark.parametrize('budget', BUDGETS)
@pytest.mark.parametrize('handler', HANDLERS)
def test_mhe_handlers(budget, handler, mhe):
    """Whatever arrives, the MHE's estimate stays finite with a definite covariance."""
    run_handler(mhe, f'mhe_estimator.{handler}', budget, estimator_steps(handler),
                estimator_body(mhe, handler))


# --- nmpc_node, dfl_node -------------------------------------------------------------------------


@pytest.fixture(scope='module')
def outputs():
    """Yield the probe of the controllers' outputs."""
    probe = Outputs()
    yield probe
    probe.executor.shutdown()
    probe.node.destroy_node()


def controller_harness(factory: Callable[..., Node], outputs: Outputs) -> Harness:
    """Build a controller harness whose nodes the probe hears (their timers not running)."""
    def build() -> Node:
        node = factory()
        node.timer.cancel()  # the test runs the control steps itself
        return node

    def ready(node: Node) -> None:
        for _ in range(100):  # wait for discovery: a tick's command must reach the probe
            outputs.clear()
            node._on_timer()
            if outputs.wait({'cmd_vel': 1}, 0.1):
                break
        outputs.clear()

    return Harness(build, ready)


@pytest.fixture(scope='module')
def nmpc(outputs) -> Harness:
    """Return the NMPC node under fuzz."""
    return controller_harness(NmpcNode, outputs)


@pytest.fixture(scope='module')
def dfl(outputs) -> Harness:
    """Return the DFL node under fuzz."""
    return controller_harness(DflNode, outputs)


@dataclass
class ControllerStep:
    """A fuzzed odometry message after a gap, then one control tick ``age`` later."""

    msg: Odometry
    gap: float
    age: float
    seed: int  # of the variant


def pose_finite(pose: Any) -> bool:
    """Whether a geometry_msgs/Pose is finite."""
    p, q = pose.position, pose.orientation
    return all(math.isfinite(v) for v in (p.x, p.y, p.z, q.x, q.y, q.z, q.w))


def controller_body(h: Harness, outputs: Outputs) -> Callable[[ControllerStep], None]:
    """Return the fuzz body of a controller's odometry handler and control tick."""
    name = h.node.get_name()

    def body(step: ControllerStep) -> None:
        node = h.begin()
        h.advance(step.gap)
        one(node, step.msg, step.age)
        h.advance(0.1)
        one(node, variant(step.msg, step.seed), 0.0)

    def one(node: Any, msg: Odometry, age: float) -> None:
        rejected = node.loop.estimates_rejected
        h.deliver(f'{name}.odometry/filtered', node._on_odometry, msg)
        try:
            pose_from_odometry(msg)
            bad = False
        except MessageError:
            bad = True
        INPUTS[f'{name}.odometry/filtered (rejected)'] += bad
        h.check(node.loop.estimates_rejected == rejected + bad,
                lambda: (f'odometry_rejected {rejected} -> {node.loop.estimates_rejected} for a '
                         f'{"bad" if bad else "good"} message'))
        h.advance(age)
        counts = {t: len(m) for t, m in outputs.messages.items()}
        INPUTS[f'{name}.control_timer'] += 1
        h.call(f'{name}._on_timer', node._on_timer)
        expected = {'cmd_vel': counts['cmd_vel'] + 1}
        if not node.loop._waiting:
            expected['reference/current'] = counts['reference/current'] + 1
            if node._predicted_pub is not None and len(node.loop.info.predicted):
                expected['controller/predicted_path'] = \
                    counts['controller/predicted_path'] + 1
        h.check(outputs.wait(expected), lambda: f'the tick published {expected} - {counts}?')
        cmd = outputs.messages['cmd_vel'][-1]
        v, w = cmd.linear.x, cmd.angular.z
        shared = node.config('shared')
        h.check(math.isfinite(v) and math.isfinite(w), lambda: (
            f'cmd_vel not finite: v {v}, w {w} '
            f'({node.loop.info.status if node.loop.info else "no step yet"})'))
        h.check((v == 0.0 and w == 0.0) or
                (shared.v_min <= v <= shared.v_max and abs(w) <= shared.w_max),
                lambda: f'cmd_vel outside the bounds: v {v}, w {w}')
        h.check(cmd.linear.y == cmd.linear.z == cmd.angular.x == cmd.angular.y == 0.0,
                lambda: f'cmd_vel has other components: {cmd}')
        if 'reference/current' in expected:
            ref = outputs.messages['reference/current'][-1]
            h.check(pose_finite(ref.pose.pose) and math.isfinite(ref.twist.twist.linear.x)
                    and math.isfinite(ref.twist.twist.angular.z),
                    lambda: f'reference/current not finite: {ref.pose.pose} {ref.twist.twist}')
        if 'controller/predicted_path' in expected:
            path = outputs.messages['controller/predicted_path'][-1]
            h.check(all(pose_finite(p.pose) for p in path.poses),
                    'controller/predicted_path not finite')
        for received in outputs.messages.values():
            del received[:-1]
        check_diagnostics(h)

    return body


def controller_steps() -> st.SearchStrategy[ControllerStep]:
    """Return odometry inputs with the gaps and ages around them."""
    return st.builds(ControllerStep, msg=odometries(), gap=GAPS,
                     age=st.sampled_from((0.0,) * 8 + (0.02, 0.49, 0.51, 2.0)), seed=SEEDS)


@pytest.mark.parametrize('budget', BUDGETS)
def test_nmpc_odometry_and_tick(budget, nmpc, outputs):
    """Whatever odometry arrives, the NMPC's next command is finite and bounded, or zero."""
    run_handler(nmpc, 'nmpc_controller.odometry/filtered', budget, controller_steps(),
                controller_body(nmpc, outputs))


@pytest.mark.parametrize('budget', BUDGETS)
def test_dfl_odometry_and_tick(budget, dfl, outputs):
    """Whatever odometry arrives, the DFL's next command is finite and bounded, or zero."""
    run_handler(dfl, 'dfl_controller.odometry/filtered', budget, controller_steps(),
                controller_body(dfl, outputs))


# --- recorder_node ---------------------------------------------------------------------------


@pytest.fixture(scope='module')
def recorder(tmp_path_factory):
    """Yield a recorder that records one topic of a test publisher, and that publisher."""
    bag = tmp_path_factory.mktemp('fuzz_recorder') / 'bag'
    h = Harness(lambda: RecorderNode(parameter_overrides=[
        Parameter('output', value=str(bag)), Parameter('topics', value=['fuzz/chatter'])]),
        renew=10 ** 9)
    talker = Node('fuzz_talker')
    publisher = talker.create_publisher(String, 'fuzz/chatter', 10)
    topic = publisher.topic_name
    deadline = time.monotonic() + 20.0
    while topic not in h.node._recorded and time.monotonic() < deadline:
        publisher.publish(String(data='hello'))
        h.node.discover()
        time.sleep(0.05)
    assert topic in h.node._recorded, 'the recorder did not discover the test topic'
    yield h, topic, bag
    h.node.destroy_node()
    talker.destroy_node()


@dataclass
class RecorderStep:
    """Serialized bytes (anything) and the message info rmw hands over, after a gap."""

    data: bytes
    info: dict[str, int]
    gap: float


def recorder_steps() -> st.SearchStrategy[RecorderStep]:
    """Return raw messages: empty, garbage, or a real CDR prefix, with any info."""
    int64 = st.one_of(st.sampled_from((0, 1, -1, 2 ** 63 - 1, -2 ** 63, 10 ** 18)),
                      st.integers(-2 ** 63, 2 ** 63 - 1))
    info = st.fixed_dictionaries({}, optional={
        'source_timestamp': int64, 'received_timestamp': int64,
        'publication_sequence_number': int64, 'reception_sequence_number': int64})
    data = st.one_of(st.binary(max_size=64), st.binary(max_size=2048),
                     st.just(serialize_message(String(data='x' * 100))))
    return st.builds(RecorderStep, data=data, info=info, gap=GAPS)


@pytest.mark.parametrize('budget', BUDGETS)
def test_recorder_message(budget, recorder):
    """Whatever bytes and info arrive, the recorder writes them and the bag reads back."""
    h, topic, bag = recorder
    key = 'p3at_recorder.message'

    def body(step: RecorderStep) -> None:
        node = h.begin()
        h.advance(step.gap)
        one(node, step.data, step.info)
        h.advance(0.01)
        one(node, bytes(reversed(step.data)), {k: ~v for k, v in step.info.items()})

    def one(node: RecorderNode, data: bytes, info: dict[str, int]) -> None:
        before = {'messages': node.writer.message_count, 'bytes': node.writer.bytes_written}
        INPUTS[key] += 1
        h.note(key, (data[:32], info))
        h.call(key, node._on_message, topic, data, info)
        h.check(node.writer.message_count == before['messages'] + 1,
                lambda: f'message_count {before["messages"]} -> {node.writer.message_count}')
        h.check(node.writer.bytes_written >= before['bytes'], 'bytes_written went down')
        check_diagnostics(h)

    start = h.node.writer.message_count
    run_handler(h, key, budget, recorder_steps(), body)
    written = h.node.writer.message_count - start
    h.node.writer.flush()
    count = 0
    with open(h.node.writer.path, 'rb') as f:  # the MCAP as written so far, chunk by chunk
        try:
            for record in StreamReader(f, skip_magic=False).records:
                count += isinstance(record, McapMessage)
        except EndOfFile:  # the open bag has no footer yet
            pass
    print(f'{key}: {written} written, {count} read back from the MCAP')
    assert count >= written


# --- what the fuzzing found: minimal reproducers ------------------------------------------------


@pytest.mark.parametrize('node_class', [EkfNode, MheNode])
def test_a_huge_finite_command_does_not_crash_the_estimator(node_class):
    """
    Survive cmd_vel v = 1e300 (finite, so accepted) followed by a sensor sample.

    Found by the fuzzing: the time average of the held commands (v times nanoseconds held)
    overflows to inf, and ``predict`` raised ValueError out of the sensor callback, which
    would end the node's spin (``EstimatorNode._mean_command``).
    """
    h = Harness(node_class)
    node = h.node
    command = Twist()
    command.linear.x = 1e300
    try:
        for _ in range(3):
            h.advance(0.1)
            h.call('_on_cmd_vel', lambda m: node._on_cmd_vel(0, m, None), command)
            h.advance(0.04)
            stamp = h.stamp(Stamp())
            h.call('_on_heading', node._on_heading, valid_heading(stamp, 1.6))
            h.call('_on_landmarks', node._on_landmarks,
                   valid_landmarks(stamp, [True] * 4, [5.0, 6.0, 7.0, 8.0], [0.1] * 4))
        check_estimate(h)
    finally:
        node.destroy_node()


@pytest.mark.parametrize('node_class', [EkfNode, MheNode])
def test_the_covariance_stays_definite_after_a_sample_a_day_later(node_class):
    """
    Keep the covariance positive definite when a sample comes 1e5 s after the last one.

    Found by the fuzzing (a stamp far in the future): the MHE's covariance, after the
    prediction over the gap and one heading, has eigenvalues of -3e11 and is published so
    in ``odometry/filtered``; the EKF (Joseph form) stays definite.
    """
    h = Harness(node_class)
    node = h.node
    command = Twist()
    command.linear.x, command.angular.z = 0.27, 0.3
    try:
        first = h.stamp(Stamp())
        h.call('_on_heading', node._on_heading, valid_heading(first, 1.5))
        h.call('_on_landmarks', node._on_landmarks, valid_landmarks(first, [False] * 4,
                                                                    [1.0] * 4, [0.0] * 4))
        h.advance(0.05)
        h.call('_on_cmd_vel', lambda m: node._on_cmd_vel(0, m, None), command)
        later = h.stamp(Stamp(offset=1e5))
        h.call('_on_heading', node._on_heading, valid_heading(later, 1.5))
        h.call('_on_landmarks', node._on_landmarks, valid_landmarks(later, [False] * 4,
                                                                    [1.0] * 4, [0.0] * 4))
        h.call('_on_heading', node._on_heading, valid_heading(later, 1.5))
        check_estimate(h)
    finally:
        node.destroy_node()


def test_the_recorder_takes_a_message_stamped_before_1970(recorder):
    """
    Record a message whose source timestamp (rmw's message info) is negative.

    Found by the fuzzing: the timestamp becomes the MCAP publish time, an unsigned field,
    and ``struct.error: argument out of range`` escapes ``RecorderNode._on_message`` (the
    recording ends).  A DDS writer sets the source timestamp from its own clock, so a
    remote participant with a clock before 1970, or one that sets it by hand, sends one.
    """
    h, topic, _ = recorder
    count = h.node.writer.message_count
    h.call('_on_message', h.node._on_message, topic, b'\x00\x01\x00\x00',
           {'source_timestamp': -1})
    assert h.node.writer.message_count == count + 1


@pytest.mark.parametrize('estimator_class', [Ekf, Mhe])
def test_the_covariance_stays_definite_after_a_long_prediction(estimator_class):
    """
    Keep the covariance positive definite when one prediction spans 1e5 s, then a heading.

    Found by the fuzzing (valid samples stamped far in the future, 1e6 s and at the end of
    int32 seconds): the MHE's covariance after the long prediction and one heading has an
    eigenvalue of -1e12, and the node publishes it in ``odometry/filtered``; at node level
    the consistency checks catch some of these, not all (the fuzzing finds eigenvalues of 0
    beside 1e18).  The EKF (Joseph form) stays definite.
    """
    estimator = estimator_class(SharedConfig())
    estimator.correct(Measurement(t=0.0, heading=1.5))
    estimator.predict(np.array([0.27, 0.3]), 1e5)
    estimator.correct(Measurement(t=1e5, heading=1.5))
    estimator.correct(Measurement(t=1e5, landmark_ids=[0], ranges=[5.0], bearings=[0.1]))
    _, cov = estimator.estimate()
    assert np.linalg.eigvalsh(cov).min() > 0.0, np.linalg.eigvalsh(cov)


def _at(seconds: float) -> Time:
    return Time(sec=int(seconds), nanosec=int(round((seconds % 1) * 1e9)))


def _sample_at_prior(h: Harness, seconds: float) -> None:
    """Hand the node the exact heading and landmarks 0, 1 seen from the prior pose."""
    shared = SharedConfig()
    pose = np.array(shared.initial_estimate)
    ranges, bearings = landmark_measurement_np(
        pose, np.column_stack([shared.landmarks_x, shared.landmarks_y])[:2]).T
    h.call('_on_heading', h.node._on_heading, valid_heading(_at(seconds), pose[2]))
    h.call('_on_landmarks', h.node._on_landmarks,
           cloud64(_at(seconds), [0, 1], list(ranges), list(bearings)))


@pytest.mark.parametrize('node_class', [EkfNode, MheNode])
def test_a_rejected_message_does_not_move_the_estimate(node_class):
    """
    Leave the estimate untouched by a malformed message, whatever its stamp.

    Found by the fuzzing: a PointCloud2 without its 'bearing' field is rejected, but its
    stamp (here a million seconds ahead) still files a sample, which ``_fuse_waiting``
    fuses empty: the estimator predicts to that time.  Every later, good sample is then
    older than the estimate: the EKF drops them all (the estimate freezes for good) and the
    MHE works a window a million seconds long.  The module text says "the estimate is
    untouched by it" (``EstimatorNode._on_landmarks`` / ``_receive``).
    """
    h = Harness(node_class)
    node = h.node
    try:
        start = T0 / NS
        _sample_at_prior(h, start)
        t_first = node.estimator.t
        bad = cloud64(_at(start + 1e6), [0], [5.0], [0.1])
        bad.fields = [f for f in bad.fields if f.name != 'bearing']
        h.call('_on_landmarks', node._on_landmarks, bad)
        h.advance(0.1)
        h.call('_fuse_waiting', node._fuse_waiting)
        assert node.estimator.t - t_first < 1.0, \
            f'the rejected message moved the estimate by {node.estimator.t - t_first:g} s'
    finally:
        node.destroy_node()


@pytest.mark.parametrize('node_class', [EkfNode, MheNode])
def test_a_sample_stamped_far_ahead_does_not_freeze_the_estimator(node_class):
    """
    Keep fusing the good samples after one (well-formed) sample stamped 1e6 s ahead.

    Found by the fuzzing: the estimate is predicted to the far stamp, and every later
    sample, stamped by a right clock, is older than the estimate: the EKF drops them all,
    the MHE (beyond its window) too, and ``odometry/filtered`` falls silent for good (the
    controllers stop at ``odom_timeout``).  Now the node refuses (and counts) a sample stamped
    more than ``max_stamp_ahead`` ahead of its clock.
    """
    h = Harness(node_class)
    node = h.node
    try:
        start = T0 / NS
        for t in (start, start + 1e6):
            _sample_at_prior(h, t)
        assert node.loop.messages_rejected == 2  # the heading and the landmarks stamped ahead
        used = node.estimator.stats.measurements_used
        for k in range(1, 4):
            h.advance(1.0)  # the node's clock runs on with the samples
            _sample_at_prior(h, start + k)
        assert node.estimator.stats.measurements_used - used == 3, \
            f'{node.estimator.stats.measurements_used - used} of 3 later samples used'
    finally:
        node.destroy_node()


def test_mhe_covariance_stays_definite_after_a_far_future_stamp():
    """
    Keep the MHE's covariance positive definite after a malformed far-future message.

    Found by the fuzzing (minimised from 3569 inputs to these 12 messages): the empty
    sample of the rejected cloud stamped 1e6 s ahead is fused (see the test above), the
    window then spans a million seconds, and after a few more samples placed inside it
    the covariance has an eigenvalue of -9.7e-7 beside 1.6e10 (``Mhe`` with the node's
    stamps; the EKF stays definite).
    """
    h = Harness(MheNode)
    node = h.node
    node.get_clock().set_ros_time_override(RosTime(clock_type=ClockType.ROS_TIME))
    try:
        for item in _far_future_sequence():
            if item == 'fuse':
                h.call('_fuse_waiting', node._fuse_waiting)
            elif item[0] == 'clock':
                node.get_clock().set_ros_time_override(
                    RosTime(nanoseconds=item[1], clock_type=ClockType.ROS_TIME))
            elif item[0] == 'heading':
                h.call('_on_heading', node._on_heading, valid_heading(_at(item[1]), item[2]))
            else:
                h.call('_on_landmarks', node._on_landmarks, item[1])
        check_estimate(h)
    finally:
        node.destroy_node()


def _far_future_sequence() -> list[Any]:
    """Return the minimised input sequence of the MHE's indefinite covariance."""
    no_bearing = cloud64(_at(2005796.45), [0], [5.0], [0.1])
    no_bearing.fields = [f for f in no_bearing.fields if f.name != 'bearing']
    short = cloud64(_at(1005808.32), [0], [5.0], [0.1])
    short.data = bytes(short.data)[:-4]
    tiny = [4.18305771641279e-25] * 2
    return [
        ('cloud', cloud64(_at(1005794.999922615), [0, 2, 1],
                          [8.259756889102206, 10.978169862725203, 1.2135631202768082],
                          [3.126270294189453, 8074712999526400.0, 2.9823246002197266])),
        ('heading', 1005795.46, 0.8605556614246863),
        ('cloud', no_bearing),
        ('clock', 1005796510000000),
        ('cloud', cloud64(_at(1005802.8), [3, 1], tiny,
                          [-0.43670475482940674, 1.100000023841858])),
        ('cloud', cloud64(_at(1005803.06), [3, 1], tiny,
                          [-0.43670475482940674, 1.100000023841858])),
        ('cloud', cloud64(_at(1005805.4), [0, 3], [1.2905610799789429, 5.957702159881592],
                          [3600.0, 3600.0])),
        'fuse',
        ('cloud', cloud64(_at(1005805.66), [0, 3], [1.2905610799789429, 5.957702159881592],
                          [-1.9642068147659302] * 2)),
        ('cloud', cloud64(_at(1005805.92), [0, 3], [8.788352966308594, 12.889547348022461],
                          [-1.9642068147659302] * 2)),
        ('cloud', cloud64(_at(1005808.16), [2, 3, 0],
                          [2.7174839973449707, 6.1277313232421875, 11.583693504333496],
                          [1.662743091583252, 1.0009045600891113, 9.223372036854776e+18])),
        ('heading', 1005808.16, 2.2759480631839617),
        ('cloud', short),
        ('heading', 1005808.32, 2.2759480631839617),
    ]


def test_dfl_recovers_from_a_pose_at_the_end_of_the_floats(outputs):
    """
    Command finite velocities again once the odometry is sane after x = -1.7e308.

    Found by the fuzzing: the law's terms overflow, xi' = inf - inf = NaN, and the
    compensator state xi is NaN from then on: every later command is NaN, with status
    'ok' (``DflController.compute``).  The plant refuses NaN commands, so the robot stops
    for good.
    """
    h = controller_harness(DflNode, outputs)
    node = h.node
    try:
        poses = [(-1.7e308, 1.7e308, 0.3)] + [(2.3, 0.0, 1.7)] * 3
        for pose in poses:
            h.advance(0.1)
            h.call('_on_odometry', node._on_odometry,
                   odometry_msg(node.get_clock().now().to_msg(), np.array(pose), np.eye(3)))
            count = len(outputs.messages['cmd_vel'])
            h.call('_on_timer', node._on_timer)
            assert outputs.wait({'cmd_vel': count + 1})
        cmd = outputs.messages['cmd_vel'][-1]
        assert math.isfinite(cmd.linear.x) and math.isfinite(cmd.angular.z), \
            f'cmd_vel after sane odometry: v {cmd.linear.x}, w {cmd.angular.z}'
    finally:
        node.destroy_node()
        outputs.clear()
