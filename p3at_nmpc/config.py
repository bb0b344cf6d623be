"""
Configuration dataclasses that double as the ROS parameter schema.

Every configurable number of the package is a field of a frozen dataclass declared with
:func:`param`.  The field's metadata carries what a ROS parameter needs: its dotted ROS name,
a description, an allowed range or set of choices, and whether it may change at run time.
The simulation reads these dataclasses from the YAML file directly
(:mod:`p3at_nmpc.app.params_file`); the nodes declare one ROS parameter per field
(:mod:`p3at_nmpc.ros.node_base`).  So the schema, its defaults, its validation and its
documentation live in exactly one place.

Validation returns a one-line message naming the parameter, the value and the allowed range,
so that a node can print it and exit without a traceback.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import math
from typing import Any, Iterator, Mapping, Sequence, TypeVar

__all__ = [
    'ConfigError',
    'param',
    'ParamSpec',
    'param_specs',
    'from_values',
    'to_values',
    'validate_value',
    'SharedConfig',
]

T = TypeVar('T')


class ConfigError(ValueError):
    """A parameter value outside its documented domain; the message is one line."""


@dataclass(frozen=True)
class ParamSpec:
    """What one configuration field means as a ROS parameter."""

    field_name: str
    ros_name: str
    default: Any
    description: str
    kind: type  # float, int, bool, str, or list (of float) / list_int / list_str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    length: int | None = None  # required length of an array parameter
    runtime: bool = True  # may be changed while the node runs
    lo_open: bool = False  # the lower bound itself is excluded (strictly positive)

    def range_text(self) -> str:
        """Describe the allowed values in words, for error messages and descriptors."""
        parts = []
        if self.choices is not None:
            parts.append('one of ' + ', '.join(self.choices))
        if self.lo is not None or self.hi is not None:
            lo = '-inf' if self.lo is None else _number_text(self.lo)
            hi = 'inf' if self.hi is None else _number_text(self.hi)
            parts.append(f'{"(" if self.lo_open else "["}{lo}, {hi}]')
        if self.length is not None:
            parts.append(f'exactly {self.length} elements')
        if not parts:
            parts.append(_KIND_WORDS[self.kind_key])
        return ', '.join(parts)

    @property
    def kind_key(self) -> str:
        """Return the parameter's type as a short word: float, int, bool, str, floats, ...."""
        return self.kind if isinstance(self.kind, str) else self.kind.__name__


def _number_text(value: float) -> str:
    """Write a bound exactly when it is a whole number (2147483647, not 2.14748e+09)."""
    if float(value).is_integer() and abs(value) < 1e15:
        return str(int(value))
    return f'{value:g}'


_KIND_WORDS = {
    'float': 'a finite number', 'int': 'an integer', 'bool': 'true or false', 'str': 'a string',
    'floats': 'a list of finite numbers', 'ints': 'a list of integers',
    'strs': 'a list of strings',
}


def param(default: Any, description: str, *, name: str | None = None,
          lo: float | None = None, hi: float | None = None, lo_open: bool = False,
          choices: Sequence[str] | None = None, length: int | None = None,
          kind: str | None = None, runtime: bool = True) -> Any:
    """
    Declare a configuration field with its ROS parameter metadata.

    ``kind`` is inferred from the default (``floats`` for a tuple of numbers, ``strs`` for a
    tuple of strings); give it explicitly for an empty tuple.  ``runtime=False`` marks a value
    that a running solver cannot take (a horizon length, a window size): a change is refused.
    """
    if kind is None:
        kind = _infer_kind(default)
    meta = {'p3at': {'ros_name': name, 'description': description, 'lo': lo, 'hi': hi,
                     'lo_open': lo_open, 'choices': tuple(choices) if choices else None,
                     'length': length, 'kind': kind, 'runtime': runtime}}
    if isinstance(default, (list, tuple)):
        default = tuple(default)
    return field(default=default, metadata=meta)


def _infer_kind(default: Any) -> str:
    if isinstance(default, bool):
        return 'bool'
    if isinstance(default, int):
        return 'int'
    if isinstance(default, float):
        return 'float'
    if isinstance(default, str):
        return 'str'
    if isinstance(default, (list, tuple)) and default:
        if all(isinstance(v, str) for v in default):
            return 'strs'
        if all(isinstance(v, int) and not isinstance(v, bool) for v in default):
            return 'ints'
        return 'floats'
    raise TypeError(f'cannot infer the parameter kind of {default!r}; pass kind=')


