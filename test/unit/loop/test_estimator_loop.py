"""The estimator's loop (loop/estimator_loop.py), fed message by message as a node feeds it."""

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.ekf import Ekf
from p3at_nmpc.estimation.mhe import Mhe
from p3at_nmpc.loop.estimator_loop import EstimatorLoop, EstimatorLoopConfig, NS
from p3at_nmpc.loop.status import MemoryLog, OK, WARN
from p3at_nmpc.model import landmark_measurement_np
import pytest

SHARED = SharedConfig()
START = 1_000 * NS  # the node clock's reading at the first sample [ns]
POSE = np.array(SHARED.initial_pose)
LANDMARKS = np.column_stack([SHARED.landmarks_x, SHARED.landmarks_y])


def sample(pose=POSE):
    """Return the noise-free heading and landmarks of ``pose``."""
    rb = landmark_measurement_np(pose, LANDMARKS)
    return pose[2], (np.arange(len(LANDMARKS)), rb[:, 0], rb[:, 1])


def loop(estimator_class=Ekf, **config):
    log = MemoryLog()
    return EstimatorLoop(estimator_class(SHARED), SHARED, EstimatorLoopConfig(**config), log), log


@pytest.mark.parametrize('estimator_class', [Ekf, Mhe])
def test_heading_and_landmarks_of_one_stamp_make_one_estimate(estimator_class):
    lp, _ = loop(estimator_class)
    heading, landmarks = sample()
    assert lp.on_heading(START, heading, START + 1000) == []  # waits for its partner
    out = lp.on_landmarks(START, landmarks, 0, START + 2000)
    assert len(out) == 1 and out[0].stamp == START
    np.testing.assert_allclose(out[0].pose[:2], POSE[:2], atol=0.01)  # from a prior 0.3 m off
    assert lp.estimator.stats.measurements_used == 1
    assert lp.status().level == OK


def test_a_part_without_its_partner_is_fused_alone_after_the_pair_timeout():
    lp, _ = loop(pair_timeout=0.05)
    heading, landmarks = sample()
    lp.on_landmarks(START, landmarks, 0, START)
    assert lp.poll(START + int(0.04 * NS)) == []
    out = lp.poll(START + int(0.06 * NS))
    assert len(out) == 1 and out[0].stamp == START


def test_a_sample_is_predicted_to_under_the_commands_held_meanwhile():
    lp, _ = loop(pair_timeout=0.0)
    heading, landmarks = sample()
    lp.on_heading(START, heading, START)
    lp.on_landmarks(START, landmarks, 0, START)
    lp.on_command(np.array([0.5, 0.0]), None, START + int(0.02 * NS))
    lp.on_command(np.array([9.0, 0.0]), None, START + int(0.06 * NS))  # clipped to v_max 2
    # The mean over [0, 0.1): 0.5 m/s for 0.04 s, 2 m/s for 0.04 s, zero before 0.02 s.
    mean = lp.commands.mean(START / NS, (START + NS // 10) / NS)
    np.testing.assert_allclose(mean, [0.5 * 0.4 + 2.0 * 0.4, 0.0], atol=1e-6)
    before = lp.estimator.t
    lp.on_heading(START + NS // 10, heading, START + NS // 10)
    assert lp.estimator.t - before == pytest.approx(0.1)


def test_a_command_that_cannot_be_read_counts_as_a_stop():
    lp, _ = loop()
    lp.on_command(np.array([0.5, 0.0]), None, START)
    lp.reject('cmd_vel', 'cmd_vel is not finite')
    lp.on_command(None, None, START + NS // 20)
    np.testing.assert_array_equal(lp.commands.at(START / NS + 0.06), [0.0, 0.0])
    assert lp.status().values['messages_rejected'] == 1


def test_a_stale_command_is_not_predicted_with_as_the_robot_refuses_it():
    lp, _ = loop()
    lp.on_command(np.array([0.5, 0.0]), START, START)
    late = START + NS  # the robot stopped at START + 0.5 s: its watchdog
    lp.on_command(np.array([0.4, 0.0]), START + NS // 5, late)  # stamped 0.8 s before
    # What the robot did at 0.3 s is not rewritten, and it stands still now.
    np.testing.assert_array_equal(lp.commands.at(START / NS + 0.3), [0.5, 0.0])
    np.testing.assert_array_equal(lp.mux.select(late / NS + 0.05).u, [0.0, 0.0])
    assert lp.mux.commands_stale == 1


@pytest.mark.parametrize('stamp, reason', [(0, 'not set'), (START + 5 * NS, 'ahead')])
def test_a_sample_with_an_unset_or_far_future_stamp_is_refused(stamp, reason):
    lp, log = loop()
    heading, landmarks = sample()
    assert lp.on_heading(stamp, heading, START) == []
    assert lp.on_landmarks(stamp, landmarks, 0, START) == []
    assert lp.messages_rejected == 2 and lp.estimator.stats.measurements_used == 0
    assert any(reason in text for _, text in log.lines)


def test_a_message_that_carries_nothing_usable_is_not_an_update():
    # A cloud whose every point was unusable (all NaN: skipped by the parser) on a stamp of
    # its own: no prediction, no estimate published, nothing counted as used.
    lp, _ = loop(pair_timeout=0.0)
    heading, landmarks = sample()
    lp.on_heading(START, heading, START)
    assert len(lp.on_landmarks(START, landmarks, 0, START)) == 1
    t = lp.estimator.t
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0))
    assert lp.on_landmarks(START + NS // 20, empty, 4, START + NS // 20) == []
    assert lp.estimator.t == t
    assert lp.status().values['elements_skipped'] == 4


def test_nothing_is_published_until_a_sample_fixes_the_pose():
    lp, _ = loop(pair_timeout=0.0)
    heading, _ = sample()
    assert lp.on_heading(START, heading, START) == []  # the heading alone fixes no position
    status = lp.status()
    assert status.level == WARN and 'fixes the pose' in status.message
    _, landmarks = sample()
    assert len(lp.on_landmarks(START + NS // 10, landmarks, 0, START + NS // 10)) == 1


def test_the_status_warns_while_it_waits_and_when_samples_stop():
    lp, _ = loop()
    status = lp.status()
    assert status.level == WARN and 'waiting for sensors' in status.message
    heading, landmarks = sample()
    lp.on_heading(START, heading, START)
    lp.on_landmarks(START, landmarks, 0, START)
    lp.on_command(np.zeros(2), None, START + 2 * NS)
    status = lp.status()
    assert status.level == WARN and 'no sensor sample' in status.message
    for key in ('update_time_ms', 'update_time_ms_max', 'measurements_used',
                'messages_rejected'):
        assert key in status.values
