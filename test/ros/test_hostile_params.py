"""
Hostile parameter files and values: refused on one line, at once, by every reader.

Issue 16, finding 4.  Each file below kept a reader busy before: a 20 MB list or 1.2 million
unknown keys kept ``plant_node`` inside ``rclpy.init`` for over 120 s, 200,000 nested ``[``
took over 60 s and blamed ``dt``, an 843-byte "billion laughs" grew ``p3at sim`` to 3 GB, deep
nesting gave a 3,000-line RecursionError, a Latin-1 byte was refused "near line 0".  Every
entry point is run as a real process (the nodes parse with rcl, ``p3at`` with PyYAML), under a
timeout far below those figures; the numbers a reader must take the way rcl takes them
(``1e-3``, ``.5``, ``+1``) are checked against rcl itself.
"""

from __future__ import annotations

from pathlib import Path
import subprocess

from p3at_nmpc.app.params import route_overrides
from p3at_nmpc.app.params_file import LIMITS, load_parameters, parse_assignment, rcl_scalar
from p3at_nmpc.config import ConfigError
import pytest
from support.processes import run_module

HEAD = '/**:\n  ros__parameters:\n'
TIMEOUT = 30  # s: a hang detector (the readers took minutes); they answer in about 1 s


def _billion_laughs(mapping: bool) -> str:
    """Return 10 levels of 9 aliases of the level below: 9**9 leaves from under 1 kB."""
    text = HEAD + ('    a: &a {x: 1, y: 2}\n' if mapping else '    a: &a [1, 2]\n')
    for prev, name in zip('abcdefghi', 'bcdefghij'):
        items = (f'k{i}: *{prev}' for i in range(9)) if mapping else (f'*{prev}' for _ in range(9))
        text += f'    {name}: &{name} ' + ('{%s}' if mapping else '[%s]') % ', '.join(items) + '\n'
    return text


def _write(path: Path, kind: str) -> None:
    """Write the hostile file of ``kind`` to ``path`` (by chunks: some are tens of MB)."""
    with open(path, 'wb') as f:
        if kind == 'a 10-million element list':
            f.write(HEAD.encode() + b'    x: [' + b'1,' * 10_000_000 + b'1]\n')
        elif kind == '1.2 million unknown keys':
            f.write(HEAD.encode())
            for start in range(0, 1_200_000, 100_000):
                f.write(''.join(f'    k{i}: 1\n' for i in range(start, start + 100_000)).encode())
        elif kind == '200,000 nested [':
            f.write(HEAD.encode() + b'    dt: ' + b'[' * 200_000 + b'\n')
        elif kind == '40 nested lists':
            f.write((HEAD + '    dt: ' + '[' * 40 + ']' * 40 + '\n').encode())
        elif kind == 'aliased lists':
            f.write(_billion_laughs(False).encode())
        elif kind == 'aliased mappings':
            f.write(_billion_laughs(True).encode())
        elif kind == 'a Latin-1 byte':
            f.write((HEAD + '    dt: 0.1\n    frame: caf\xe9\n').encode('latin-1'))
        elif kind == '3000 keys':
            f.write((HEAD + ''.join(f'    k{i}: 1\n' for i in range(3000))).encode())
        elif kind == 'a list of 20,000':
            f.write((HEAD + '    x: [' + ', '.join(['1'] * 20_000) + ']\n').encode())
        elif kind == 'two documents':
            f.write((HEAD + '    dt: 0.1\n---\n' + HEAD + '    dt: 0.2\n').encode())


