"""What the lint tests lint: the package root, less the folders that hold no code of ours."""

from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
#: Not our code: the virtual environment, run outputs, colcon's build trees.
NOT_OURS = ('.venv', 'out', 'build', 'install', 'log')


def excluded_dirs(root: Path = PACKAGE_ROOT) -> list[str]:
    """List the directories to skip: NOT_OURS and any COLCON_IGNORE / AMENT_IGNORE tree."""
    return [str(d) for d in root.iterdir()
            if d.is_dir() and (d.name in NOT_OURS or (d / 'COLCON_IGNORE').exists() or
                               (d / 'AMENT_IGNORE').exists())]
