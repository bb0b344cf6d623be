"""QoS profiles in rosbag2's v9 layout: words for policies, ``{sec, nsec}`` for durations."""

from p3at_nmpc.bag.qos import dump_qos_profiles, INFINITE_NS, parse_qos_profiles, QosProfile
import pytest
import yaml


def test_qos_profiles_round_trip_and_refuse_unknown_words():
    profiles = (QosProfile(), QosProfile('keep_all', 0, 'best_effort', 'transient_local',
                                         1, 2, 'manual_by_topic', INFINITE_NS, True))
    text = dump_qos_profiles(profiles)
    assert parse_qos_profiles(text) == profiles
    assert text.startswith('- history: keep_last\n  depth: 10\n  reliability: reliable\n')
    assert '  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n' in text
    with pytest.raises(ValueError, match='reliability'):
        QosProfile(reliability='sometimes')
    with pytest.raises(ValueError, match='lacks'):
        parse_qos_profiles('- {history: keep_last}')


def test_durations_split_into_seconds_and_nanoseconds():
    d = QosProfile(deadline=1_500_000_000, lifespan=7, liveliness_lease_duration=0).to_dict()
    assert d['deadline'] == {'sec': 1, 'nsec': 500_000_000}
    assert d['lifespan'] == {'sec': 0, 'nsec': 7}
    assert d['liveliness_lease_duration'] == {'sec': 0, 'nsec': 0}
    # rmw's infinite duration is 2^63 - 1 ns: 9223372036 s and 854775807 ns
    assert QosProfile().to_dict()['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert list(d) == ['history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
                       'liveliness', 'liveliness_lease_duration',
                       'avoid_ros_namespace_conventions']


def test_from_dict_reads_rosbag2_s_own_yaml():
    # offered_qos_profiles of a Jazzy metadata.yaml, as `ros2 bag record` writes it
    text = """
- history: unknown
  depth: 0
  reliability: best_effort
  durability: volatile
  deadline: {sec: 9223372036, nsec: 854775807}
  lifespan: {sec: 9223372036, nsec: 854775807}
  liveliness: automatic
  liveliness_lease_duration: {sec: 9223372036, nsec: 854775807}
  avoid_ros_namespace_conventions: false
"""
    (profile,) = parse_qos_profiles(text)
    assert profile == QosProfile(history='unknown', depth=0, reliability='best_effort')
    assert profile.deadline == INFINITE_NS
    assert QosProfile.from_dict(yaml.safe_load(text)[0]) == profile


@pytest.mark.parametrize('kwargs, words', [
    ({'history': 'keep_some'}, 'history'),
    ({'durability': 'persistent'}, 'durability'),
    ({'liveliness': 'sometimes'}, 'liveliness'),
    ({'depth': -1}, 'depth'),
    ({'depth': True}, 'depth'),
    ({'depth': 1.5}, 'depth'),
    ({'deadline': -1}, 'deadline'),
    ({'lifespan': 2.0}, 'lifespan'),
])
def test_an_impossible_profile_is_refused_by_name(kwargs, words):
    with pytest.raises(ValueError, match=words):
        QosProfile(**kwargs)


@pytest.mark.parametrize('text, words', [
    ('- [1, 2', 'not YAML'),
    ('history: keep_last', 'not a list'),
    ('- 3', 'not a list'),
    ('- {history: keep_last, depth: 1, reliability: reliable, durability: volatile, '
     'liveliness: automatic, avoid_ros_namespace_conventions: false, deadline: 5, '
     'lifespan: 5, liveliness_lease_duration: 5}', 'lacks'),
])
def test_malformed_profile_text_is_a_value_error(text, words):
    with pytest.raises(ValueError, match=words):
        parse_qos_profiles(text)


def test_no_offers_are_an_empty_tuple():
    assert parse_qos_profiles('') == parse_qos_profiles('  \n') == ()
    assert parse_qos_profiles(dump_qos_profiles([])) == ()
