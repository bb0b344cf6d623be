"""
Hypothesis strategies for bad inputs to the nodes, and the harness that feeds them.

Messages are built two ways: from well-formed layouts carrying adversarial values (NaN, Inf,
1e300, subnormals, out-of-range landmark ids, over-long point lists), so that many of them
get past the parsers and reach the estimators and controllers; and from arbitrary
structure (PointCloud2 fields with any names, types, offsets and counts, any strides and
byte blobs), so that the parsers' own checks are exercised.  :func:`variant` then replaces
a few leaves of a drawn message (a number by an extreme of its type, bytes flipped, a
frame id), which doubles the inputs for little cost.  Header stamps are drawn relative to
the harness's clock (same sample, a little early or late, far in the past or the future)
or absolutely (unset, negative, the end of int32, nanosec >= 1e9); frame ids are right,
wrong, empty, odd or very long.

Parameter values come in two domains: any Python value (what YAML or ``p3at --set`` can
produce, for :func:`p3at_nmpc.config.validate_value`) and any ROS parameter value (what
the set-parameters service can carry: int64, double, string, bool and their arrays).

:class:`Harness` holds one real node on a clock the test moves and turns any exception or
failed check into a failure that lists the inputs that led to it; :data:`INPUTS` counts
the inputs handed to each handler in this process; :func:`fuzz` runs a body on a fixed
number of examples with a fixed seed and no example database (reproducible in CI).
"""

from __future__ import annotations

from collections import Counter, deque
from contextlib import contextmanager
import copy
from dataclasses import dataclass
from functools import lru_cache
import math
import os
import pickle
import time
from typing import Any, Callable, Iterator, Sequence
import zlib

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion, Twist, TwistStamped, Vector3
from hypothesis import given, HealthCheck, Phase, seed, settings, strategies as st
from hypothesis.extra import numpy as hnp
from nav_msgs.msg import Odometry, Path
import numpy as np
from p3at_nmpc.config import _value_text, ParamSpec
from p3at_nmpc.ros.conversions import heading_msg, landmarks_msg, yaw_to_quaternion
import pytest
import rclpy
from rclpy.clock import ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time as RosTime
from sensor_msgs.msg import Imu, PointCloud2, PointField
from std_msgs.msg import Header
from support.paths import CONFIG

__all__ = [
    'INPUTS', 'BUDGETS', 'CONFIG', 'NS', 'T0', 'fuzz', 'fuzz_until', 'ros_session', 'describe',
    'Harness', 'replay', 'check_estimate', 'check_diagnostics', 'check_counters', 'Outputs',
    'Stamp', 'stamps', 'nasty_floats', 'floats_around', 'frame_ids', 'headers', 'twists',
    'twist_stampeds', 'quaternions', 'imus', 'odometries', 'landmark_clouds', 'raw_clouds',
    'clouds', 'valid_heading', 'valid_landmarks', 'cloud64', 'variant', 'python_values',
    'spec_values', 'ros_values', 'ros_spec_values',
]

#: Inputs handed to each handler in this process: ``'node.handler'`` -> count.
INPUTS: Counter = Counter()

#: The slow suite's inputs per fuzz test (CI): 3,000 keeps ``make test`` within its time;
#: ``P3AT_FUZZ_BUDGET=10000`` (or more) for a deeper run.
SLOW_BUDGET = int(os.environ.get('P3AT_FUZZ_BUDGET', '3000'))

#: The two budgets of every fuzz test: the normal run, and the slow suite that CI runs.
BUDGETS = [pytest.param(200, id='fast'),
           pytest.param(SLOW_BUDGET, id='slow', marks=pytest.mark.slow)]

NS = 1_000_000_000
#: The harness clock starts here [ns] (so that "far in the past" is far).
T0 = 1_000_000 * NS
INT32 = (-2 ** 31, 2 ** 31 - 1)
UINT32_MAX = 2 ** 32 - 1
F32_MAX = float(np.finfo(np.float32).max)

#: Floats that break arithmetic: non-finite, huge, tiny, signed zeros, float32's edge.
EXTREME_FLOATS = (math.nan, -math.nan, math.inf, -math.inf, 1e300, -1e300, 1e308, -1e308,
                  1.7976931348623157e308, -1.7976931348623157e308, 5e-324, -5e-324, 1e-300,
                  0.0, -0.0, F32_MAX, -F32_MAX, 3.5e38, 2.0 ** 63, -2.0 ** 63, 1e16)


def fuzz(name: str, budget: int, strategy: st.SearchStrategy, body: Callable[[Any], None],
         shrink: bool = False) -> int:
    """
    Run ``body`` on ``budget`` examples of ``strategy``; return how many ran.

    The seed is derived from ``name`` and there is no example database, so a run is the
    same on every machine.  Stateful bodies (a node that keeps its state from one example
    to the next) run without shrinking: a shrunk example would meet another state.
    """
    phases = [Phase.explicit, Phase.generate] + ([Phase.shrink] if shrink else [])
    runs = [0]

    @seed(zlib.crc32(name.encode()))
    @settings(max_examples=budget, deadline=None, database=None, phases=phases,
              print_blob=False, report_multiple_bugs=False,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.filter_too_much,
                                     HealthCheck.large_base_example])
    @given(strategy)
    def run(example: Any) -> None:
        runs[0] += 1
        body(example)

    run()
    return runs[0]