def param_specs(cls: type, prefix: str = '') -> Iterator[ParamSpec]:
    """Yield the :class:`ParamSpec` of every :func:`param` field of a config dataclass."""
    for f in dataclasses.fields(cls):
        meta = f.metadata.get('p3at')
        if meta is None:
            continue
        ros_name = prefix + (meta['ros_name'] or f.name)
        yield ParamSpec(field_name=f.name, ros_name=ros_name, default=f.default,
                        description=meta['description'], kind=meta['kind'], lo=meta['lo'],
                        hi=meta['hi'], choices=meta['choices'], length=meta['length'],
                        runtime=meta['runtime'], lo_open=meta['lo_open'])


def validate_value(spec: ParamSpec, value: Any) -> Any:
    """
    Return ``value`` coerced to the spec's type, or raise :class:`ConfigError`.

    Integers are accepted for float parameters (YAML writes ``1`` for ``1.0``); lists become
    tuples; NaN and Inf are refused everywhere.
    """
    kind = spec.kind_key

    def fail(reason: str = '') -> ConfigError:
        why = f' ({reason})' if reason else ''
        return ConfigError(f"parameter '{spec.ros_name}' = {_value_text(value)} is "
                           f'invalid{why}: allowed {spec.range_text()}')

    if kind in ('floats', 'ints', 'strs'):
        if value is None:
            value = ()
        if isinstance(value, (str, bytes)):
            raise fail('not a list')
        if not isinstance(value, (list, tuple)):
            try:
                value = tuple(value)
            except TypeError:
                raise fail('not a list') from None
        scalar = {'floats': 'float', 'ints': 'int', 'strs': 'str'}[kind]
        items = tuple(_coerce_scalar(scalar, v, fail) for v in value)
        if spec.length is not None and len(items) != spec.length:
            raise fail(f'{len(items)} elements')
        for v in items:
            _check_bounds(spec, v, fail)
        return items
    item = _coerce_scalar(kind, value, fail)
    _check_bounds(spec, item, fail)
    return item


def _value_text(value: Any, limit: int = 200) -> str:
    """Return a value's repr for a one-line message: never raising, never long."""
    try:
        text = repr(value)
    except ValueError:  # it holds an integer of more digits than Python prints
        return f'<{type(value).__name__} holding a huge integer>'
    if '\n' in text:  # an object that prints on several lines
        text = ' '.join(text.split())
    return text if len(text) <= limit else text[:limit] + '...'


def _coerce_scalar(kind: str, value: Any, fail: Any) -> Any:
    if kind == 'bool':
        if isinstance(value, bool):
            return value
        raise fail('not a boolean')
    if kind == 'str':
        if isinstance(value, str):
            return value
        raise fail('not a string')
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail('not a number')
    if kind == 'int':
        if isinstance(value, float):
            if not value.is_integer():
                raise fail('not an integer')
            value = int(value)
        return int(value)
    try:
        value = float(value)
    except OverflowError:  # an integer beyond the largest float
        raise fail('not finite') from None
    if not math.isfinite(value):
        raise fail('not finite')
    return value


def _check_bounds(spec: ParamSpec, value: Any, fail: Any) -> None:
    if spec.choices is not None and value not in spec.choices:
        raise fail()
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if spec.lo is not None and (value < spec.lo or (spec.lo_open and value == spec.lo)):
            raise fail()
        if spec.hi is not None and value > spec.hi:
            raise fail()


def from_values(cls: type[T], values: Mapping[str, Any], prefix: str = '') -> T:
    """
    Build a config dataclass from ROS-named values (missing names keep their defaults).

    Every value is validated; the dataclass's own ``__post_init__`` then checks relations
    between fields (equal lengths of the landmark lists, for instance).
    """
    kwargs = {}
    for spec in param_specs(cls, prefix):
        if spec.ros_name in values:
            kwargs[spec.field_name] = validate_value(spec, values[spec.ros_name])
    return cls(**kwargs)


def to_values(config: Any, prefix: str = '') -> dict[str, Any]:
    """Return the ROS-named values of a config dataclass instance."""
    return {spec.ros_name: getattr(config, spec.field_name)
            for spec in param_specs(type(config), prefix)}


def _require_equal_lengths(names: Sequence[str], *lists: Sequence[Any]) -> None:
    lengths = [len(v) for v in lists]
    if len(set(lengths)) > 1:
        detail = ', '.join(f"'{n}' has {k}" for n, k in zip(names, lengths))
        raise ConfigError(f'parameters {", ".join(names)} must have equal lengths: {detail}')


