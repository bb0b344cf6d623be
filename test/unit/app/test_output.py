"""The output directory of a command (app/output.py)."""

from p3at_nmpc.app.output import output_dir
from p3at_nmpc.config import ConfigError
import pytest


def test_a_missing_directory_is_made(tmp_path):
    out = output_dir(tmp_path / 'a' / 'b')
    assert out.is_dir() and list(out.iterdir()) == []


@pytest.mark.parametrize('where', ['/proc/p3at_out', 'file/below'])
def test_a_directory_that_cannot_be_written_is_one_line(tmp_path, where):
    (tmp_path / 'file').write_text('x')
    target = where if where.startswith('/') else tmp_path / where
    with pytest.raises(ConfigError, match='cannot write the output directory') as err:
        output_dir(target)
    assert '\n' not in str(err.value)
