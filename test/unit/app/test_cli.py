"""
The ``p3at`` command: its subcommands, their dispatch, and what each one imports.

Every subcommand is a module with ``add_arguments(parser)`` and ``run(args)`` imported only
when it is chosen, so that ``p3at report`` does not load CasADi and ``p3at sim`` does not
load rclpy (the module text); one subprocess checks that on a fresh interpreter.
"""

import ast
import importlib.util
import json
import re
import subprocess
import sys

from p3at_nmpc.app import cli
import pytest
from support.paths import ROOT


def test_the_subcommands_are_the_readme_s():
    readme = (ROOT / 'README.md').read_text()
    block = readme[readme.index('## The `p3at` command'):]
    block = block[block.index('```bash'):block.index('```', block.index('```bash') + 3)]
    documented = re.findall(r'^p3at ([a-z-]+)', block, re.MULTILINE)
    assert documented == list(cli.SUBCOMMANDS)


@pytest.mark.parametrize('name', cli.SUBCOMMANDS)
def test_each_subcommand_module_has_add_arguments_and_run(name):
    module, text = cli.SUBCOMMANDS[name]
    spec = importlib.util.find_spec(module)  # found, not imported (launch imports rclpy)
    with open(spec.origin) as f:
        tree = ast.parse(f.read())
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert {'add_arguments', 'run'} <= functions, module
    assert text and '\n' not in text


def test_a_missing_or_unknown_command_is_a_usage_error(capsys):
    for argv in ([], ['fly'], ['--nonsense']):
        with pytest.raises(SystemExit) as exit_info:
            cli.main(argv)
        assert exit_info.value.code == 2, argv
    assert 'usage: p3at' in capsys.readouterr().err


def test_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(['--help'])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for name, (_, text) in cli.SUBCOMMANDS.items():
        assert name in out and text.split()[0] in out


def test_the_chosen_subcommand_runs_and_its_status_is_returned(tmp_path, capsys):
    assert cli.main(['bag-repair', str(tmp_path / 'missing')]) == 1
    assert capsys.readouterr().err.startswith('error: not a bag directory')
    with pytest.raises(SystemExit):  # options of another subcommand are not known
        cli.main(['bag-repair', '--seeds', '3', str(tmp_path)])


_PROBE = r"""
import json, sys
from p3at_nmpc.app import cli
loaded = {}
status = cli.main(['report', '/nonexistent/bag'])
loaded['report'] = [status, 'casadi' in sys.modules, 'rclpy' in sys.modules]
status = cli.main(['sim', '--set', 'no_such_parameter=1'])
loaded['sim'] = [status, 'casadi' in sys.modules, 'rclpy' in sys.modules]
print(json.dumps(loaded))
"""


@pytest.fixture(scope='module')
def loaded():
    """Run report, then sim (each refusing its input) in a fresh interpreter."""
    probe = subprocess.run([sys.executable, '-c', _PROBE], capture_output=True, text=True,
                           timeout=120, cwd=ROOT)
    assert probe.returncode == 0, probe.stderr
    return json.loads(probe.stdout.splitlines()[-1])


def test_sim_does_not_load_rclpy(loaded):
    status, _, rclpy = loaded['sim']
    assert status == 2 and not rclpy


def test_report_does_not_load_rclpy(loaded):
    status, _, rclpy = loaded['report']
    assert status == 2 and not rclpy
