"""The command line's output and input folders: checked before any work (one-line :class:`CliError`).

``writable_dir`` creates a folder and proves a file can be written in it;
``usable_dir`` checks that a folder is one or can become one, creating
nothing; ``writable_file`` is a file path whose folder is writable.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from .errors import CliError

__all__ = ["usable_dir", "writable_dir", "writable_file"]


def writable_dir(path: Path, option: str) -> Path:
    """Create ``path`` (and parents) and make sure a file can be written in it."""
    if path.exists() and not path.is_dir():
        raise CliError(f"{option} {path}: exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except FileExistsError:
        raise CliError(f"{option} {path}: a part of the path is a file") from None
    except NotADirectoryError:
        raise CliError(f"{option} {path}: a part of the path is a file, not a directory") from None
    except OSError as e:
        raise CliError(f"{option} {path}: cannot write there ({e.strerror or e})") from None
    return path


def usable_dir(path: Path, option: str) -> None:
    """``path`` is a directory or can become one: no part of it is a file (nothing is created)."""
    if path.exists() and not path.is_dir():
        raise CliError(f"{option} {path}: exists and is not a directory")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise CliError(f"{option} {path}: a part of the path is a file, not a directory")
            break


def writable_file(path: Path, option: str) -> Path:
    """``path`` names a file (not a folder) in a folder that :func:`writable_dir` accepts (created)."""
    if path.is_dir():
        raise CliError(f"{option} {path}: is a directory (give a file name)")
    writable_dir(path.parent, option)
    return path
