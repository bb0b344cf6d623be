"""The hybrid of DFL (24) and NMPC (23): its rule in action, the hand-overs, its interface."""

import math

import numpy as np
from p3at_nmpc.app import roster
from p3at_nmpc.config import ConfigError, SharedConfig
from p3at_nmpc.control.dfl import DflConfig, DflController
from p3at_nmpc.control.hybrid import HybridConfig, HybridController, TransferLimit
from p3at_nmpc.control.nmpc import NmpcConfig
from p3at_nmpc.interfaces import Controller
from p3at_nmpc.model import rk4_np
from p3at_nmpc.obstacles import Obstacle
import pytest

FREE = SharedConfig(obstacles_x=(), obstacles_y=(), obstacles_radius=())
PAPER = SharedConfig()  # the obstacle at (-2, 0), met after 4 pi s
NMPC = NmpcConfig(max_obstacles=2)


def _hybrid(shared: SharedConfig = PAPER, config: HybridConfig = HybridConfig(),
            dfl: DflConfig = DflConfig()) -> HybridController:
    return HybridController.from_shared(config, shared, NMPC, dfl)


def _drive(controller, shared: SharedConfig, seconds: float):
    """Run ``controller`` on the exact unicycle (1); return times, poses, commands, infos."""
    x = np.array(shared.initial_pose)
    out = []
    for k in range(int(round(seconds / shared.dt))):
        t = k * shared.dt
        u, info = controller.compute(x, t)
        out.append((t, x.copy(), u.copy(), info))
        x = rk4_np(x, u, shared.dt, 4)
    return out


def test_release_below_engage_is_refused():
    with pytest.raises(ConfigError, match="'hybrid.release_distance' = 0.1 is below"):
        HybridConfig(engage_distance=0.3, release_distance=0.1)


def test_the_roster_builds_it_from_its_three_sections():
    hybrid = roster.build('controller', 'hybrid', PAPER,
                          {'kp': 2.0, 'max_obstacles': 3, 'hybrid.lookahead': 1.5})
    assert isinstance(hybrid, HybridController) and isinstance(hybrid, Controller)
    assert hybrid.dfl.config.kp == 2.0 and hybrid.max_obstacles == 3
    assert hybrid.config.lookahead == 1.5 and hybrid.switch.thresholds.lookahead == 1.5
    assert hybrid.nmpc.backend in ('codegen', 'vm')  # built (and called) at start-up
    assert 'hybrid: DFL' in hybrid.summary()


def test_in_free_space_it_is_the_dfl_step_for_step():
    hybrid = _hybrid(FREE)
    dfl = DflController.from_shared(DflConfig(), FREE)
    for t, x, u, info in _drive(hybrid, FREE, 20.0):
        assert info.mode == 'dfl'
        np.testing.assert_array_equal(u, dfl.compute(x, t)[0])
    assert hybrid.max_fallback_steps is None and hybrid.blocked is None


def test_near_the_obstacle_the_nmpc_runs_and_hands_back_past_it():
    hybrid = _hybrid()
    run = _drive(hybrid, PAPER, 25.0)
    modes = [info.mode for _, _, _, info in run]
    switches = [k for k in range(1, len(modes)) if modes[k] != modes[k - 1]]
    assert modes[0] == 'dfl' and len(switches) == 2, switches
    engage, release = (run[k][0] for k in switches)
    reached = 4.0 * math.pi  # the reference reaches the obstacle's centre
    assert reached - 4.0 < engage < reached - 2.0  # lookahead 2 s, before the inflated circle
    assert reached < release < reached + 4.0
    gaps = [math.hypot(x[0] + 2.0, x[1]) - 0.33 for _, x, _, _ in run]
    assert min(gaps) > -0.01  # the NMPC kept out of the inflated obstacle (19)
    assert all(run[k][3].predicted.shape == (21, 3) for k in range(switches[0], switches[1]))
    assert hybrid.max_fallback_steps is None  # back in DFL mode


def test_neither_switch_steps_the_command_beyond_a_max_and_w_accel_max():
    hybrid = _hybrid()
    run = _drive(hybrid, PAPER, 25.0)
    bound = np.array([PAPER.a_max * PAPER.dt, HybridConfig().w_accel_max * PAPER.dt])
    modes = [info.mode for _, _, _, info in run]
    for k in range(1, len(run)):
        if modes[k] != modes[k - 1]:
            step = np.abs(run[k][2] - run[k - 1][2])
            assert np.all(step <= bound + 1e-12), (run[k][0], modes[k], step)


