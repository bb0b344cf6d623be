"""
Bad-input fuzzing of every parameter validator (issue 6).

- :func:`p3at_nmpc.config.validate_value`, for every parameter of every node of
  :data:`p3at_nmpc.app.roster.ROSTER`: any value (NaN, Inf, 1e300, huge integers, empty,
  over-long and nested lists, strings, bytes, None, mappings) either comes back within the
  documented type and range, or is refused with a :class:`~p3at_nmpc.config.ConfigError`
  whose message is one line naming the parameter -- never another exception;
- :func:`p3at_nmpc.config.from_values` for every config class (the relations between fields
  included), and :func:`p3at_nmpc.app.params.route_overrides` (``p3at launch --set``), likewise;
- runtime changes through a real node's set-parameters callback, for every node: a refused
  change keeps the running configuration (the very object) and the parameter's value, an
  accepted one yields a valid configuration holding the validated value, a parameter that
  is fixed while the node runs is always refused, no parameter disappears, and the node
  still handles its next input sanely.

The slow variants give every parameter spec at least 10,000 values through
``validate_value`` (and 5,000 values aimed at one spec's bounds, lengths and choices), every
node's set-parameters callback at least 10,000 changes, and ``from_values`` and
``route_overrides`` 5,000 examples each; ``pytest -s`` prints the counts.  The last section
holds the minimal reproducers of what the fuzzing found.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import math
import os
import time
from typing import Any

from geometry_msgs.msg import Twist
from hypothesis import strategies as st
import numpy as np
from p3at_nmpc.app import roster
from p3at_nmpc.app.params import node_specs, route_overrides
from p3at_nmpc.config import (ConfigError, from_values, param_specs, ParamSpec, to_values,
                              validate_value)
from p3at_nmpc.ros.conversions import odometry_msg
from p3at_nmpc.ros.dfl_node import DflNode
from p3at_nmpc.ros.ekf_node import EkfNode
from p3at_nmpc.ros.hybrid_node import HybridNode
from p3at_nmpc.ros.mhe_node import MheNode
from p3at_nmpc.ros.nmpc_node import NmpcNode
from p3at_nmpc.ros.plant_node import PlantNode
from p3at_nmpc.ros.recorder_node import RecorderNode
import pytest
from rclpy.parameter import Parameter
from support.fuzz_strategies import (BUDGETS, check_diagnostics, check_estimate, describe,
                                     floats_around, fuzz, fuzz_until, Harness, INPUTS,
                                     Outputs, python_values, ros_session, ros_spec_values,
                                     ros_values, spec_values, valid_heading, valid_landmarks)

#: Every config class that some node reads, by its 'module:Class' path.
CLASSES = {path: roster.load(path) for e in roster.ROSTER for path in e.sections}
#: The parameter names of each config class.
NAMES = {path: {s.ros_name for s in param_specs(cls)} for path, cls in CLASSES.items()}
#: Every parameter spec once (a class shared by several nodes counts once).
SPECS = [spec for cls in CLASSES.values() for spec in param_specs(cls)]
#: Values no validator may choke on.
EXTREMES = (math.nan, math.inf, -math.inf, 1e300, -1e300, 5e-324, -0.0, 2 ** 63, -2 ** 63 - 1,
            10 ** 400, -10 ** 400, 10 ** 5000, None, True, '', 'nan', 'x' * 5000, b'\x00',
            [], [math.nan], [1e300] * 3, [[1.0]], [None], list(range(1000)), {}, {'a': 1},
            (1.0, 2.0), object())

SCALAR = {'floats': 'float', 'ints': 'int', 'strs': 'str'}


def check_within(spec: ParamSpec, value: Any) -> None:
    """Assert that a validated value has the spec's type and lies within its range."""
    kind = spec.kind_key
    if kind in SCALAR:
        assert type(value) is tuple, (spec.ros_name, value)
        if spec.length is not None:
            assert len(value) == spec.length, (spec.ros_name, value)
        for item in value:
            _check_scalar(spec, SCALAR[kind], item)
    else:
        _check_scalar(spec, kind, value)