def fuzz_until(name: str, budget: int, inputs: Callable[[], int], per_example: float,
               strategy: st.SearchStrategy, body: Callable[[Any], None]) -> int:
    """
    Run :func:`fuzz` passes until ``inputs()`` has grown by ``budget``; return the growth.

    ``per_example`` is the expected number of inputs one example hands over; a pass that
    falls short is followed by another (with another seed) for the rest.
    """
    start = inputs()
    passes = 0
    while inputs() - start < budget:
        missing = budget - (inputs() - start)
        fuzz(f'{name}#{passes}', max(1, math.ceil(1.02 * missing / per_example)), strategy,
             body)
        passes += 1
    return inputs() - start


@contextmanager
def ros_session(*ros_args: str) -> Iterator[None]:
    """
    Initialise rclpy's default context with the shipped parameter file and ``ros_args``.

    The nodes under test read their parameters from the default context's arguments (the
    way ``--ros-args --params-file`` reaches them).  A default context that another test
    module left initialised is shut down first and initialised again (plainly) afterwards.
    """
    was_ok = rclpy.ok()
    rclpy.try_shutdown()
    rclpy.init(args=['--ros-args', '--params-file', str(CONFIG), *ros_args])
    try:
        yield
    finally:
        rclpy.try_shutdown()
        if was_ok:
            rclpy.init()