def _engaging(warm: bool) -> tuple[float, int]:
    """Return how far the NMPC's first speeds are from the DFL's last, and the limited steps."""
    hybrid = _hybrid()
    if not warm:  # the NMPC then starts from its reference, as a controller of its own does
        hybrid.nmpc.warm_start = lambda X, U, t: None
    first = []
    compute = hybrid.nmpc.compute

    def recorded(x, t):
        u, info = compute(x, t)
        first.append(u)
        return u, info

    hybrid.nmpc.compute = recorded
    run = _drive(hybrid, PAPER, 12.0)
    k = next(k for k, (_, _, _, info) in enumerate(run) if info.mode == 'nmpc')
    speeds = np.array([u[0] for u in first[:3]])  # the NMPC's own, before the limit
    return float(np.abs(speeds - run[k - 1][2][0]).max()), hybrid.limit.limited_steps


def test_the_nmpc_starts_from_the_dfl_prediction_not_from_the_reference():
    warm, warm_limited = _engaging(True)
    cold, cold_limited = _engaging(False)
    assert warm < 0.6 * cold and warm_limited < cold_limited, (warm, cold)


def test_the_dfl_takes_over_at_the_speed_commanded_and_rejoins_its_reference():
    hybrid = _hybrid()
    run = _drive(hybrid, PAPER, 25.0)
    modes = [info.mode for _, _, _, info in run]
    k = max(k for k in range(1, len(modes)) if modes[k] == 'dfl' and modes[k - 1] == 'nmpc')
    assert run[k][2][0] == pytest.approx(run[k - 1][2][0], abs=1e-12)  # xi = v: no step
    t, x, _, info = run[-1]
    assert math.hypot(x[0] - info.reference[0], x[1] - info.reference[1]) < 0.05


def test_reset_forgets_the_mode_and_update_config_reaches_each_part():
    hybrid = _hybrid()
    _drive(hybrid, PAPER, 1.0)
    assert hybrid.mode == 'dfl'
    hybrid.reset()
    assert hybrid.mode is None
    hybrid.update_config(DflConfig(kp=3.0))
    hybrid.update_config(NmpcConfig(max_obstacles=2, commit_margin=0.1))
    hybrid.update_config(HybridConfig(engage_distance=0.3, release_distance=0.5,
                                      w_accel_max=1.0))
    assert hybrid.dfl.config.kp == 3.0 and hybrid.nmpc.config.commit_margin == 0.1
    assert hybrid.switch.thresholds.engage_distance == 0.3
    assert hybrid.limit.step[1] == pytest.approx(0.1)
    with pytest.raises(ValueError, match='horizon_steps'):
        hybrid.update_config(NmpcConfig(max_obstacles=2, horizon_steps=10))


def test_obstacles_and_trajectories_reach_both_and_too_many_are_refused():
    hybrid = _hybrid()
    two = (Obstacle(0.0, 2.0, 0.3), Obstacle(0.0, -2.0, 0.3))
    hybrid.set_obstacles(two)
    assert hybrid.obstacles == two == hybrid.nmpc.obstacles == hybrid.dfl.obstacles
    with pytest.raises(ValueError, match='max_obstacles'):
        hybrid.set_obstacles(two + (Obstacle(5.0, 5.0, 0.3),))


def test_a_bad_pose_gives_zero_velocity_and_keeps_the_mode():
    hybrid = _hybrid()
    hybrid.compute(np.array(PAPER.initial_pose), 0.0)
    u, info = hybrid.compute(np.array([math.nan, 0.0, 0.0]), 0.1)
    assert np.all(u == 0.0) and info.status == 'invalid_input' and info.mode == 'dfl'


def test_the_transfer_limit_acts_until_the_command_is_reached():
    limit = TransferLimit(0.03, 0.2)
    last = np.array([0.5, 0.0])
    assert np.array_equal(limit(last, np.array([0.9, 1.0])), [0.9, 1.0])  # inactive
    limit.active = True
    out = limit(last, np.array([0.9, -1.0]))
    np.testing.assert_allclose(out, [0.53, -0.2])
    assert limit.active and limit.limited_steps == 1
    assert np.array_equal(limit(out, np.array([0.55, -0.3])), [0.55, -0.3])
    assert not limit.active
