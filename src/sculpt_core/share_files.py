"""Build helper of the setup.py files (not installed): data_files that install one of the
repository's folders (config/, models/, launch/: one copy each, which the venv reads in place)
into share/<package>/<folder>/, subfolders kept (sculpt_core.paths finds them there)."""
import os
from pathlib import Path


def repository_files(package: str, setup_dir: Path, directory: str,
                     patterns=("**/*",)) -> list:
    root = Path(setup_dir).parent.parent / directory
    if not root.is_dir():
        raise SystemExit(f"{root} not found: build from a checkout of the repository")
    groups: dict = {}
    for pattern in patterns:
        for path in sorted(root.glob(pattern)):
            if path.is_file() and not any(part.startswith((".", "__pycache__"))
                                          for part in path.relative_to(root).parts):
                target = Path("share", package, directory, path.parent.relative_to(root))
                groups.setdefault(str(target), []).append(os.path.relpath(path, setup_dir))
    return sorted(groups.items())
