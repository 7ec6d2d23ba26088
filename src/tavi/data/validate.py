"""``tavi data validate``: check any data path and list every problem found.

Recognised inputs: a ``tavi-demo`` file (format, version, required streams, shapes, dtypes, NaN/inf, timestamps
strictly increasing, tactile units, actions, and that the streams overlap in time so preprocessing can run), a
directory of them, a ``tavi-aligned`` file, a Holo-Dex recording (a demonstration folder or a folder of them; the
videos are decoded to count frames) and a LeRobot export (read back in full).
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from .demo import FORMAT_NAME, DemoFile, DemoFormatError, demo_problems, natural_key
from .preprocess import ALIGNED_FORMAT, PreprocessConfig, _FileSource, _grid, load_aligned


def _file_format(path: Path) -> tuple[str | None, str | None]:
    """(format attribute, problem) of an HDF5 file."""
    try:
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format")
            return (str(fmt) if fmt is not None else None), None
    except OSError as e:
        return None, f"{path}: not a readable HDF5 file, truncated or corrupt ({e})"


def demo_file_problems(path: Path) -> list[str]:
    """Format problems, then (if none) whether the preprocessing can build its time grid."""
    found = demo_problems(path)
    if found:
        return found
    try:
        with DemoFile(path) as f:
            _grid(_FileSource(f), PreprocessConfig())
    except DemoFormatError as e:
        return e.problems
    return []


def aligned_problems(path: Path) -> list[str]:
    try:
        demos = load_aligned(path)
    except DemoFormatError as e:
        return e.problems
    out = []
    if not demos:
        out.append(f"{path}: holds no demonstrations")
    for d in demos:
        where = f"{path}: demos/{d.name}"
        k = len(d.timestamps)
        if k == 0:
            out.append(f"{where} is empty (no steps)")
            continue
        for key in ("grid_index", "hand_joints", "arm_pose", "fingertips", "tactile", "image", "action"):
            v = getattr(d, key)
            if len(v) != k:
                out.append(f"{where}/{key} has {len(v)} rows, expected {k} like timestamps")
            elif v.dtype.kind == "f" and not np.all(np.isfinite(v)):
                out.append(f"{where}/{key} contains NaN or infinite values")
        if k > 1 and not np.all(np.diff(d.timestamps) > 0):
            out.append(f"{where}/timestamps must be strictly increasing")
    return out


def validate_path(path: str | os.PathLike, camera: int | None = None) -> tuple[str, list[str]]:
    """Detect what ``path`` is and check it; returns (kind, problems)."""
    from .holodex import holodex_problems, is_holodex
    from .lerobot import is_lerobot, lerobot_problems

    path = Path(path)
    if not path.exists():
        return "missing", [f"{path}: no such file or directory"]
    if path.is_dir():
        if is_lerobot(path):
            return "lerobot", lerobot_problems(path)
        if is_holodex(path):
            return "holodex", holodex_problems(path, camera)
        files = sorted((p for p in path.glob("*.h5") if not p.name.startswith(".")),
                       key=lambda p: natural_key(p.name))
        if not files:
            return "unknown", [f"{path}: no demonstrations here (no *.h5 files, no Holo-Dex folders, "
                               f"no LeRobot meta/info.json)"]
        out: list[str] = []
        for p in files:
            out += _validate_file(p)
        return "demo directory", out
    fmt, problem = _file_format(path)
    kind = {FORMAT_NAME: "demo", ALIGNED_FORMAT: "aligned"}.get(fmt or "", "unknown")
    return kind, _validate_file(path) if problem is None else [problem]


def _validate_file(path: Path) -> list[str]:
    fmt, problem = _file_format(path)
    if problem:
        return [problem]
    if fmt == ALIGNED_FORMAT:
        return aligned_problems(path)
    if fmt == FORMAT_NAME:
        return demo_file_problems(path)
    return [f"{path}: attribute 'format' is {fmt!r}, expected {FORMAT_NAME!r} or {ALIGNED_FORMAT!r}"]
