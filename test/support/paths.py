"""Where the tests find the package: its root, its parameter file, what the linters skip."""

from pathlib import Path

#: The repository (the ament package's root).
ROOT = Path(__file__).resolve().parents[2]
#: The system's parameter file.
CONFIG = ROOT / 'config' / 'p3at.yaml'
#: Not our code: the virtual environment, run outputs, colcon's build trees.
NOT_OURS = ('.venv', 'out', 'build', 'install', 'log')


def excluded_dirs(root: Path = ROOT) -> list[str]:
    """List the directories to skip: NOT_OURS and any COLCON_IGNORE / AMENT_IGNORE tree."""
    return [str(d) for d in root.iterdir()
            if d.is_dir() and (d.name in NOT_OURS or (d / 'COLCON_IGNORE').exists() or
                               (d / 'AMENT_IGNORE').exists())]