#: Each hostile file, and the words its one-line refusal must hold (the limit, where).
HOSTILE = {
    'a 10-million element list': [f'over the limit of {LIMITS.max_bytes} bytes'],
    '1.2 million unknown keys': [f'over the limit of {LIMITS.max_bytes} bytes'],
    '200,000 nested [': [':3:', f'nested deeper than {LIMITS.max_depth} levels'],
    '40 nested lists': [':3:', f'nested deeper than {LIMITS.max_depth} levels'],
    'aliased lists': [':4:', 'alias (*a)', 'rcl does not support aliases'],
    'aliased mappings': [':4:', 'alias (*a)', 'rcl does not support aliases'],
    'a Latin-1 byte': [':4:15:', 'not UTF-8', 'byte 0xe9 at offset 50'],
    '3000 keys': [f':{LIMITS.max_keys + 1}:', f'more than {LIMITS.max_keys} keys'],
    'a list of 20,000': [':3:', f'more than {LIMITS.max_list_length} elements'],
    'two documents': [':4:1:', 'a second YAML document'],
}


@pytest.fixture(scope='module')
def hostile(tmp_path_factory) -> dict[str, Path]:
    """Return every hostile file, written once."""
    directory = tmp_path_factory.mktemp('hostile')
    files = {}
    for number, kind in enumerate(HOSTILE):
        files[kind] = directory / f'hostile{number}.yaml'
        _write(files[kind], kind)
    return files


def _run(*command: str, cwd: Path) -> subprocess.CompletedProcess:
    return run_module(*command, cwd=cwd, timeout=TIMEOUT)


def _assert_one_line(result: subprocess.CompletedProcess, path: Path, words: list[str]) -> None:
    output = (result.stdout + result.stderr).strip()
    lines = [line for line in output.splitlines() if line.startswith('error: ')]
    assert result.returncode == 2, output[-3000:]
    assert 'Traceback' not in output, output[-3000:]
    assert len(lines) == 1 and str(path) in lines[0], output[-3000:]
    for word in words:
        assert word in lines[0], (word, lines[0])


@pytest.mark.slow
@pytest.mark.parametrize('kind', HOSTILE)
def test_a_node_refuses_a_hostile_file_before_rcl_reads_it(hostile, kind, tmp_path):
    """``plant_node --ros-args --params-file F`` exits 2 with one line (rcl is never run)."""
    result = _run('p3at_nmpc.ros.plant_node', '--ros-args', '--params-file',
                  str(hostile[kind]), cwd=tmp_path)
    _assert_one_line(result, hostile[kind], HOSTILE[kind])
    assert result.stdout.strip() == ''  # no node came up: nothing was logged


@pytest.mark.parametrize('kind', HOSTILE)
def test_p3at_sim_refuses_a_hostile_file_on_one_line(hostile, kind, tmp_path):
    """``p3at sim --params F`` (the PyYAML reader) exits 2 with the same one line."""
    result = _run('p3at_nmpc.app.cli', 'sim', '--params', str(hostile[kind]), '--duration',
                  '1', '--out', str(tmp_path / 'sim'), cwd=tmp_path)
    _assert_one_line(result, hostile[kind], HOSTILE[kind])
    assert not (tmp_path / 'sim').exists()


@pytest.mark.slow
@pytest.mark.parametrize('command', [
    ['launch', '--duration', '1', '--no-report'],
    ['compare', '--seeds', '1', '--workers', '1'],
])
@pytest.mark.parametrize('kind', ['aliased mappings', '200,000 nested ['])
def test_launch_and_compare_refuse_it_before_anything_starts(hostile, kind, command, tmp_path):
    """``p3at launch`` and ``p3at compare`` refuse it before a node or a run starts."""
    result = _run('p3at_nmpc.app.cli', *command, '--params', str(hostile[kind]), '--out',
                  str(tmp_path / 'out'), cwd=tmp_path)
    _assert_one_line(result, hostile[kind], HOSTILE[kind])
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('text, words', [
    ('x=[&a [1, 2], *a]', ['alias (*a)']),
    ('x=' + '[' * 40, [f'nested deeper than {LIMITS.max_depth} levels']),
    ('x=[' + ', '.join(['1'] * 20_000) + ']', [f'more than {LIMITS.max_list_length}']),
])
def test_a_hostile_set_value_is_refused_on_one_line(text, words):
    """A ``--set`` value goes through the same checks as a file (its aliases too)."""
    with pytest.raises(ConfigError) as info:
        route_overrides([text], ['p3at_plant'])
    message = str(info.value)
    assert '\n' not in message and "'x'" in message and 'line 1, column' in message, message
    for word in words:
        assert word in message, message