def describe(msg: Any, limit: int = 400) -> str:
    """Return a message shortly: a cloud's layout and first bytes, others' repr, cut."""
    if isinstance(msg, (list, tuple)):
        text = '[' + ', '.join(describe(item, limit) for item in msg) + ']'
    elif isinstance(msg, Parameter):
        text = f'{msg.name}={_value_text(msg.value)}'
    elif isinstance(msg, PointCloud2):
        fields = [(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
        data = bytes(msg.data)
        text = (f'PointCloud2(stamp={msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}, '
                f'height={msg.height}, width={msg.width}, fields={fields}, '
                f'bigendian={msg.is_bigendian}, point_step={msg.point_step}, '
                f'row_step={msg.row_step}, data[{len(data)}]={data[:48].hex()})')
    else:
        text = repr(msg)
    return text if len(text) <= limit else text[:limit] + '...'


# --- the harness ---------------------------------------------------------------------------------


class Harness:
    """
    One node under fuzz, on the harness's clock, built anew every ``renew`` inputs.

    With ``FUZZ_DUMP=FILE`` in the environment, every call and clock move since the node
    was built is kept and pickled to FILE when a check fails, for a replay.
    """

    def __init__(self, factory: Callable[[], Node], ready: Callable[[Node], None] | None = None,
                 renew: int = 1000) -> None:
        """Build the first node; ``ready(node)`` is called on every new node."""
        self.factory = factory
        self.renew_after = renew
        self.ready = ready
        self.node: Any = None
        self.now = T0
        self.trail: deque[tuple[str, Any]] = deque(maxlen=6)
        self.log: list[tuple[Any, ...]] | None = [] if os.environ.get('FUZZ_DUMP') else None
        self.inputs = 0
        self.failed = False  # a check failed: the next test starts on a new node
        self.renew()

    def renew(self) -> None:
        """Destroy the node, if any, and build a new one at the harness's time."""
        if self.node is not None:
            self.node.destroy_node()
        self.node = self.factory()
        self.inputs = 0
        self.failed = False
        self.trail.clear()
        if self.log is not None:
            self.log = []
        self.advance(0.0)
        if self.ready is not None:
            self.ready(self.node)

    def begin(self) -> Any:
        """Start one example; return the node (built anew when it is due)."""
        if self.inputs >= self.renew_after:
            self.renew()
        return self.node

    def advance(self, seconds: float) -> None:
        """Move the node's ROS clock by ``seconds`` (negative: a jump back)."""
        self.now += int(seconds * NS)
        if self.log is not None:
            self.log.append(('clock', self.now))
        self.node.get_clock().set_ros_time_override(
            RosTime(nanoseconds=self.now, clock_type=ClockType.ROS_TIME))

    def stamp(self, stamp: Stamp) -> Time:
        """Return a drawn stamp resolved against the harness's time."""
        return stamp.resolve(self.now)

    def deliver(self, key: str, callback: Callable[..., None], msg: Any) -> None:
        """Hand a fuzzed input to a handler and count it."""
        INPUTS[key] += 1
        self.note(key, msg)
        self.call(key, callback, msg)

    def note(self, key: str, item: Any) -> None:
        """Count one input and remember it for a failure message."""
        self.inputs += 1
        self.trail.append((key, item))

    def call(self, what: str, callback: Callable[..., Any], *args: Any) -> Any:
        """Call a callback and return its result; an exception fails with the inputs."""
        if self.log is not None:
            self.log.append(('call', callback.__name__, copy.deepcopy(args)))
        try:
            return callback(*args)
        except Exception as err:
            self.dump()
            raise AssertionError(f'{what} raised {type(err).__name__}: {err}\n'
                                 f'{self.context()}') from err

    def dump(self) -> None:
        """Mark the node as failed; pickle the log since the build to ``$FUZZ_DUMP``."""
        self.failed = True
        if self.log is not None:
            with open(os.environ['FUZZ_DUMP'], 'wb') as f:
                pickle.dump(self.log, f)

    def context(self) -> str:
        """Describe the inputs since the node was built, for a failure message."""
        return (f'after {self.inputs} inputs since the node was built; the last ones:\n  ' +
                '\n  '.join(f'{key}: {describe(item)}' for key, item in self.trail))

    def check(self, condition: bool, what: str | Callable[[], str]) -> None:
        """Fail with ``what`` (or what it returns) and the recent inputs unless ``condition``."""
        if not condition:
            self.dump()
            raise AssertionError(f'{what() if callable(what) else what}\n{self.context()}')


def replay(path: str, factory: Callable[[], Node]) -> Node:
    """
    Replay a ``FUZZ_DUMP`` log on a new node and return the node (for a failure's owner).

    Run it in a context set up as the tests' (``ros_session('-p', 'use_sim_time:=true')``),
    then inspect the node, e.g. ``node.estimator.estimate()``.
    """
    with open(path, 'rb') as f:
        log = pickle.load(f)
    node = factory()
    for entry in log:
        if entry[0] == 'clock':
            node.get_clock().set_ros_time_override(
                RosTime(nanoseconds=entry[1], clock_type=ClockType.ROS_TIME))
        else:
            getattr(node, entry[1])(*entry[2])
    return node


def check_estimate(h: Harness, strict: bool = True) -> None:
    """
    Check that the estimate is finite and its covariance symmetric positive definite.

    ``strict=False`` (after a configuration change to extreme but accepted values) allows
    a covariance that is singular to round-off: no eigenvalue below -1e-9 of the largest.
    """
    x, cov = h.node.estimator.estimate()
    h.check(x.shape == (3,) and np.all(np.isfinite(x)), lambda: f'estimate {x}')
    h.check(cov.shape == (3, 3) and np.all(np.isfinite(cov)), lambda: f'covariance {cov}')
    h.check(np.allclose(cov, cov.T, rtol=1e-9, atol=0.0),
            lambda: f'covariance not symmetric: {cov}')
    eigenvalues = np.linalg.eigvalsh(cov)
    floor = 0.0 if strict else -1e-9 * np.abs(eigenvalues).max()
    h.check(eigenvalues.min() > floor if strict else eigenvalues.min() >= floor,
            lambda: (f'covariance not positive {"" if strict else "semi-"}definite: '
                     f'eigenvalues {eigenvalues} of {cov.tolist()}'))


def check_diagnostics(h: Harness) -> None:
    """Check that every number in the node's diagnostics is finite."""
    _, _, values = h.node.diagnostic_values()
    plant = getattr(h.node, 'plant', None)
    for key, value in values.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if key == 'min_clearance_m' and plant is not None and not plant.obstacles:
                continue  # inf: no obstacle to be near
            h.check(math.isfinite(value), lambda: f'diagnostics {key} = {value}')


def check_counters(h: Harness, before: dict[str, int], after: dict[str, int]) -> None:
    """Check that no counter went down."""
    for key, value in after.items():
        h.check(value >= before[key], lambda: f'counter {key} went down: {before[key]} -> {value}')


class Outputs:
    """A probe node that receives what a controller publishes, spun by its own executor."""

    def __init__(self) -> None:
        """Subscribe cmd_vel, reference/current and controller/predicted_path."""
        self.node = Node('fuzz_outputs_probe')
        self.messages: dict[str, list[Any]] = {'cmd_vel': [], 'reference/current': [],
                                               'controller/predicted_path': []}
        for topic, msg_type in (('cmd_vel', Twist), ('reference/current', Odometry),
                                ('controller/predicted_path', Path)):
            self.node.create_subscription(msg_type, topic, self.messages[topic].append, 100)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def wait(self, counts: dict[str, int], timeout: float = 10.0) -> bool:
        """Spin until every topic has at least ``counts`` messages; return whether it did."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(len(self.messages[t]) >= n for t, n in counts.items()):
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return False

    def clear(self) -> None:
        """Forget what was received."""
        for received in self.messages.values():
            received.clear()


# --- numbers -------------------------------------------------------------------------------------


@lru_cache(maxsize=None)
def nasty_floats() -> st.SearchStrategy[float]:
    """Return any float, with the arithmetic-breaking ones often."""
    return st.one_of(st.sampled_from(EXTREME_FLOATS), st.floats())


@lru_cache(maxsize=None)
def floats_around(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Return plausible floats in ``[lo, hi]`` half of the time, nasty ones otherwise."""
    return st.one_of(st.floats(lo, hi), nasty_floats())


@lru_cache(maxsize=None)
def _uint32() -> st.SearchStrategy[int]:
    return st.one_of(st.integers(0, 64), st.sampled_from((0, 1, 2 ** 31 - 1, 2 ** 31,
                                                          UINT32_MAX)),
                     st.integers(0, UINT32_MAX))


# --- stamps, headers -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Stamp:
    """A header stamp: ``offset`` seconds from the harness clock, or absolute if None."""

    offset: float | None = 0.0
    sec: int = 0
    nanosec: int = 0

    def resolve(self, now_ns: int) -> Time:
        """Return the stamp as a message (a relative one clamped to what int32 sec holds)."""
        if self.offset is None:
            return Time(sec=self.sec, nanosec=self.nanosec)
        ns = now_ns + int(self.offset * NS)
        ns = min(max(ns, INT32[0] * NS), INT32[1] * NS + NS - 1)
        return Time(sec=ns // NS, nanosec=ns % NS)


@lru_cache(maxsize=None)
def stamps() -> st.SearchStrategy[Stamp]:
    """Return stamps: mostly this sample's; early, late, far past, far future, malformed."""
    relative = st.builds(Stamp, offset=st.one_of(
        st.sampled_from((0.0, -0.05, 0.05, -0.1, 0.1, -0.5, -1.0, -5.0, 3.0, 1e3, -1e3, 1e6,
                         -1e6, 3e9, -3e9)),
        st.floats(-2.0, 2.0)))
    absolute = st.builds(
        Stamp, offset=st.none(),
        sec=st.one_of(st.sampled_from((0, 1, -1, INT32[0], INT32[1])), st.integers(*INT32)),
        nanosec=st.one_of(st.sampled_from((0, 1, NS - 1, NS, UINT32_MAX)),
                          st.integers(0, UINT32_MAX)))
    return st.one_of(st.just(Stamp()), st.just(Stamp()), relative, absolute)


_FRAME_IDS = st.sampled_from(('base_link', 'odom', '', 'map', '/base_link', 'base_link ',
                              'BASE_LINK', 'robot1/base_link', 'base_link\x00', 'b' * 10_000))


@lru_cache(maxsize=None)
def frame_ids() -> st.SearchStrategy[str]:
    """Return frame ids: the right ones, wrong ones, empty, odd characters, very long."""
    return st.one_of(
        _FRAME_IDS, _FRAME_IDS, st.text(max_size=12))


@lru_cache(maxsize=None)
def headers() -> st.SearchStrategy[Header]:
    """Return headers with any frame id and an absolute stamp of any kind."""
    return st.builds(Header, stamp=stamps().map(lambda s: s.resolve(0)), frame_id=frame_ids())


# --- geometry_msgs -------------------------------------------------------------------------------


#: What an unused component carries: mostly zero, sometimes something that breaks arithmetic.
_OTHER = st.sampled_from((0.0,) * 5 + (math.nan, math.inf, -math.inf, 1e300, -1e308, 5e-324))


def _vectors(x: st.SearchStrategy[float], z: st.SearchStrategy[float]
             ) -> st.SearchStrategy[Vector3]:
    return st.builds(Vector3, x=x, y=_OTHER, z=z)


@lru_cache(maxsize=None)
def twists() -> st.SearchStrategy[Twist]:
    """Return Twists with plausible or nasty ``linear.x``, ``angular.z`` and the rest."""
    return st.builds(Twist, linear=_vectors(floats_around(-3.0, 3.0), _OTHER),
                     angular=_vectors(_OTHER, floats_around(-3.0, 3.0)))


@lru_cache(maxsize=None)
def twist_stampeds() -> st.SearchStrategy[TwistStamped]:
    """Return TwistStampeds with any header."""
    return st.builds(TwistStamped, header=headers(), twist=twists())


@lru_cache(maxsize=None)
def quaternions() -> st.SearchStrategy[Quaternion]:
    """Return unit quaternions of any yaw, and raw (zero, tiny, huge, NaN) ones."""
    raw = st.builds(Quaternion, x=floats_around(-1.0, 1.0), y=floats_around(-1.0, 1.0),
                    z=floats_around(-1.0, 1.0), w=floats_around(-1.0, 1.0))
    scaled = st.tuples(st.floats(-math.pi, math.pi), st.sampled_from(
        (1e-7, 1e-150, 1e-200, 1e150, 1e200, 1e300))).map(
        lambda a: Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * a[0]) * a[1],
                             w=math.cos(0.5 * a[0]) * a[1]))
    yaws = st.one_of(st.floats(-math.pi, math.pi), st.floats(allow_infinity=False),
                     st.sampled_from((math.nan, 1e300, -1e300, 1e16)))
    return st.one_of(yaws.map(yaw_to_quaternion), raw, scaled,
                     st.just(Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)))


