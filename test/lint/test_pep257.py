"""Check docstrings against the ament convention of PEP 257 (pydocstyle)."""

from ament_pep257.main import main
import pytest
from support.paths import excluded_dirs, ROOT as PACKAGE_ROOT


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257(monkeypatch):
    # The paths are relative: run from the package root whatever pytest's directory.
    monkeypatch.chdir(PACKAGE_ROOT)
    argv = ['.', 'test']
    excludes = excluded_dirs()
    if excludes:
        argv += ['--exclude', *excludes]
    rc = main(argv=argv)
    assert rc == 0, 'Found code style errors / warnings (listed in the captured output above)'
