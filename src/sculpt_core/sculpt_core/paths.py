"""Where the project's shipped files live, for every package (no ROS needed).

The sources are one copy each at the repository root: ``config/`` (installed to
share/sculpt_bringup/config), ``models/`` (share/sculpt_policy/models) and ``launch/`` (each
file to share/ of the package it belongs to: real_cell to sculpt_bringup, the simulated cells
to sculpt_sim). Code running from the source tree (the venv's editable installs, or an
install/ inside the checkout) reads the repository root as every package's share directory;
an install elsewhere (colcon build, a ROS install) is found through the ament index: the
marker ``share/ament_index/resource_index/packages/<package>`` under a prefix of
$AMENT_PREFIX_PATH, read here directly so that the core needs no ROS package.
"""
from __future__ import annotations

import os
from pathlib import Path

CONFIG_PACKAGE = "sculpt_bringup"
MODELS_PACKAGE = "sculpt_policy"
LAUNCH_PACKAGES = ("sculpt_bringup", "sculpt_sim")


class PackageNotFound(LookupError):
    pass


def repository_root() -> Path | None:
    """The source tree this module runs from (editable installs), or None when installed."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "config" / "cell.yaml").is_file() and (parent / "src").is_dir():
            return parent
    return None


def ament_prefix(package: str) -> Path | None:
    """The install prefix of $AMENT_PREFIX_PATH whose ament index lists the package."""
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        marker = Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / package
        if marker.is_file():
            return Path(prefix)
    return None


def package_share(package: str) -> Path:
    """What ``$(find-pkg-share package)`` means: for a package of this repository while the
    code runs from its source tree (the venv), the repository root, so that a sourced older
    install/ is never read instead of the sources; else share/<package> of the install that
    has it (the ament index)."""
    repo = repository_root()
    if repo is not None and (repo / "src" / package / "package.xml").is_file():
        return repo
    prefix = ament_prefix(package)
    if prefix is not None:
        return prefix / "share" / package
    raise PackageNotFound(
        f"package {package!r} not found: not in the ament index (AMENT_PREFIX_PATH="
        f"{os.environ.get('AMENT_PREFIX_PATH', '')!r}) and not a package of this repository")


def config_dir() -> Path:
    """$SCULPT_CONFIG_DIR, else the installed share/sculpt_bringup/config, else the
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
    """A launch file: a path as given if it exists, else launch/<name> of the first of
    LAUNCH_PACKAGES that has it (``sim_cell`` and ``sim_cell.launch.xml`` name the same
    file)."""
    path = Path(name).expanduser()
    if path.is_absolute() or path.exists():
        return path
    if not path.name.endswith(".xml"):
        path = path.with_name(path.name + ".launch.xml")
    tried = []
    for package in LAUNCH_PACKAGES:
        try:
            candidate = package_share(package) / "launch" / path
        except PackageNotFound:
            continue
        if candidate.is_file():
            return candidate
        tried.append(str(candidate))
    raise PackageNotFound(f"no launch file {path} in {', '.join(LAUNCH_PACKAGES)} "
                          f"(looked at {', '.join(tried) or 'no installed package'})")
