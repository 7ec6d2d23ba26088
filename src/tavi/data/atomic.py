"""Atomic writes: build a file or a directory under a temporary name next to its destination, then rename.

A conversion that fails part-way (bad input, full disk, Ctrl-C) leaves neither a partial output nor its temporary.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


@contextmanager
def atomic_file(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path in ``path``'s directory; on success rename it to ``path``, on error delete it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def check_dir_target(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Refuse an existing non-empty output directory unless ``overwrite``; a file in the way is an error."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise ValueError(f"{path}: output exists and is not a directory")
        if any(path.iterdir()) and not overwrite:
            raise ValueError(f"{path}: output directory exists and is not empty (use --overwrite to replace it)")
    return path


@contextmanager
def atomic_dir(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary directory beside ``path``; on success it replaces ``path``, on error it is removed.

    An existing non-empty ``path`` is refused unless ``overwrite``; it is then swapped out and deleted only after the
    new directory is in place.
    """
    path = check_dir_target(path, overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        yield tmp
        old = None
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            os.rmdir(old)
            os.replace(path, old)
        os.replace(tmp, path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
