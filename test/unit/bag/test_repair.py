"""
Repairing the bag of a killed recorder: whatever was flushed survives, nothing else breaks.

A kill -9 leaves exactly the bytes the writer had handed to the operating system; these
tests take that image of a recording (flushed in groups of K messages, plus an unflushed
tail) and cut it at every kind of place.
"""

import os
import tempfile

from geometry_msgs.msg import Twist
from hypothesis import given, settings, strategies as st
from mcap.reader import make_reader
from p3at_nmpc.bag.metadata import TopicInfo
from p3at_nmpc.bag.msgdefs import message_definition
from p3at_nmpc.bag.qos import QosProfile
from p3at_nmpc.bag.reader import read_bag
from p3at_nmpc.bag.repair import main, repair, RepairError
from p3at_nmpc.bag.writer import BagWriter
import pytest
from rclpy.serialization import serialize_message
import yaml

K = 7       # messages per flush (one chunk each)
GROUPS = 6  # flushes before the "kill"
TAIL = 3    # messages received after the last flush: lost by a kill
T0 = 1_000_000_000
QOS = (QosProfile(reliability='best_effort', depth=3),)


def _write(writer, i):
    msg = Twist()
    msg.linear.x = float(i)
    writer.write('/cmd_vel', T0 + i, serialize_message(msg))


class Recording(tuple):
    """(image a kill leaves, file size after each flush, closed bag dir), shown briefly."""

    def __repr__(self):
        return f'Recording({len(self[0])} bytes, flushes at {self[1]})'


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    """Record; return the image a kill leaves, the file size after each flush, the bag."""
    bag_dir = tmp_path_factory.mktemp('rec') / 'rec'
    writer = BagWriter(bag_dir)
    writer.add_topic(TopicInfo('/cmd_vel', message_definition('geometry_msgs/msg/Twist'), QOS))
    sizes = []
    for i in range(K * GROUPS):
        _write(writer, i)
        if i % K == K - 1:
            writer.flush()
            sizes.append(writer.bytes_written)
    for i in range(K * GROUPS, K * GROUPS + TAIL):
        _write(writer, i)
    image = (bag_dir / 'rec_0.mcap').read_bytes()
    writer.close()
    return Recording((image, sizes, bag_dir))


def _crashed_bag(root, image):
    bag_dir = os.path.join(root, 'crashed')
    os.mkdir(bag_dir)
    with open(os.path.join(bag_dir, 'crashed_0.mcap'), 'wb') as f:
        f.write(image)
    return bag_dir


def _indices(bag_dir):
    return [int(m.linear.x) for _, m in read_bag(bag_dir).get('/cmd_vel', [])]


def test_a_killed_recording_is_unreadable_until_repaired(recording, tmp_path):
    image, sizes, _ = recording
    assert len(image) == sizes[-1]  # the unflushed tail never reached the file
    bag_dir = _crashed_bag(tmp_path, image)
    with pytest.raises(Exception):
        read_bag(bag_dir)
    report = repair(bag_dir)
    assert report.message_counts == {'/cmd_vel': K * GROUPS}
    assert (report.was_complete, report.bytes_dropped) == (False, 0)
    assert 'did not close' in report.stop_reason
    assert _indices(bag_dir) == list(range(K * GROUPS))
    with open(os.path.join(bag_dir, 'crashed_0.mcap'), 'rb') as f:
        assert make_reader(f).get_summary().statistics.message_count == K * GROUPS
    with open(os.path.join(bag_dir, 'metadata.yaml')) as f:
        meta = yaml.safe_load(f)['rosbag2_bagfile_information']
    topic = meta['topics_with_message_count'][0]
    assert topic['message_count'] == meta['message_count'] == K * GROUPS
    assert topic['topic_metadata']['offered_qos_profiles'] == [q.to_dict() for q in QOS]
    assert topic['topic_metadata']['type_description_hash'] == (
        message_definition('geometry_msgs/msg/Twist').type_hash)
    assert meta['relative_file_paths'] == ['crashed_0.mcap']
    assert sorted(os.listdir(bag_dir)) == ['crashed_0.mcap', 'metadata.yaml']


@settings(max_examples=40, deadline=None)
@given(cut=st.integers(min_value=8, max_value=K * GROUPS * 200))
def test_every_complete_chunk_before_a_cut_is_kept(recording, cut):
    image, sizes, _ = recording
    cut = min(cut, len(image))
    with tempfile.TemporaryDirectory() as root:
        bag_dir = _crashed_bag(root, image[:cut])
        report = repair(bag_dir)
        flushed = sum(size <= cut for size in sizes)
        kept = report.message_count
        assert kept % K == 0 and flushed * K <= kept <= (flushed + 1) * K
        assert _indices(bag_dir) == list(range(kept))
        assert 0 <= report.bytes_dropped <= cut - 8
        assert report.bytes_dropped == 0 or cut not in sizes
        assert not report.was_complete


def test_a_complete_bag_is_rewritten_unchanged(recording, tmp_path):
    _, _, closed = recording
    bag_dir = tmp_path / 'closed'
    bag_dir.mkdir()
    (bag_dir / 'closed_0.mcap').write_bytes((closed / 'rec_0.mcap').read_bytes())
    report = repair(bag_dir)
    assert report.was_complete and report.bytes_dropped == 0
    assert report.message_counts == {'/cmd_vel': K * GROUPS + TAIL}
    assert _indices(bag_dir) == list(range(K * GROUPS + TAIL))
    before = yaml.safe_load((closed / 'metadata.yaml').read_text())
    after = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())
    for meta in (before, after):
        meta['rosbag2_bagfile_information'].pop('relative_file_paths')
        meta['rosbag2_bagfile_information']['files'][0].pop('path')
    assert after == before
    assert repair(bag_dir).message_counts == report.message_counts  # idempotent


def test_errors_are_one_clear_line(tmp_path, capsys):
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'junk_0.mcap').write_bytes(b'not an mcap file at all')
    (tmp_path / 'two').mkdir()
    for name in ('a.mcap', 'b.mcap'):
        (tmp_path / 'two' / name).write_bytes(b'')
    cases = {'missing': 'not a bag directory', 'empty': 'not a bag directory',
             'junk': 'is not an MCAP file', 'two': 'holds 2 .mcap files'}
    for name, words in cases.items():
        with pytest.raises(RepairError, match=words):
            repair(tmp_path / name)
        assert main([str(tmp_path / name)]) == 1
        out, err = capsys.readouterr()
        assert out == '' and err.count('\n') == 1 and words in err and err.startswith('error:')
    assert sorted(os.listdir(tmp_path / 'junk')) == ['junk_0.mcap']  # nothing left behind


def test_main_prints_what_it_kept(recording, tmp_path, capsys):
    image, sizes, _ = recording
    bag_dir = _crashed_bag(tmp_path, image[:sizes[-2] + 50])  # inside the last chunk
    assert main([bag_dir]) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert err == ''
    assert lines[0] == (f'repaired {bag_dir}: kept {K * (GROUPS - 1)} messages on 1 topics; '
                        'dropped 50 unreadable bytes at the end (the file ends before its '
                        'footer: the recorder did not close it)')
    assert lines[1:] == [f'  /cmd_vel: {K * (GROUPS - 1)}']
