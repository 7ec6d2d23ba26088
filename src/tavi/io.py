"""Output paths: checks made before any work starts, and atomic writes.

Every command checks its output targets first (:func:`check_output_file`, :func:`check_output_dir`), so that a
wrong ``--out`` fails in a second with a one-line error instead of after the work. Outputs are then built under a
temporary name next to their destination and renamed (:func:`atomic_file`, :func:`atomic_dir`): a command that
fails part-way (bad input, full disk, Ctrl-C, kill) leaves neither a partial output nor, but for a kill, its
temporary; temporaries are dot-files named ``.<name>.*.tmp``, which no reader takes for an output.

:class:`InputError` is bad input (the command line exits 2); any other exception is a failure of the work (exit 1).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


class InputError(ValueError):
    """Bad input from the user: a file, field or setting that is not what was expected (exit code 2)."""


def is_temporary(path: str | os.PathLike) -> bool:
    """Whether ``path`` is one of this module's temporaries (``.NAME.*.tmp`` / ``.NAME.*.old``), which a kill -9
    can leave behind: readers, directory scans and output checks skip them."""
    name = Path(path).name
    return name.startswith(".") and (name.endswith((".tmp", ".old")) or ".tmp." in name)


def _probe_writable(directory: Path, path: Path) -> None:
    """Create and delete a temporary in ``directory``: the one test of writability that also holds for root, for
    read-only mounts and for pseudo file systems (``os.access`` says yes to all three)."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".tavi-write-check.", suffix=".tmp", dir=directory)
    except OSError as e:
        raise InputError(f"{path}: cannot be written, {directory} is not writable ({e.strerror})") from None
    os.close(fd)
    os.unlink(tmp)


def _check_creatable(path: Path) -> None:
    """``path`` (absent) can be created: its nearest existing ancestor is a writable directory."""
    parent = path.parent
    while not parent.exists():
        if parent == parent.parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise InputError(f"{path}: cannot be created, {parent} is a file, not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{path}: cannot be created, {parent} is not writable")
    _probe_writable(parent, path)


def check_not_input(out: str | os.PathLike, inputs, what: str = "output") -> None:
    """Refuse an output that is one of ``inputs``, lies inside an input directory, or (a directory output that
    would be replaced) contains an input: writing it would destroy what it is made from."""
    out = Path(os.path.abspath(out))
    for item in inputs:
        src = Path(os.path.abspath(item))
        same = out == src or (out.exists() and src.exists() and os.path.samefile(out, src))
        if same:
            raise InputError(f"{out}: {what} is the input {item}; choose another --out")
        if src.is_dir() and out.is_relative_to(src):
            raise InputError(f"{out}: {what} lies inside the input directory {item}; choose another --out")
        if src.is_relative_to(out):
            raise InputError(f"{out}: {what} contains the input {item}; choose another --out")


def _check_replaceable(path: Path) -> None:
    """A directory that ``--overwrite`` would delete: never the working directory, home, or one of their
    ancestors."""
    real = path.resolve()
    for keep, what in ((Path.cwd().resolve(), "the working directory"), (Path.home().resolve(), "the home directory")):
        if real == keep or keep.is_relative_to(real):
            raise InputError(f"{path}: refusing to replace {what if real == keep else 'a parent of ' + what} "
                             f"with an output; choose a new --out")


def check_output_file(path: str | os.PathLike, overwrite: bool = False, flag: str = "--overwrite") -> Path:
    """Check before the work that ``path`` can be written as a file: not a directory, under a writable directory,
    and, unless ``overwrite``, not an existing file (the error names ``flag``, the option that allows it)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: output is a directory, expected a file path")
    if path.exists():
        if not overwrite:
            raise InputError(f"{path}: output file exists (use {flag} to replace it)")
        if not os.access(path, os.W_OK) or not os.access(path.parent, os.W_OK | os.X_OK):
            raise InputError(f"{path}: output file is not writable")
        _probe_writable(path.parent, path)
        return path
    _check_creatable(path)
    return path


def check_output_dir(path: str | os.PathLike, overwrite: bool = False, existing_ok: bool = False,
                     flag: str = "--overwrite") -> Path:
    """Check before the work that ``path`` can be (or be filled as) an output directory: not a file, under a
    writable directory; an existing non-empty directory only with ``overwrite`` or ``existing_ok`` (a command that
    adds to a directory, e.g. a resumed run). Temporaries left by a killed run (:func:`is_temporary`) do not
    count."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise InputError(f"{path}: output exists and is not a directory")
        if not os.access(path, os.W_OK | os.X_OK):
            raise InputError(f"{path}: output directory is not writable")
        _probe_writable(path, path)
        non_empty = any(not is_temporary(p) for p in path.iterdir())
        if non_empty and not (overwrite or existing_ok):
            raise InputError(f"{path}: output directory exists and is not empty (use {flag} to replace it)")
        if non_empty and overwrite and not existing_ok:
            _check_replaceable(path)
        return path
    _check_creatable(path)
    return path


@contextmanager
def atomic_file(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path in ``path``'s directory; on success rename it to ``path``, on error delete it.

    ``suffix`` is the extension writers that go by the name need (``".png"``): the temporary is then
    ``.NAME.XXXX.tmp.png``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = suffix if suffix == ".tmp" else f".tmp{suffix}"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_dir(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary directory beside ``path``; on success it replaces ``path``, on error it is removed.

    An existing non-empty ``path`` is refused unless ``overwrite``; it is then swapped out and deleted only after the
    new directory is in place.
    """
    path = check_output_dir(path, overwrite)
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
