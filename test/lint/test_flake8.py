"""Run flake8 with the ament configuration (max line 99, google imports, single quotes)."""

import os

import ament_flake8
from ament_flake8.main import main_with_errors
import pytest
from support.paths import excluded_dirs, ROOT as PACKAGE_ROOT

AMENT_CONFIG = os.path.join(os.path.dirname(ament_flake8.__file__), 'configuration',
                            'ament_flake8.ini')


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(monkeypatch, tmp_path):
    # ament_flake8 lints the current directory: run it from the package root whatever
    # directory pytest was started in.  One job: flake8's worker processes are forked, and
    # a fork of a process whose rclpy threads hold locks (an earlier ROS test) can hang.
    monkeypatch.chdir(PACKAGE_ROOT)
    config = tmp_path / 'flake8.ini'
    with open(AMENT_CONFIG) as f:
        config.write_text(f.read().rstrip('\n') + '\njobs = 1\n')
    argv = ['--config', str(config)]
    excludes = excluded_dirs()
    if excludes:
        argv += ['--exclude', *excludes]
    rc, errors = main_with_errors(argv=argv)
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
