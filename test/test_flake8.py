"""Run flake8 with the ament configuration (max line 99, google imports, single quotes)."""

from pathlib import Path

from ament_flake8.main import main_with_errors
import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1]


def colcon_output_dirs(root: Path) -> list[str]:
    """List the directories a colcon build in the package root leaves (copies of code)."""
    return [str(d) for d in root.iterdir()
            if d.is_dir() and ((d / 'COLCON_IGNORE').exists() or (d / 'AMENT_IGNORE').exists())]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(monkeypatch):
    # ament_flake8 lints the current directory: run it from the package root whatever
    # directory pytest was started in.
    monkeypatch.chdir(PACKAGE_ROOT)
    argv = []
    excludes = colcon_output_dirs(PACKAGE_ROOT)
    if excludes:
        argv += ['--exclude', *excludes]
    rc, errors = main_with_errors(argv=argv)
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