# --- sensor_msgs/Imu -----------------------------------------------------------------------------


@lru_cache(maxsize=None)
def _covariances(size: int, valid: tuple[float, ...]) -> st.SearchStrategy[np.ndarray]:
    drawn = hnp.arrays(np.float64, size, elements=floats_around(-1.0, 1.0))

    def unset_first(values: np.ndarray) -> np.ndarray:
        values = values.copy()
        values[0] = -1.0
        return values

    return st.one_of(st.just(np.asarray(valid, dtype=float)), st.just(np.zeros(size)),
                     drawn.map(unset_first), drawn)


@st.composite
def imus(draw: Callable) -> Imu:
    """Return Imus: any orientation and orientation covariance (-1 marks "none")."""
    msg = Imu()
    msg.header.frame_id = draw(frame_ids())
    msg.orientation = draw(quaternions())
    msg.orientation_covariance = draw(_covariances(9, tuple(
        heading_msg(Time(), 0.0, 1e-3).orientation_covariance)))
    msg.angular_velocity = draw(_vectors(_OTHER, _OTHER))
    msg.angular_velocity_covariance = draw(_covariances(9, (-1.0,) + (0.0,) * 8))
    return msg


# --- nav_msgs/Odometry ---------------------------------------------------------------------------


@st.composite
def odometries(draw: Callable) -> Odometry:
    """Return Odometry: plausible, far-away or non-finite poses, any covariance and frames."""
    msg = Odometry()
    msg.header = draw(headers())
    msg.child_frame_id = draw(frame_ids())
    position = msg.pose.pose.position
    position.x = draw(floats_around(-10.0, 10.0))
    position.y = draw(floats_around(-10.0, 10.0))
    position.z = draw(_OTHER)
    msg.pose.pose.orientation = draw(quaternions())
    msg.pose.covariance = draw(_covariances(36, tuple(np.eye(6).reshape(-1))))
    msg.twist.twist = draw(twists())
    return msg


