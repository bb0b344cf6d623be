"""Run flake8 with the ament configuration (max line 99, google imports, single quotes)."""

from ament_flake8.main import main_with_errors
from lint_paths import excluded_dirs, PACKAGE_ROOT
import pytest


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(monkeypatch):
    # ament_flake8 lints the current directory: run it from the package root whatever
    # directory pytest was started in.
    monkeypatch.chdir(PACKAGE_ROOT)
    argv = []
    excludes = excluded_dirs()
    if excludes:
        argv += ['--exclude', *excludes]
    rc, errors = main_with_errors(argv=argv)
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