#: Every position of the world is within +-WORLD [m] (and so are the angles of a pose list):
#: 10 km, where double precision still resolves nanometres.  Without a range, an
#: initial_pose of 1e300 was accepted and the estimator never localised.
WORLD = 1e4


@dataclass(frozen=True)
class SharedConfig:
    """
    The world and noise description that every node reads the same way (docs/design.md, section 5).

    Table I of the paper gives the noise values; the circle, landmarks and obstacle are our
    reading of the paper's scenario (``docs/background.md``).
    """

    dt: float = param(0.1, 'sample time of the sensors and of control [s] (Table I: 0.1)',
                      lo=1e-3, hi=10.0, runtime=False)
    seed: int = param(1, 'seed of the plant noise generator', lo=0, hi=2**31 - 1,
                      runtime=False)
    initial_pose: tuple[float, ...] = param(
        (2.3, 0.0, 1.7707963267948966), "the plant's true start [x m, y m, theta rad]; like "
        'every position of the world within +-1e4 m (one range holds the list: theta too)',
        length=3, lo=-WORLD, hi=WORLD, runtime=False)
    initial_estimate: tuple[float, ...] = param(
        (2.0, 0.0, 1.5707963267948966), "the estimators' prior mean [x m, y m, theta rad]",
        length=3, lo=-WORLD, hi=WORLD, runtime=False)
    initial_covariance: tuple[float, ...] = param(
        (0.1, 0.1, 0.1), 'diagonal of the prior covariance Sigma_0 [m^2, m^2, rad^2] (Table I); '
        'at most 1e4: a standard deviation of 100 m says nothing more in a 1e4 m world',
        length=3, lo=0.0, lo_open=True, hi=1e4, runtime=False)
    landmarks_x: tuple[float, ...] = param(
        (4.0, -4.0, -4.0, 4.0), 'landmark x positions [m]', name='landmarks.x', kind='floats',
        lo=-WORLD, hi=WORLD)
    landmarks_y: tuple[float, ...] = param(
        (4.0, 4.0, -4.0, -4.0), 'landmark y positions [m]', name='landmarks.y', kind='floats',
        lo=-WORLD, hi=WORLD)
    obstacles_x: tuple[float, ...] = param(
        (-2.0,), 'circular obstacle centres, x [m]; empty: none', name='obstacles.x',
        kind='floats', lo=-WORLD, hi=WORLD)
    obstacles_y: tuple[float, ...] = param(
        (0.0,), 'circular obstacle centres, y [m]', name='obstacles.y', kind='floats',
        lo=-WORLD, hi=WORLD)
    obstacles_radius: tuple[float, ...] = param(
        (0.3,), 'circular obstacle radii r_o [m]: from 1 mm (the square of a smaller one '
        'can underflow in (19))', name='obstacles.radius', kind='floats', lo=1e-3, hi=100.0)
    obstacles_epsilon: tuple[float, ...] = param(
        (), 'relative back-off eps of (19) per obstacle; empty: obstacles.default_epsilon for all',
        name='obstacles.epsilon', kind='floats', lo=0.0, hi=10.0)
    obstacle_epsilon: float = param(0.1, 'default relative back-off eps of (19)',
                                    name='obstacles.default_epsilon', lo=0.0, hi=10.0)
    obstacles_velocity_x: tuple[float, ...] = param(
        (), 'obstacle velocities, x, one per obstacle (constant) [m/s]; empty: all stand',
        name='obstacles.velocity.x', kind='floats', lo=-10.0, hi=10.0)
    obstacles_velocity_y: tuple[float, ...] = param(
        (), 'obstacle velocities, y [m/s]; empty: all stand', name='obstacles.velocity.y',
        kind='floats', lo=-10.0, hi=10.0)
    robot_radius: float = param(
        0.4, "the robot's footprint radius [m]: the circle round the P3-AT's 626 x 505 mm "
        'body; two robots collide when their centres come closer than the sum of their radii',
        name='robot_radius', lo=0.05, hi=5.0)
    laser_mount: tuple[float, ...] = param(
        (0.16, 0.0, 0.0), "the laser's pose on the robot (frame laser in base_link) [x m, y m, "
        'yaw rad]: the plant casts its rays from there, the controllers place what the scan '
        'sees from there', name='sensors.scan.mount', length=3, lo=-10.0, hi=10.0,
        runtime=False)
    trajectory_kind: str = param('circle', 'reference trajectory (17)', name='trajectory.kind',
                                 choices=('circle', 'figure_eight', 'waypoints', 'path'),
                                 runtime=False)
    trajectory_center: tuple[float, ...] = param(
        (0.0, 0.0), 'circle / figure-eight centre [m]', name='trajectory.center', length=2,
        lo=-WORLD, hi=WORLD, runtime=False)
    trajectory_radius: float = param(2.0, 'circle radius; figure-eight half-size [m]',
                                     name='trajectory.radius', lo=0.0, lo_open=True, hi=1e4,
                                     runtime=False)
    trajectory_speed: float = param(0.5, 'nominal reference speed v_r [m/s]',
                                    name='trajectory.speed', lo=0.0, lo_open=True, hi=2.0,
                                    runtime=False)
    trajectory_waypoints_x: tuple[float, ...] = param(
        (), 'waypoints x [m] (kind waypoints, at least 3)', name='trajectory.waypoints.x',
        kind='floats', lo=-WORLD, hi=WORLD, runtime=False)
    trajectory_waypoints_y: tuple[float, ...] = param(
        (), 'waypoints y [m]', name='trajectory.waypoints.y', kind='floats', lo=-WORLD,
        hi=WORLD, runtime=False)
    trajectory_closed: bool = param(True, 'waypoints: close the curve into a loop',
                                    name='trajectory.closed', runtime=False)
    sigma_range: float = param(0.01, 'range noise s_R [m] (Table I)', name='noise.sigma_range',
                               lo=1e-6, hi=100.0)
    sigma_heading: float = param(0.001, 'heading noise s_phi [rad] (Table I)',
                                 name='noise.sigma_heading', lo=1e-6, hi=10.0)
    sigma_bearing: float = param(0.001, 'bearing noise s_beta [rad] (Table I)',
                                 name='noise.sigma_bearing', lo=1e-6, hi=10.0)
    alpha: tuple[float, ...] = param(
        (0.01, 0.001, 0.001, 0.01),
        'motion-noise coefficients a1..a4 of (11)-(14): s_v^2 = a1 v^2 + a2 w^2, '
        's_w^2 = a3 v^2 + a4 w^2', name='noise.alpha', length=4, lo=0.0, hi=10.0)
    v_min: float = param(0.0, 'lower bound on the linear velocity [m/s] (15)',
                         name='limits.v_min', lo=-5.0, hi=5.0, runtime=False)
    v_max: float = param(2.0, 'upper bound on the linear velocity [m/s] (15)',
                         name='limits.v_max', lo=0.0, lo_open=True, hi=5.0, runtime=False)
    cmd_vel_stamped: bool = param(False, 'cmd_vel carries geometry_msgs/TwistStamped instead '
                                  'of Twist (Nav2: enable_stamped_cmd_vel)', runtime=False)
    w_max: float = param(2.0, 'bound on |angular velocity| [rad/s] (15)', name='limits.w_max',
                         lo=0.0, lo_open=True, hi=10.0, runtime=False)
    a_max: float = param(0.3, "bound on the reference's acceleration and braking when timing "
                         "a path, and on the hybrid's change of v after a switch [m/s^2] (the "
                         "P3-AT's TransAccel, 300 mm/s^2)",
                         name='limits.a_max',
                         lo=0.0, lo_open=True, hi=10.0, runtime=False)

    def __post_init__(self) -> None:
        """Check relations between fields that a single range cannot express."""
        _require_equal_lengths(('landmarks.x', 'landmarks.y'), self.landmarks_x,
                               self.landmarks_y)
        _require_equal_lengths(('obstacles.x', 'obstacles.y', 'obstacles.radius'),
                               self.obstacles_x, self.obstacles_y, self.obstacles_radius)
        for name, values in (('obstacles.epsilon', self.obstacles_epsilon),
                             ('obstacles.velocity.x', self.obstacles_velocity_x),
                             ('obstacles.velocity.y', self.obstacles_velocity_y)):
            if values and len(values) != len(self.obstacles_x):
                raise ConfigError(f"parameter '{name}' has {len(values)} elements: allowed "
                                  f'empty or one per obstacle ({len(self.obstacles_x)})')
        _require_equal_lengths(('trajectory.waypoints.x', 'trajectory.waypoints.y'),
                               self.trajectory_waypoints_x, self.trajectory_waypoints_y)
        if self.trajectory_kind == 'waypoints' and len(self.trajectory_waypoints_x) < 3:
            raise ConfigError("parameter 'trajectory.waypoints.x' needs at least 3 points "
                              "when 'trajectory.kind' is waypoints")
        if self.v_min >= self.v_max:
            raise ConfigError(f"parameter 'limits.v_min' = {self.v_min} must be below "
                              f"'limits.v_max' = {self.v_max}")