# --- sensor_msgs/PointCloud2 ---------------------------------------------------------------------


_NUMPY = {PointField.INT8: 'i1', PointField.UINT8: 'u1', PointField.INT16: '<i2',
          PointField.UINT16: '<u2', PointField.INT32: '<i4', PointField.UINT32: '<u4',
          PointField.FLOAT32: '<f4', PointField.FLOAT64: '<f8'}
_FIELD_NAMES = ('x', 'y', 'z', 'range', 'bearing', 'id', 'intensity', '', 'Range', 'id ',
                'bearing\x00')
_FLOAT_TYPES = st.one_of(st.just(PointField.FLOAT32), st.just(PointField.FLOAT32),
                         st.sampled_from(sorted(_NUMPY)), st.integers(0, 255))
_CLEAN_FLOAT_TYPES = st.sampled_from((PointField.FLOAT32,) * 3 + (PointField.FLOAT64,))
_ID_TYPES = st.one_of(st.just(PointField.UINT32), st.just(PointField.UINT32),
                      st.sampled_from(sorted(_NUMPY)), st.integers(0, 255))


_POINTS = st.one_of(st.integers(0, 5), st.integers(0, 5), st.integers(0, 300))
_LAYOUT = ('x', 'y', 'z', 'range', 'bearing', 'id')
_DROPPED = st.one_of(st.just(frozenset()), st.just(frozenset()),
                     st.frozensets(st.sampled_from(_LAYOUT)))
_EXTRA_FIELDS = st.lists(st.sampled_from(_FIELD_NAMES), max_size=2)
_PADDING = st.sampled_from((0, 0, 0, 1, 4))
_PADDING_END = st.sampled_from((0, 0, 0, 1, 3, 8))
_FAULTS = st.sampled_from(('none',) * 6 + ('offset', 'count', 'point_step', 'row_step', 'rows',
                                           'short', 'long', 'bigendian', 'width'))


@lru_cache(maxsize=None)
def _landmark_ids(n_landmarks: int) -> st.SearchStrategy[int]:
    return st.one_of(st.integers(0, n_landmarks - 1), st.integers(0, n_landmarks - 1),
                     st.sampled_from((n_landmarks, 255, 2 ** 16, 2 ** 31, UINT32_MAX, -1)),
                     st.integers(-2 ** 31, UINT32_MAX))


_SEEDS = st.integers(0, 2 ** 32 - 1)
_PLAUSIBLE_SHARE = st.sampled_from((0.0, 0.5, 0.9, 1.0))


def _column(draw: Callable, rng: np.random.Generator, n: int, palette: st.SearchStrategy,
            lo: float, hi: float) -> np.ndarray:
    """
    Return ``n`` values: drawn plausible ones in ``[lo, hi)`` mixed with a drawn palette.

    Hypothesis draws the palette (one to three values, nasty or not) and the share of
    plausible values; a generator seeded by hypothesis places them, so that hundreds of
    points cost a handful of choices.
    """
    colours = draw(st.lists(palette, min_size=1, max_size=3))
    share = draw(_PLAUSIBLE_SHARE)
    integer = isinstance(lo, int)
    plausible = rng.integers(lo, hi, n) if integer else rng.uniform(lo, hi, n)
    chosen = np.array(colours, dtype=np.int64 if integer else float)[
        rng.integers(0, len(colours), n)]
    return np.where(rng.random(n) < share, plausible, chosen)


def _cast(values: np.ndarray, fmt: str) -> np.ndarray:
    """Return ``values`` as ``fmt`` the way C would store them (wrapping, inf on overflow)."""
    with np.errstate(all='ignore'):
        if values.dtype.kind == 'f' and fmt[-2] in 'iu':
            usable = np.isfinite(values) & (np.abs(values) < 2.0 ** 62)
            values = np.where(usable, values, 0.0).astype(np.int64)
        return values.astype(fmt)


