"""The recorder's decisions without ROS: which topics, which subscription QoS, which config."""

import re

from p3at_nmpc.bag.qos import QosProfile
from p3at_nmpc.bag.recording import (default_output, matches_all, RecorderConfig,
                                     subscription_qos, TopicSelector)
from p3at_nmpc.config import ConfigError
import pytest

RELIABLE = QosProfile(history='unknown', depth=0)
BEST_EFFORT = QosProfile(reliability='best_effort')
LATCHED = QosProfile(durability='transient_local')


def test_default_selection_is_everything_but_ros_internals():
    default = RecorderConfig()
    selector = TopicSelector(default.topics, default.topic_regex, default.exclude_regex)
    assert selector.wants('/cmd_vel') and selector.wants('/robot1/sensors/landmarks')
    assert not selector.wants('/rosout') and not selector.wants('/robot1/parameter_events')


def test_listed_topics_only_unless_a_regex_adds_more():
    listed = TopicSelector(['/robot1/cmd_vel', '/rosout'], '', '/rosout')
    assert listed.wants('/robot1/cmd_vel') and listed.wants('/rosout')
    assert not listed.wants('/cmd_vel')
    both = TopicSelector(['/robot1/cmd_vel'], 'odom', '')
    assert both.wants('/robot1/cmd_vel') and both.wants('/ground_truth/odom')
    assert not both.wants('/diagnostics')
    regex = TopicSelector([], '^/robot1/', 'markers')
    assert regex.wants('/robot1/cmd_vel') and not regex.wants('/robot1/world/markers')
    assert not regex.wants('/robot2/cmd_vel')


@pytest.mark.parametrize('offers, reliability, durability', [
    ([RELIABLE], 'reliable', 'volatile'),
    ([RELIABLE, BEST_EFFORT], 'best_effort', 'volatile'),
    ([LATCHED], 'reliable', 'transient_local'),
    ([LATCHED, RELIABLE], 'reliable', 'volatile'),
    ([QosProfile(reliability='best_effort', durability='transient_local')],
     'best_effort', 'transient_local'),
])
def test_subscription_qos_matches_every_publisher(offers, reliability, durability):
    qos = subscription_qos(offers)
    assert (qos.reliability, qos.durability, qos.history) == (reliability, durability,
                                                              'keep_last')
    assert qos.depth >= 100
    assert matches_all(qos, offers)


def test_a_weaker_new_publisher_needs_a_new_subscription():
    assert not matches_all(subscription_qos([RELIABLE]), [RELIABLE, BEST_EFFORT])
    assert not matches_all(subscription_qos([LATCHED]), [LATCHED, RELIABLE])
    assert matches_all(subscription_qos([BEST_EFFORT]), [RELIABLE, LATCHED])


def test_bad_regex_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"parameter 'exclude_regex' = '\[' is invalid"):
        RecorderConfig(exclude_regex='[')


def test_default_output_is_a_utc_timestamped_name():
    assert re.fullmatch(r'p3at_bag_\d{4}_\d\d_\d\d-\d\d_\d\d_\d\d', default_output())
