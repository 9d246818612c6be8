"""Where hopper_learning's packaged YAML defaults live: the ament share of the installed package,
else the source tree (running from a checkout without a build)."""

from __future__ import annotations

from pathlib import Path

SOURCE_CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"


def package_config_path(name: str) -> Path:
    """``config/<name>`` of hopper_learning; raises FileNotFoundError naming both places looked in."""
    places = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            places.append(Path(get_package_share_directory("hopper_learning")) / "config" / name)
        except PackageNotFoundError:
            pass
    except ImportError:  # no ament index at all: only the source tree
        pass
    places.append(SOURCE_CONFIG_DIR / name)
    for path in places:
        if path.is_file():
            return path
    raise FileNotFoundError(f"hopper_learning config {name} not found in {', '.join(map(str, places))}")