@st.composite
def landmark_clouds(draw: Callable, n_landmarks: int = 4) -> PointCloud2:
    """
    Return ``sensors/landmarks`` clouds from well-formed layouts, values and faults drawn.

    Half of them are clean: the documented fields, reordered and padded, float32 or float64,
    unique known ids, so that their plausible or nasty ranges and bearings reach the
    estimator.  The others drop, repeat, add or retype fields; their points (none, a few, or
    hundreds) carry known, unknown or repeated ids; and one fault may break the structure
    (an offset, a count, the point or row step, the size of the data, endianness).
    """
    clean = draw(st.booleans())  # the documented types and unique known ids: it gets through
    rng = np.random.default_rng(draw(_SEEDS))
    if clean:
        n = draw(st.integers(0, n_landmarks))
        names = list(_LAYOUT)
    else:
        n = draw(_POINTS)
        names = [name for name in _LAYOUT if name not in draw(_DROPPED)]
        names += draw(_EXTRA_FIELDS)
    names = draw(st.permutations(names))
    fields, offset = [], 0
    for name in names:
        if clean:
            datatype = PointField.UINT32 if name == 'id' else draw(_CLEAN_FLOAT_TYPES)
        else:
            datatype = draw(_ID_TYPES if name == 'id' else _FLOAT_TYPES)
        size = np.dtype(_NUMPY.get(datatype, 'u1')).itemsize
        offset += draw(_PADDING)
        fields.append(PointField(name=name, offset=offset, datatype=datatype, count=1))
        offset += size
    point_step = offset + draw(_PADDING_END)
    ids = rng.permutation(n_landmarks)[:n] if clean else \
        _column(draw, rng, n, _landmark_ids(n_landmarks), 0, n_landmarks)
    values = {'id': ids,
              'range': _column(draw, rng, n, floats_around(0.0, 20.0), 0.0, 20.0),
              'bearing': _column(draw, rng, n, floats_around(-math.pi, math.pi), -math.pi,
                                 math.pi)}
    data = bytearray(point_step * n)
    for f in fields:
        fmt = _NUMPY.get(f.datatype)
        if fmt is None or not n:
            continue
        column = values.get(f.name)
        if column is None:
            column = _column(draw, rng, n, floats_around(-10.0, 10.0), -10.0, 10.0)
        view = np.ndarray((n,), dtype=fmt, buffer=data, offset=f.offset,
                          strides=(point_step,))
        view[:] = _cast(column, fmt)
    msg = PointCloud2(height=1, width=n, fields=fields, is_bigendian=False,
                      point_step=point_step, row_step=point_step * n, is_dense=True)
    fault = 'none' if clean else draw(_FAULTS)
    if fault == 'offset' and fields:
        draw(st.sampled_from(fields)).offset = draw(_uint32())
    elif fault == 'count' and fields:
        draw(st.sampled_from(fields)).count = draw(st.sampled_from((0, 2, 3, UINT32_MAX)))
    elif fault == 'point_step':
        msg.point_step = draw(_uint32())
    elif fault == 'row_step':
        msg.row_step = draw(_uint32())
    elif fault == 'rows':
        height = draw(st.integers(2, 4))
        msg.height, msg.width = height, n // height
        if draw(st.booleans()):
            msg.row_step = point_step * msg.width
    elif fault == 'short':
        data = data[:max(0, len(data) - draw(st.integers(1, 8)))]
    elif fault == 'long':
        data += draw(st.binary(min_size=1, max_size=8))
    elif fault == 'bigendian':
        msg.is_bigendian = True
    elif fault == 'width':
        msg.width = draw(_uint32())
    msg.data = bytes(data)
    msg.header.frame_id = draw(frame_ids())
    return msg


@st.composite
def raw_clouds(draw: Callable) -> PointCloud2:
    """Return PointCloud2s of arbitrary structure: any fields, sizes, strides and bytes."""
    fields = draw(st.lists(st.builds(
        PointField, name=st.one_of(st.sampled_from(_FIELD_NAMES), st.text(max_size=8)),
        offset=_uint32(), datatype=st.integers(0, 255),
        count=st.one_of(st.just(1), _uint32())), max_size=8))
    return PointCloud2(height=draw(_uint32()), width=draw(_uint32()), fields=fields,
                       is_bigendian=draw(st.booleans()), point_step=draw(_uint32()),
                       row_step=draw(_uint32()), data=draw(st.binary(max_size=600)),
                       is_dense=draw(st.booleans()))


@lru_cache(maxsize=None)
def clouds(n_landmarks: int = 4) -> st.SearchStrategy[PointCloud2]:
    """Return PointCloud2s, mostly from well-formed layouts (which reach the estimator)."""
    return st.one_of(landmark_clouds(n_landmarks), landmark_clouds(n_landmarks),
                     landmark_clouds(n_landmarks), raw_clouds())


def valid_heading(stamp: Time, heading: float) -> Imu:
    """Return the plant's heading message."""
    return heading_msg(stamp, heading, 1e-3)


def valid_landmarks(stamp: Time, seen: Sequence[bool], ranges: Sequence[float],
                    bearings: Sequence[float]) -> PointCloud2:
    """Return the plant's landmark cloud of the landmarks marked ``seen``."""
    ids = [i for i, s in enumerate(seen) if s]
    return landmarks_msg(stamp, ids, [ranges[i] for i in ids], [bearings[i] for i in ids])


def cloud64(stamp: Time, ids: Sequence[int], ranges: Sequence[float],
            bearings: Sequence[float]) -> PointCloud2:
    """Return a landmark cloud with float64 ranges and bearings (exact values, any size)."""
    dtype = np.dtype({'names': ['range', 'bearing', 'id'], 'formats': ['<f8', '<f8', '<u4'],
                      'offsets': [0, 8, 16], 'itemsize': 20})
    points = np.zeros(len(ids), dtype=dtype)
    points['range'], points['bearing'], points['id'] = ranges, bearings, ids
    msg = PointCloud2(height=1, width=len(ids), point_step=20, row_step=20 * len(ids),
                      data=points.tobytes(), is_dense=True, fields=[
                          PointField(name='range', offset=0, datatype=PointField.FLOAT64, count=1),
                          PointField(name='bearing', offset=8, datatype=PointField.FLOAT64,
                                     count=1),
                          PointField(name='id', offset=16, datatype=PointField.UINT32, count=1)])
    msg.header.stamp = stamp
    msg.header.frame_id = 'base_link'
    return msg


# --- variants of a drawn message --------------------------------------------------------------