def _check_scalar(spec: ParamSpec, kind: str, value: Any) -> None:
    name = spec.ros_name
    assert type(value) is {'bool': bool, 'str': str, 'int': int, 'float': float}[kind], \
        (name, value)
    if kind == 'float':
        assert math.isfinite(value), (name, value)
    if spec.choices is not None:
        assert value in spec.choices, (name, value)
    if kind in ('int', 'float'):
        if spec.lo is not None:
            assert value > spec.lo if spec.lo_open else value >= spec.lo, (name, value)
        if spec.hi is not None:
            assert value <= spec.hi, (name, value)


def check_refusal(message: str, names: Any) -> None:
    """Assert that a refusal is one line naming (one of) the parameter(s)."""
    assert '\n' not in message, message
    assert any(f"'{name}'" in message or f' {name}' in message for name in names), message


def validate(spec: ParamSpec, value: Any) -> Any:
    """Validate, check the outcome, and return the value (None: refused)."""
    try:
        result = validate_value(spec, value)
    except ConfigError as err:
        check_refusal(str(err), [spec.ros_name])
        return None
    except Exception as err:  # noqa: B902 -- any other exception is the bug looked for
        raise AssertionError(f'validate_value({spec.ros_name!r}, {_short(value)}) raised '
                             f'{type(err).__name__}: {err}') from err
    check_within(spec, result)
    return result


def _short(value: Any) -> str:
    try:
        text = repr(value)
    except ValueError:  # it holds an integer too long to print
        text = f'<{type(value).__name__} holding a huge integer>'
    return text if len(text) < 200 else text[:200] + '...'


def count(key: str, budget: int, ran: int, per_example: int = 1) -> None:
    """Count and print the inputs of one validator; check the budget was met."""
    INPUTS[key] += ran * per_example
    print(f'\n{key}: {ran} examples x {per_example} = {ran * per_example} inputs')
    assert ran >= budget


# --- validate_value --------------------------------------------------------------------------


def test_every_spec_survives_the_extremes():
    """Each extreme value through every spec: a valid value or a one-line refusal."""
    for spec in SPECS:
        for value in EXTREMES:
            validate(spec, value)
    count('validate_value (extremes, every spec)', 0, len(EXTREMES), len(SPECS))


@pytest.mark.parametrize('budget', BUDGETS)
def test_validate_value_any_value_every_spec(budget):
    """Any value, through every parameter of every node."""
    def body(value: Any) -> None:
        for spec in SPECS:
            validate(spec, value)

    ran = fuzz('validate_value.any', budget, python_values(), body, shrink=True)
    count(f'validate_value (any value through each of the {len(SPECS)} specs)', budget, ran,
          len(SPECS))


