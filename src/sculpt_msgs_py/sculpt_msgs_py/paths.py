"""Where the project's shipped files live, for every package (no rclpy needed).

The sources are one copy each at the repository root: ``config/`` (installed to
share/sculpt_msgs_py/config), ``models/`` (share/sculpt_policy/models) and ``launch/``
(share/sculpt_bringup/launch). Code running from the source tree (the venv's editable installs,
or an install/ inside the checkout) reads the repository root as every package's share
directory; an install elsewhere (colcon build, a ROS install) is found through the ament index
($AMENT_PREFIX_PATH). ``<share>/config/cell.yaml`` means the same file in both layouts.
"""
from __future__ import annotations

import os
from pathlib import Path

CONFIG_PACKAGE = "sculpt_msgs_py"
MODELS_PACKAGE = "sculpt_policy"
LAUNCH_PACKAGE = "sculpt_bringup"


class PackageNotFound(LookupError):
    pass


def repository_root() -> Path | None:
    """The source tree this module runs from (editable installs), or None when installed."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "config" / "cell.yaml").is_file() and (parent / "src").is_dir():
            return parent
    return None


def _ament_share(package: str) -> Path | None:
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        return Path(get_package_share_directory(package, print_warning=False))
    except (PackageNotFoundError, OSError):       # OSError: $AMENT_PREFIX_PATH unset
        return None


def package_share(package: str) -> Path:
    """What ``$(find-pkg-share package)`` means: for a package of this repository while the
    code runs from its source tree (the venv), the repository root, so that a sourced older
    install/ is never read instead of the sources; else share/<package> of the install that
    has it (the ament index)."""
    repo = repository_root()
    if repo is not None and (repo / "src" / package / "package.xml").is_file():
        return repo
    installed = _ament_share(package)
    if installed is not None:
        return installed
    raise PackageNotFound(
        f"package {package!r} not found: not in the ament index (AMENT_PREFIX_PATH="
        f"{os.environ.get('AMENT_PREFIX_PATH', '')!r}) and not a package of this repository")


def config_dir() -> Path:
    """$SCULPT_CONFIG_DIR, else the installed share/sculpt_msgs_py/config, else the
    repository's config/."""
    env = os.environ.get("SCULPT_CONFIG_DIR")
    if env:
        return Path(env)
    return package_share(CONFIG_PACKAGE) / "config"


def config_path(name: str | os.PathLike) -> Path:
    """An absolute path as given; a relative one from the cwd if it exists, else from config/."""
    path = Path(name).expanduser()
    if path.is_absolute() or path.exists():
        return path
    return config_dir() / path


def model_path(spec: str | os.PathLike) -> Path:
    """A checkpoint (or data) directory: absolute or existing from the cwd as given, else from
    sculpt_policy's share directory (``models/compact``: share/sculpt_policy/models/compact,
    the repository's models/compact)."""
    path = Path(spec).expanduser()
    if path.is_absolute() or path.exists():
        return path
    return package_share(MODELS_PACKAGE) / path


def launch_path(name: str | os.PathLike) -> Path:
    """A launch file: a path as given if it exists, else share/sculpt_bringup/launch/<name>
    (``sim_cell`` and ``sim_cell.launch.xml`` name the same file)."""
    path = Path(name).expanduser()
    if path.is_absolute() or path.exists():
        return path
    if not path.name.endswith(".xml"):
        path = path.with_name(path.name + ".launch.xml")
    return package_share(LAUNCH_PACKAGE) / "launch" / path