_INT_RANGES = {'uint8': (0, 255), 'int8': (-128, 127), 'uint16': (0, 2 ** 16 - 1),
               'int16': (-2 ** 15, 2 ** 15 - 1), 'uint32': (0, UINT32_MAX), 'int32': INT32,
               'uint64': (0, 2 ** 64 - 1), 'int64': (-2 ** 63, 2 ** 63 - 1)}
_FLOAT32_SAFE = tuple(v for v in EXTREME_FLOATS if not math.isfinite(v) or abs(v) <= F32_MAX)
_FRAME_ID_POOL = ('base_link', 'odom', '', 'map', 'base_link ', 'b' * 10_000, '\x00')


def _leaves(msg: Any, out: list[tuple[Any, str, str]]) -> list[tuple[Any, str, str]]:
    """Collect ``(message, field, type)`` of every number, array, byte blob and string."""
    for name, kind in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if kind.startswith('sequence<') and '/' in kind:
            for item in value:
                _leaves(item, out)
        elif '/' in kind:
            _leaves(value, out)
        elif kind != 'boolean':
            out.append((msg, name, kind))
    return out


def variant(msg: Any, seed: int) -> Any:
    """
    Return a copy of a message with one to three of its leaves replaced, from ``seed``.

    A number becomes an extreme of its type (NaN, Inf, 1e300, 0, the int32 ends, ...) or a
    random one; an element of a fixed array likewise; a byte blob gets bytes flipped, a NaN
    written into it, or is cut or extended; a string becomes another frame id.  Each drawn
    message is handed over once as drawn and once varied, so that the inputs double for
    the price of one hypothesis example.
    """
    rng = np.random.default_rng(seed)
    out = copy.deepcopy(msg)
    leaves = _leaves(out, [])
    if isinstance(out, PointCloud2):  # mostly the points' bytes, which keeps the layout
        leaves += [(out, 'data', 'sequence<uint8>')] * len(leaves)
    for _ in range(int(rng.integers(1, 4))):
        parent, name, kind = leaves[int(rng.integers(len(leaves)))]
        value = getattr(parent, name)
        if kind in ('double', 'float'):
            pool = EXTREME_FLOATS if kind == 'double' else _FLOAT32_SAFE
            value = pool[int(rng.integers(len(pool)))] if rng.random() < 0.7 else \
                float(rng.normal(0.0, 10.0))
        elif kind in _INT_RANGES:
            lo, hi = _INT_RANGES[kind]
            value = (lo, hi, 0, 1, lo + int(rng.random() * (hi - lo)))[int(rng.integers(5))]
        elif kind.startswith(('double[', 'float[')):
            value = np.array(value, dtype=float)
            value[int(rng.integers(len(value)))] = EXTREME_FLOATS[
                int(rng.integers(len(EXTREME_FLOATS)))]
        elif kind == 'sequence<uint8>':
            data = bytearray(value)
            how = (0, 0, 0, 0, 1, 1, 1, 1, 2, 3)[int(rng.integers(10))]
            if how == 0 and data:  # flip some bytes
                for at in rng.integers(0, len(data), int(rng.integers(1, 9))):
                    data[int(at)] = int(rng.integers(256))
            elif how == 1 and len(data) >= 4:  # a float32 NaN or Inf somewhere
                at = 4 * int(rng.integers(len(data) // 4))
                data[at:at + 4] = (b'\x00\x00\xc0\x7f', b'\x00\x00\x80\x7f')[int(rng.integers(2))]
            elif how == 2:  # cut
                data = data[:int(rng.integers(len(data) + 1))]
            else:  # extend
                data += bytes(rng.integers(0, 256, int(rng.integers(1, 33)), dtype=np.uint8))
            value = bytes(data)
        elif kind == 'string':
            value = _FRAME_ID_POOL[int(rng.integers(len(_FRAME_ID_POOL)))]
        else:
            continue
        setattr(parent, name, value)
    return out


# --- parameter values ----------------------------------------------------------------------------


HUGE_INTS = (2 ** 31 - 1, 2 ** 31, -2 ** 31 - 1, 2 ** 53 + 1, 2 ** 63 - 1, 2 ** 63, -2 ** 63,
             -2 ** 63 - 1, 2 ** 64, 10 ** 20, 10 ** 400, -10 ** 400, 10 ** 5000)
_WORDS = ('rti', 'ipopt', 'fatrop', 'circle', 'figure_eight', 'waypoints', '', ' rti', 'RTI',
          'true', 'nan', '1.0', '[1, 2]', 'circle\n', '/cmd_vel', 'x' * 5000)


#: Over-long lists (64 to 400 elements): a few drawn values repeated, cheap to generate.
_LONG_LISTS = st.tuples(st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=4),
                        st.integers(64, 400)).map(lambda a: (a[0] * a[1])[:a[1]])


@lru_cache(maxsize=None)
def _python_scalars() -> st.SearchStrategy[Any]:
    return st.one_of(st.none(), st.booleans(), st.integers(-10, 300), st.integers(),
                     st.sampled_from(HUGE_INTS), nasty_floats(), st.floats(-1e4, 1e4),
                     st.sampled_from(_WORDS), st.text(max_size=12), st.binary(max_size=4))


@lru_cache(maxsize=None)
def python_values() -> st.SearchStrategy[Any]:
    """Return any value YAML or Python could hand over: scalars, lists (empty, long, nested)."""
    scalar = _python_scalars()
    numbers = st.one_of(st.floats(-10.0, 10.0), st.integers(-10, 10))
    return st.one_of(
        scalar, scalar,
        st.lists(scalar, max_size=6),
        st.lists(numbers, max_size=6),
        st.lists(numbers, max_size=6).map(tuple),
        _LONG_LISTS,
        st.lists(st.lists(numbers, max_size=3), min_size=1, max_size=3),
        st.dictionaries(st.text(max_size=4), scalar, max_size=2),
        st.lists(st.sampled_from(_WORDS), max_size=4),
    )


def _edges(spec: ParamSpec) -> list[float]:
    """Return the values at and just beyond a spec's bounds."""
    edges: list[float] = []
    for bound, outward in ((spec.lo, -math.inf), (spec.hi, math.inf)):
        if bound is not None:
            edges += [bound, math.nextafter(bound, outward), math.nextafter(bound, -outward),
                      bound + (1 if outward > 0 else -1)]
    if spec.lo is not None and spec.hi is not None:
        edges.append(0.5 * (spec.lo + spec.hi))
    return edges or [0.0, 1.0, -1.0]


@lru_cache(maxsize=None)
def spec_values(spec: ParamSpec) -> st.SearchStrategy[Any]:
    """Return values aimed at one spec: its bounds, lengths, choices, types, and anything."""
    kind = spec.kind_key
    edges = _edges(spec)
    lo = spec.lo if spec.lo is not None else -1e3
    hi = spec.hi if spec.hi is not None else 1e3
    inside = st.floats(lo, hi)
    number = st.one_of(st.sampled_from(edges), inside, nasty_floats(),
                       st.sampled_from(edges).map(lambda v: int(v) if math.isfinite(v) else 0))
    if kind in ('floats', 'ints', 'strs'):
        item = {'floats': number, 'ints': number.map(
            lambda v: int(v) if math.isfinite(v) else v), 'strs': st.sampled_from(_WORDS)}[kind]
        length = spec.length if spec.length is not None else 4
        sizes = st.sampled_from(sorted({0, 1, max(length - 1, 0), length, length + 1}))
        focused = sizes.flatmap(lambda k: st.lists(item, min_size=k, max_size=k))
    elif kind == 'str':
        focused = st.sampled_from((spec.choices or ()) + _WORDS)
    elif kind == 'bool':
        focused = st.sampled_from((True, False, 0, 1, 'true', None))
    else:
        focused = number
    return st.one_of(focused, focused, python_values())


@lru_cache(maxsize=None)
def _ros_scalars() -> st.SearchStrategy[Any]:
    int64 = st.one_of(st.integers(-10, 300),
                      st.sampled_from((2 ** 31, 2 ** 63 - 1, -2 ** 63, -1, 0)),
                      st.integers(-2 ** 63, 2 ** 63 - 1))
    return st.one_of(st.booleans(), int64, nasty_floats(), st.floats(-1e4, 1e4),
                     st.sampled_from(_WORDS), st.text(max_size=8))


@lru_cache(maxsize=None)
def ros_values() -> st.SearchStrategy[Any]:
    """Return what a set-parameters request can carry (None is "not set"; [] a byte array)."""
    int64 = st.integers(-2 ** 63, 2 ** 63 - 1)
    return st.one_of(
        st.none(), _ros_scalars(), _ros_scalars(),
        st.just([]),
        st.lists(st.booleans(), min_size=1, max_size=4),
        st.lists(st.one_of(st.integers(-10, 10), int64), min_size=1, max_size=6),
        st.lists(st.one_of(st.floats(-10.0, 10.0), nasty_floats()), min_size=1, max_size=6),
        _LONG_LISTS,
        st.lists(st.sampled_from(_WORDS), min_size=1, max_size=4),
    )


@lru_cache(maxsize=None)
def ros_spec_values(spec: ParamSpec) -> st.SearchStrategy[Any]:
    """Return ROS parameter values aimed at one spec (bounds, lengths, choices), or any."""
    kind = spec.kind_key
    edges = [float(v) for v in _edges(spec)]  # a float array must hold floats only
    lo = spec.lo if spec.lo is not None else -1e3
    hi = spec.hi if spec.hi is not None else 1e3
    number = st.one_of(st.sampled_from(edges), st.floats(lo, hi), nasty_floats())
    if kind in ('floats', 'ints'):
        length = spec.length if spec.length is not None else 4
        sizes = st.sampled_from(sorted({1, max(length - 1, 1), length, length + 1}))
        item = number if kind == 'floats' else st.sampled_from(edges).map(
            lambda v: int(v) if math.isfinite(v) else 0)
        focused = st.one_of(sizes.flatmap(lambda k: st.lists(item, min_size=k, max_size=k)),
                            st.just(None), st.just([]))
    elif kind == 'strs':
        focused = st.lists(st.sampled_from(_WORDS), min_size=1, max_size=3)
    elif kind == 'str':
        focused = st.sampled_from((spec.choices or ()) + _WORDS)
    elif kind == 'bool':
        focused = st.booleans()
    elif kind == 'int':
        focused = st.one_of(st.sampled_from(edges).map(
            lambda v: int(v) if math.isfinite(v) else 0), st.integers(int(lo), int(hi)))
    else:
        focused = number
    return st.one_of(focused, focused, ros_values())