@pytest.mark.parametrize('budget', BUDGETS)
def test_validate_value_aimed_at_each_spec(budget):
    """Values at and beyond each spec's bounds, lengths and choices."""
    aimed = st.sampled_from(SPECS).flatmap(lambda s: st.tuples(st.just(s), spec_values(s)))
    ran = fuzz('validate_value.aimed', budget // 2, aimed, lambda a: validate(*a),
               shrink=True)
    count('validate_value (aimed at one spec)', budget // 2, ran)


# --- from_values, route_overrides ------------------------------------------------------------


def _assignments(specs: list[ParamSpec]) -> st.SearchStrategy[dict[str, Any]]:
    one = st.sampled_from(specs).flatmap(lambda s: st.tuples(st.just(s.ros_name),
                                                             spec_values(s)))
    return st.lists(one, max_size=5).map(dict)


@pytest.mark.parametrize('budget', BUDGETS)
def test_from_values_every_config_class(budget):
    """Any set of values, through every config class: a valid config or a one-line refusal."""
    def body(values: dict[str, Any]) -> None:
        for path, cls in CLASSES.items():
            names = NAMES[path]
            if not names.intersection(values):
                continue  # the defaults: checked once, below
            calls[0] += 1
            try:
                config = from_values(cls, values)
            except ConfigError as err:
                check_refusal(str(err), names)
                continue
            except Exception as err:  # noqa: B902
                raise AssertionError(f'from_values({path}, {_short(values)}) raised '
                                     f'{type(err).__name__}: {err}') from err
            for spec in param_specs(cls):
                check_within(spec, getattr(config, spec.field_name))
            assert from_values(cls, to_values(config)) == config

    calls = [0]
    for cls in CLASSES.values():
        assert from_values(cls, {}) == cls()
    ran = fuzz('from_values', budget // 2, _assignments(SPECS), body, shrink=True)
    count('from_values (through the config classes the values touch)', budget // 2, ran)
    print(f'  {calls[0]} calls of from_values')


def _override_texts() -> st.SearchStrategy[str]:
    names = st.one_of(st.sampled_from(sorted({s.ros_name for s in SPECS})),
                      st.sampled_from(('', ' ', 'nosuch', 'dt.x', '=', ':dt'))
                      .map(str), st.text(max_size=6))
    targets = st.one_of(st.just(''), st.just(''), st.sampled_from(sorted(roster.node_names()))
                        .map(lambda n: n + ':'), st.just('nosuch:'))
    values = st.one_of(python_values().map(_short), st.text(max_size=12),
                       st.sampled_from(('[1, 2', '{a: [', '!!python/object:x', '.nan', '1e400',
                                        '0x10', '2020-01-01', '~', '&a [*a]', '- - -',
                                        '9' * 5000)))
    return st.tuples(targets, names, values).map(lambda t: f'{t[0]}{t[1]}={t[2]}')


@pytest.mark.parametrize('budget', BUDGETS)
def test_route_overrides(budget):
    """``p3at launch --set`` texts: validated values routed, or a one-line refusal."""
    schemas = {n: node_specs(n) for n in roster.node_names()}

    def body(example: tuple[list[str], list[str]]) -> None:
        texts, nodes = example
        try:
            routed = route_overrides(texts, nodes)
        except ConfigError as err:
            assert '\n' not in str(err), str(err)
            return
        except Exception as err:  # noqa: B902
            raise AssertionError(f'route_overrides({texts!r:.300}) raised '
                                 f'{type(err).__name__}: {err}') from err
        for node, values in routed.items():
            for name, value in values.items():
                if name in schemas[node]:
                    check_within(schemas[node][name], value)

    launched = st.lists(st.sampled_from(sorted(roster.node_names())), min_size=1, max_size=3,
                        unique=True)
    ran = fuzz('route_overrides', budget // 2, st.tuples(
        st.lists(_override_texts(), min_size=1, max_size=3), launched), body, shrink=True)
    count('route_overrides', budget // 2, ran)


# --- runtime changes through real nodes ------------------------------------------------------


@pytest.fixture(scope='module')
def ros(tmp_path_factory):
    """Run this module's nodes on the shipped parameters and on the test's clock."""
    with ros_session('-p', 'use_sim_time:=true', '-r', f'__ns:=/fuzz_parameters_{os.getpid()}'):
        yield tmp_path_factory


def _factories(tmp_path_factory) -> dict[str, Any]:
    previous: list[RecorderNode] = []

    def recorder() -> RecorderNode:
        for node in previous:  # close the bag of the node being replaced
            node.on_shutdown()
        out = tmp_path_factory.mktemp('bag') / 'bag'
        previous[:] = [RecorderNode(parameter_overrides=[Parameter('output', value=str(out))])]
        return previous[0]

    def controller(cls: type) -> Any:
        def build() -> Any:
            node = cls()
            node.timer.cancel()
            return node
        return build

    return {'p3at_plant': PlantNode, 'ekf_estimator': EkfNode, 'mhe_estimator': MheNode,
            'nmpc_controller': controller(NmpcNode), 'dfl_controller': controller(DflNode),
            'hybrid_controller': controller(HybridNode), 'p3at_recorder': recorder}


@dataclass
class Change:
    """A batch of parameter changes, set at once or one by one."""

    params: list[tuple[str, Any]]
    atomic: bool


@lru_cache(maxsize=None)
def _valid(spec: ParamSpec) -> st.SearchStrategy[Any]:
    """Return ROS values that pass the spec on their own (the relations may still refuse)."""
    kind = spec.kind_key
    lo = spec.lo if spec.lo is not None else -1e3
    hi = spec.hi if spec.hi is not None else 1e3
    if kind in ('int', 'ints'):
        item = st.integers(int(lo), int(hi))
    elif kind in ('float', 'floats'):
        item = st.floats(lo, hi, exclude_min=spec.lo_open)
    elif kind == 'bool':
        return st.booleans()
    else:
        item = st.sampled_from(spec.choices) if spec.choices else st.text(max_size=8)
    if kind in SCALAR:
        sizes = st.just(spec.length) if spec.length is not None else st.integers(1, 5)
        return sizes.flatmap(lambda k: st.lists(item, min_size=k, max_size=k))
    return item


def _together(names: tuple[str, ...], items: tuple[st.SearchStrategy, ...]
              ) -> st.SearchStrategy[list[tuple[str, Any]]]:
    """Return consistent changes of lists that must keep equal lengths (empty: none)."""
    def lists(k: int) -> st.SearchStrategy[list[tuple[str, Any]]]:
        return st.tuples(*(st.lists(item, min_size=k, max_size=k) for item in items)).map(
            lambda values: list(zip(names, values)))
    return st.sampled_from((0, 1, 2, 4, 4, 4, 5)).flatmap(lists)


_GROUPS = [
    _together(('obstacles.x', 'obstacles.y', 'obstacles.radius'),
              (st.floats(-10.0, 10.0), st.floats(-10.0, 10.0), st.floats(0.01, 3.0))),
    _together(('obstacles.x', 'obstacles.y', 'obstacles.radius', 'obstacles.epsilon'),
              (st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.floats(1e-9, 1e3),
               st.floats(0.0, 10.0))),
    _together(('landmarks.x', 'landmarks.y'), (st.floats(-20.0, 20.0), st.floats(-20.0, 20.0))),
    _together(('landmarks.x', 'landmarks.y'), (floats_around(-1e3, 1e3),
                                               floats_around(-1e3, 1e3))),
]


def changes(node_name: str) -> st.SearchStrategy[Change]:
    """Return changes of the node's parameters: aimed, valid, consistent groups, or any."""
    specs = sorted(node_specs(node_name).values(), key=lambda s: s.ros_name)
    runtime = [s for s in specs if s.runtime]
    aimed = st.sampled_from(specs).flatmap(lambda s: st.tuples(
        st.just(s.ros_name), st.one_of(ros_spec_values(s), ros_values())))
    valid = st.sampled_from(runtime).flatmap(lambda s: st.tuples(st.just(s.ros_name),
                                                                 _valid(s)))
    batches = st.one_of(st.lists(aimed, min_size=1, max_size=3),
                        st.lists(valid, min_size=1, max_size=3),
                        st.lists(st.one_of(aimed, valid), min_size=1, max_size=3),
                        *_GROUPS)
    return st.builds(Change, params=batches, atomic=st.booleans())


def _plain(value: Any) -> Any:
    return value if value is None or isinstance(value, (bool, int, float, str)) \
        else tuple(value)


def _same(a: Any, b: Any) -> bool:
    return repr(_plain(a)) == repr(_plain(b))


def _validated(spec: ParamSpec, value: Any) -> tuple[bool, Any]:
    try:
        return True, validate_value(spec, _plain(value))
    except ConfigError:
        return False, None


def still_works(h: Harness, node_name: str, outputs: Outputs, strict: bool = False) -> None:
    """
    Hand the node one plausible input after a change; its outputs must stay sane.

    An estimator's covariance may then be singular to round-off (``strict=False``): an
    accepted configuration can be extreme (landmarks 1e16 m away, a sensor noise of 1e-20).
    """
    node = h.node
    h.advance(0.1)
    if node_name == 'p3at_plant':
        cmd = Twist()
        cmd.linear.x, cmd.angular.z = 0.5, 0.2
        h.call('_on_command', lambda m: node._on_command(0, m, None), cmd)
        h.advance(0.01)
        h.call('_tick', node._tick)
        p = node.plant
        h.check(np.all(np.isfinite(p.state)) and np.all(np.isfinite(p.velocity())),
                lambda: f'plant state {p.state}, velocity {p.velocity()}')
    elif node_name in ('ekf_estimator', 'mhe_estimator'):
        stamp = node.get_clock().now().to_msg()
        h.call('_on_heading', node._on_heading, valid_heading(stamp, 1.6))
        h.call('_on_landmarks', node._on_landmarks,
               valid_landmarks(stamp, [True] * 4, [5.0, 6.0, 7.0, 8.0], [0.1, 1.0, 2.0, -1.0]))
        h.advance(0.06)
        h.call('_fuse_waiting', node._fuse_waiting)
        check_estimate(h, strict)
    elif node_name in ('nmpc_controller', 'dfl_controller', 'hybrid_controller'):
        before = len(outputs.messages['cmd_vel'])
        odom = odometry_msg(node.get_clock().now().to_msg(), np.array([2.2, 0.1, 1.6]),
                            np.eye(3) * 0.01)
        h.call('_on_odometry', node._on_odometry, odom)
        h.call('_on_timer', node._on_timer)
        h.check(outputs.wait({'cmd_vel': before + 1}), 'no cmd_vel after the tick')
        cmd = outputs.messages['cmd_vel'][-1]
        shared = node.config('shared')
        v, w = cmd.linear.x, cmd.angular.z
        h.check(math.isfinite(v) and math.isfinite(w) and
                ((v == 0.0 and w == 0.0) or
                 (shared.v_min <= v <= shared.v_max and abs(w) <= shared.w_max)),
                lambda: f'cmd_vel v {v}, w {w} after the change')
        for received in outputs.messages.values():
            del received[:-1]
    check_diagnostics(h)


def ready_for(outputs: Outputs) -> Any:
    """Return the hook that waits until the probe hears a new controller node."""
    def ready(node: Any) -> None:
        if not hasattr(node, '_on_timer'):
            return
        for _ in range(100):
            outputs.clear()
            node._on_timer()
            if outputs.wait({'cmd_vel': 1}, 0.1):
                break
        outputs.clear()
    return ready


@pytest.fixture(scope='module')
def outputs(ros):
    """Yield the probe of the controllers' outputs."""
    probe = Outputs()
    yield probe
    probe.executor.shutdown()
    probe.node.destroy_node()


@pytest.fixture(scope='module')
def harnesses(ros, outputs):
    """Yield one harness per node, built on first use; close the recorder's bags."""
    factories = _factories(ros)
    built: dict[str, Harness] = {}

    def get(node_name: str) -> Harness:
        if node_name not in built:
            built[node_name] = Harness(factories[node_name], ready_for(outputs), renew=300)
        return built[node_name]

    yield get
    for name, h in built.items():
        if name == 'p3at_recorder':
            h.node.on_shutdown()
        h.node.destroy_node()


@pytest.mark.ros
@pytest.mark.parametrize('budget', BUDGETS)
@pytest.mark.parametrize('node_name', sorted(roster.node_names()))
def test_runtime_changes(budget, node_name, harnesses, outputs):
    """Refused changes keep the running values; accepted ones give a valid, working node."""
    h = harnesses(node_name)
    if h.failed:  # an earlier test left it in a failed state
        h.renew()
    key = f'{node_name}.set_parameters'

    def declared(node: Any, after: str) -> None:
        missing = [name for name in node._specs if not node.has_parameter(name)]
        h.check(not missing, lambda: f'parameters no longer declared: {missing} ({after})')

    def body(change: Change) -> None:
        node = h.begin()
        declared(node, 'before this example')
        specs = node._specs
        params = [Parameter(name, value=value) for name, value in change.params]
        batches = [params] if change.atomic else [[p] for p in params]
        accepted = False
        for batch in batches:
            configs = {k: node.config(k) for k in node._sections}
            before = {p.name: node.get_parameter(p.name).value for p in batch}
            INPUTS[key] += 1
            h.note(key, ('atomically' if change.atomic else 'one by one', batch))
            if change.atomic:
                result = h.call('set_parameters_atomically', node.set_parameters_atomically,
                                batch)
            else:
                result = h.call('set_parameters', node.set_parameters, batch)[0]
            INPUTS[f'{key} (accepted)'] += result.successful
            fixed = [p.name for p in batch if not specs[p.name][1].runtime]
            invalid = [p.name for p in batch if not _validated(specs[p.name][1], p.value)[0]]
            if result.successful:
                h.check(not fixed, lambda: f'a fixed parameter changed at run time: {fixed}')
                h.check(not invalid, lambda: f'an invalid value was accepted: {invalid}')
                for p in {p.name: p for p in batch}.values():  # the last value of a name
                    section, spec = specs[p.name]
                    held = getattr(node.config(section), spec.field_name)
                    h.check(held == _validated(spec, p.value)[1],
                            lambda: f'{p.name}: the config holds {held!r}, set {_short(p.value)}')
                for section in {specs[p.name][0] for p in batch}:
                    config = node.config(section)
                    cls, prefix = node._sections[section]
                    h.check(from_values(cls, to_values(config, prefix), prefix) == config,
                            lambda: f'section {section} is not a valid config')
            else:
                h.check('\n' not in result.reason,
                        lambda: f'refusal of two lines: {result.reason!r}')
                for section, config in configs.items():
                    h.check(node.config(section) is config,
                            lambda: f'a refused change altered section {section}')
                for name, value in before.items():
                    h.check(node.has_parameter(name) and
                            _same(node.get_parameter(name).value, value),
                            lambda: (f'a refused change altered {name}: {_short(value)} -> '
                                     f'{_short(node.get_parameter(name).value)}'))
            accepted = accepted or result.successful
            declared(node, f'after {describe(batch)}, '
                           f'{"accepted" if result.successful else "refused"}')
        if accepted:  # a refused change left the very same configuration in place
            still_works(h, node_name, outputs)

    accepted, began = INPUTS[key + ' (accepted)'], time.perf_counter()
    ran = fuzz_until(key, budget, lambda: INPUTS[key], 1.9, changes(node_name), body)
    print(f'\n{key}: {ran} changes ({INPUTS[key + " (accepted)"] - accepted} accepted) in '
          f'{time.perf_counter() - began:.1f} s')
    assert ran >= budget


# --- what the fuzzing found: minimal reproducers ------------------------------------------------


@pytest.mark.ros
@pytest.mark.parametrize('node_name', ['ekf_estimator', 'dfl_controller'])
def test_unsetting_an_array_parameter_keeps_it_declared(node_name, harnesses):
    """
    Keep a parameter declared through a "not set" change (a NOT_SET value).

    Found by the fuzzing: the set-parameters callback validates None as the empty list and
    accepts it; rclpy then undeclares a parameter set to NOT_SET, so it can never be set
    again (``ros2 param set`` fails, ``obstacles.*`` of a running controller stay empty for
    good).  ``ConfiguredNode._validate_parameters`` has to refuse NOT_SET (an empty array
    already means "none").
    """
    h = harnesses(node_name)
    h.renew()  # the shipped parameters: one obstacle
    node = h.node
    node.set_parameters([Parameter('obstacles.epsilon', value=None)])
    assert node.has_parameter('obstacles.epsilon')
    assert node.set_parameters([Parameter('obstacles.epsilon', value=[0.2])])[0].successful


@pytest.mark.parametrize('text', ['clock.publish=\x1f', '\n=None', '0\n0=None'])
def test_a_bad_set_override_is_refused_on_one_line(text):
    """
    Refuse ``--set`` texts that are not NAME=VALUE or hold unreadable YAML in one line.

    Found by the fuzzing: ``parse_assignment`` (yaml_config.py) puts PyYAML's message, which
    spans two or more lines ('... in "<unicode string>", position 0'), into the ConfigError,
    and it and ``route_overrides`` (nodes.py) quote a text with a line break as it is.
    """
    with pytest.raises(ConfigError) as info:
        route_overrides([text], ['p3at_plant'])
    assert '\n' not in str(info.value), str(info.value)


def test_an_integer_too_long_to_read_in_a_set_override_is_refused():
    """
    Refuse ``--set NAME=99...9`` (5000 digits) with a ConfigError.

    Found by the fuzzing: PyYAML's int() of the literal raises ValueError (Python's limit of
    4300 digits), which ``parse_assignment`` does not catch: a traceback instead of a line.
    """
    with pytest.raises(ConfigError) as info:
        route_overrides(['seed=' + '9' * 5000], ['p3at_plant'])
    check_refusal(str(info.value), ['seed'])


@pytest.mark.ros
@pytest.mark.parametrize('name', ['noise.sigma_range', 'noise.sigma_heading',
                                  'noise.sigma_bearing'])
def test_a_tiny_accepted_noise_keeps_the_ekf_covariance_definite(name, harnesses):
    """
    Keep the EKF's covariance positive definite under the smallest accepted sensor noise.

    Found by the fuzzing: noise.sigma_range = 1e-20 (then in the documented range
    (0, 100]) made the EKF's covariance indefinite to round-off after one or two samples
    (eigenvalues -4e-37, 7e-41, 6e-8): the filter claimed to know the position exactly.
    The sensor noises now start at 1e-6 (a micrometre, a microradian): 1e-20 is refused,
    and at 1e-6 the filter stays definite.
    """
    h = harnesses('ekf_estimator')
    h.renew()
    node = h.node
    try:
        assert not node.set_parameters([Parameter(name, value=1e-20)])[0].successful
        assert node.set_parameters([Parameter(name, value=1e-6)])[0].successful
        for _ in range(5):
            still_works(h, 'ekf_estimator', None, strict=True)
    finally:
        h.renew()  # the next test meets the shipped parameters again
