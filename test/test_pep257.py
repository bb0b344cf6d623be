"""Check docstrings against the ament convention of PEP 257 (pydocstyle)."""

from pathlib import Path

from ament_pep257.main import main
import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1]


def colcon_output_dirs(root: Path) -> list[str]:
    """List the directories a colcon build in the package root leaves (copies of code)."""
    return [str(d) for d in root.iterdir()
            if d.is_dir() and ((d / 'COLCON_IGNORE').exists() or (d / 'AMENT_IGNORE').exists())]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257(monkeypatch):
    # The paths are relative: run from the package root whatever pytest's directory.
    monkeypatch.chdir(PACKAGE_ROOT)
    argv = ['.', 'test']
    excludes = colcon_output_dirs(PACKAGE_ROOT)
    if excludes:
        argv += ['--exclude', *excludes]
    rc = main(argv=argv)
    assert rc == 0, 'Found code style errors / warnings (listed in the captured output above)'
