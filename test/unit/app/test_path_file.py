"""Path files (YAML and CSV) and command-line points: poses, headings, one-line refusals."""

import math

import numpy as np
from p3at_nmpc.app.params_file import LIMITS
from p3at_nmpc.app.path_file import parse_points, read_path_file, with_headings
from p3at_nmpc.config import ConfigError
import pytest

# An L: east 1 m, then north 1 m; the headings point along each leg, the last along the last.
_L = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, math.pi / 2], [1.0, 1.0, math.pi / 2]])


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text) if isinstance(text, str) else path.write_bytes(text)
    return path


@pytest.mark.parametrize('name, text, frame', [
    ('list.yaml', '- [0, 0]\n- [1, 0]\n- [1, 1]\n', 'odom'),
    ('flow.yaml', '[[0, 0], [1.0, 0], [1, 1.0]]\n', 'odom'),
    ('poses.yaml', 'frame_id: map\nposes:\n  - [0, 0]\n  - [1, 0]\n  - [1, 1]\n', 'map'),
    ('columns.yaml', 'x: [0, 1, 1]\ny: [0, 0, 1]\n', 'odom'),
    ('route.csv', '# an L\nx, y\n0, 0\n\n1, 0\n# north\n1, 1\n', 'odom'),
    ('bare.csv', '0,0\n1,0\n1,1\n', 'odom'),
    ('excel.csv', '\ufeff0,0\n1,0\n1,1\n'.encode('utf-8'), 'odom'),  # BOM, no header
    ('path.YAML', 'poses: [[0, 0], [1, 0], [1, 1]]\n', 'odom'),
])
def test_every_format_gives_the_poses_headed_along_the_route(tmp_path, name, text, frame):
    poses, got_frame = read_path_file(_write(tmp_path, name, text))
    np.testing.assert_allclose(poses, _L, atol=1e-12)
    assert got_frame == frame


@pytest.mark.parametrize('name, text', [
    ('yaw.yaml', 'poses: [[0, 0, 0.5], [1, 0, -1], [1, 1, 3]]\n'),
    ('yaw_columns.yaml', 'x: [0, 1, 1]\ny: [0, 0, 1]\nyaw: [0.5, -1, 3]\n'),
    ('yaw.csv', 'x,y,yaw\n0,0,0.5\n1,0,-1\n1,1,3\n'),
])
def test_given_headings_are_kept(tmp_path, name, text):
    poses, _ = read_path_file(_write(tmp_path, name, text))
    np.testing.assert_allclose(poses[:, 2], [0.5, -1.0, 3.0])
    np.testing.assert_allclose(poses[:, :2], _L[:, :2])


def test_headings_along_the_route():
    np.testing.assert_allclose(with_headings(np.array([[0, 0], [-1, 0], [-1, -1], [0, -2]])),
                               [[0, 0, math.pi], [-1, 0, -math.pi / 2],
                                [-1, -1, -math.pi / 4], [0, -2, -math.pi / 4]])
    np.testing.assert_allclose(with_headings(np.array([[2.0, 3.0]])), [[2, 3, 0]])
    assert with_headings(np.zeros((0, 2))).shape == (0, 3)


def test_points_of_the_command_line():
    np.testing.assert_allclose(parse_points(['0,0', '1, 0', '1,1']), _L, atol=1e-12)
    np.testing.assert_allclose(parse_points(['0,0,1', '-2.5,1e1,-0.5']),
                               [[0, 0, 1], [-2.5, 10, -0.5]])
    assert parse_points([]).shape == (0, 3)


@pytest.mark.parametrize('texts, words', [
    (['0,0', '1;1'], "'1;1' is not x,y or x,y,yaw"),
    (['0,0', 'a,b'], "'a,b' is not x,y or x,y,yaw"),
    (['0,0', '1,1,'], "'1,1,' is not"),
    (['0,0', '1'], 'every pose must be [x, y] or [x, y, yaw], all alike'),
    (['0,0', '1,1,0'], 'all alike'),
    (['0,0,0,0'], 'all alike'),
])
def test_bad_points_are_one_line(texts, words):
    with pytest.raises(ConfigError) as err:
        parse_points(texts)
    assert words in str(err.value) and '\n' not in str(err.value)


_BIG = 1 << 21


@pytest.mark.parametrize('name, text, words', [
    ('strings.yaml', '- ["0", "0"]\n- [1, 1]\n', 'not a number'),
    ('words.yaml', '- [a, 0]\n- [1, 1]\n', "not a number: ['a', 0]"),
    ('bools.yaml', '- [true, 0]\n- [1, 1]\n', 'not a number'),
    ('nested.yaml', '- [[0], 0]\n- [1, 1]\n', 'not a number'),
    ('mixed.yaml', '- [0, 0]\n- [1, 1, 0]\n', 'all alike'),
    ('scalar.yaml', '- 0\n- 1\n', 'all alike'),
    ('columns.yaml', 'x: [0, 1]\ny: [0]\n', 'x, y (and yaw) must be lists of one length'),
    ('other.yaml', 'points: [[0, 0], [1, 1]]\n',
     'expected a list of poses, poses:, or x: and y:'),
    ('frame.yaml', 'frame_id: 3\nposes: [[0, 0], [1, 1]]\n', 'frame_id must be a string'),
    ('empty.yaml', '', 'expected a list of poses'),
    ('broken.yaml', 'poses: [[0, 0]\n', 'not YAML'),
    ('latin1.yaml', b'- [0, 0]\n- [1, \xe9]\n', 'not UTF-8: byte 0xe9 at offset 15'),
    ('long.yaml', '[' + ', '.join(['[0, 0]'] * (LIMITS.max_list_length + 1)) + ']\n',
     'list of more than'),
    ('huge.yaml', '#' * _BIG + '\n', 'over the limit of 1048576 bytes'),
    ('words.csv', 'x,y\n0,0\n1,one\n', "words.csv:3: '1,one' is not x,y[,yaw]"),
    ('mixed.csv', '0,0\n1,1,0\n', 'all alike'),
    ('wide.csv', '0,0,0,0\n1,1,1,1\n', 'all alike'),
    ('nul.csv', b'0,0\n1,1\x00\n', 'is not x,y[,yaw]'),
    ('long.csv', '0,0\n' * (LIMITS.max_list_length + 1), 'more than 10000 poses'),
    ('huge.csv', '0,0\n' * (_BIG // 4), 'over the limit of 1048576 bytes'),
])
def test_a_bad_file_is_one_line_naming_it(tmp_path, name, text, words):
    path = _write(tmp_path, name, text)
    with pytest.raises(ConfigError) as err:
        read_path_file(path)
    message = str(err.value)
    assert words in message and '\n' not in message, message
    assert str(path) in message


def test_a_missing_file_or_a_directory_cannot_be_read(tmp_path):
    for path, why in ((tmp_path / 'none.yaml', 'No such file or directory'),
                      (tmp_path / 'none.csv', 'No such file or directory'),
                      (tmp_path, 'Is a directory')):
        with pytest.raises(ConfigError) as err:
            read_path_file(path)
        assert str(err.value) == f'cannot read path file {path}: {why}'


def test_an_empty_list_is_an_empty_path(tmp_path):
    for name, text in (('none.yaml', 'poses: []\n'), ('none.csv', 'x,y\n# nothing\n')):
        poses, frame = read_path_file(_write(tmp_path, name, text))
        assert poses.shape == (0, 3) and frame == 'odom'