def test_unusable_output_directory_is_refused_on_one_line(tmp_path):
    """``p3at launch --out /proc/x`` printed a traceback; now one line, nothing started."""
    result = _run('p3at_nmpc.app.cli', 'launch', '--out', '/proc/p3at_x', '--duration', '1',
                  cwd=tmp_path)
    output = result.stdout + result.stderr
    assert result.returncode == 2 and 'Traceback' not in output, output
    assert output.strip().startswith('error: cannot write the output directory /proc/p3at_x')
    assert len(output.strip().splitlines()) == 1, output


def test_a_missing_parameter_file_is_refused_on_one_line(tmp_path):
    """A file that is not there is one line for ``p3at sim`` too (a traceback before)."""
    result = _run('p3at_nmpc.app.cli', 'sim', '--params', str(tmp_path / 'none.yaml'),
                  '--duration', '1', cwd=tmp_path)
    output = (result.stdout + result.stderr).strip()
    assert result.returncode == 2 and output.count('\n') == 0, output
    assert output == f'error: cannot read parameter file {tmp_path / "none.yaml"}: ' \
                     'No such file or directory'


@pytest.mark.parametrize('text, value', [
    ('1e-3', 0.001), ('1E5', 100000.0), ('.5', 0.5), ('+1', 1), ('-2', -2), ('010', 8),
    ('0x1f', 31), ('08', 8.0), ('1_000', '1_000'), ('1e400', '1e400'), ('y', True),
    ('off', False), ('~', '~'), ('.inf', float('inf')),
])
def test_set_reads_numbers_as_rcl_does(text, value):
    """``--set dt=1e-3`` was refused as "not a number" (PyYAML's YAML 1.1): now 0.001."""
    assert rcl_scalar(text) == value and type(rcl_scalar(text)) is type(value)
    assert parse_assignment(f'x={text}') == ('x', value)
    assert parse_assignment(f"x='{text}'") == ('x', text)  # quoted: a string, as in rcl
    if text == '1e-3':
        assert route_overrides(['dt=1e-3'], ['p3at_plant'])['p3at_plant'] == {'dt': 0.001}


@pytest.mark.ros
def test_a_file_reads_as_rcl_reads_it(tmp_path):
    """The values ``load_parameters`` reads are those rcl gives a node, type and all."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    scalars = ['1e-3', '1E5', '.5', '+1', '-0x10', '010', '08', '0.1', '1_000', '1e400',
               '1e-400', 'y', 'N', 'on', 'True', 'nan', '-.inf', 'inf', '~', 'null', 'abc',
               "'1e-3'", '"y"', '9223372036854775808', '0x', '+.5e+2']
    path = tmp_path / 'scalars.yaml'
    path.write_text('/**:\n  ros__parameters:\n' + ''.join(
        f'    s{i}: {text}\n' for i, text in enumerate(scalars)) + '    l: [1e-3, .5, 2.0]\n')
    ours = load_parameters([path], 'scalar_probe')
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(path)])
    try:
        node = Node('scalar_probe', context=context,
                    automatically_declare_parameters_from_overrides=True)
        theirs = {name: p.value for name, p in node.get_parameters_by_prefix('').items()
                  if name not in ('use_sim_time', 'start_type_description_service')}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    theirs['l'] = list(theirs['l'])
    assert set(ours) == set(theirs)
    for name, value in theirs.items():
        mine = ours[name]
        assert type(mine) is type(value), (name, mine, value)
        assert mine == value or (mine != mine and value != value), (name, mine, value)
