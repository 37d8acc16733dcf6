"""A file's version (modification time and size), to notice when another program rewrites it
(sculpt-calibrate writing the extrinsics while the cell runs). A missing file has version None,
so its appearance is a change too."""
from __future__ import annotations

import os


def file_version(path) -> tuple | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size)


class FileWatch:
    def __init__(self, path):
        self.path = str(path)
        self.version = file_version(self.path)

    def current(self) -> tuple | None:
        return file_version(self.path)

    def changed(self) -> bool:
        return self.current() != self.version

    def mark(self, version=...) -> None:
        """The current version (or a given one) is the one in use."""
        self.version = self.current() if version is ... else version
