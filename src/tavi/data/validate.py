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


#: Float arrays of an aligned demonstration that must be finite (images are uint8).
FINITE_ARRAYS = ("timestamps", "hand_joints", "arm_pose", "fingertips", "tactile", "action")


def value_problems(d, where: str) -> list[str]:
    """Row counts and NaN/inf in the arrays of an :class:`~tavi.data.preprocess.AlignedDemo`; ``where`` names it
    (``FILE: demos/NAME``)."""
    out = []
    k = len(d.timestamps)
    for key in ("grid_index",) + FINITE_ARRAYS + ("image",):
        v = np.asarray(getattr(d, key))
        if len(v) != k:
            out.append(f"{where}/{key} has {len(v)} rows, expected {k} like timestamps")
        elif v.dtype.kind == "f":
            bad = ~np.isfinite(v.reshape(len(v), -1)).all(axis=1)
            if bad.any():
                out.append(f"{where}/{key} contains NaN or infinite values ({int(bad.sum())} rows, first at row "
                           f"{int(np.flatnonzero(bad)[0])})")
    return out


def stored_state_problems(path: Path) -> list[str]:
    """The stored ``state`` of each aligned demonstration: finite and equal to hand_joints ⊕ arm_pose (readers
    derive it, so a corrupt copy would otherwise go unseen)."""
    out = []
    try:
        with h5py.File(path, "r") as f:
            for name in f.get("demos", {}):
                g = f["demos"][name]
                if "state" not in g:
                    out.append(f"{path}: demos/{name} has no 'state' dataset")
                    continue
                state = g["state"][()]
                if state.dtype.kind == "f" and not np.isfinite(state).all():
                    bad = ~np.isfinite(state.reshape(len(state), -1)).all(axis=1)
                    out.append(f"{path}: demos/{name}/state contains NaN or infinite values ({int(bad.sum())} rows, "
                               f"first at row {int(np.flatnonzero(bad)[0])})")
                elif "hand_joints" in g and "arm_pose" in g:
                    want = np.concatenate([g["hand_joints"][()], g["arm_pose"][()]], axis=1)
                    if not np.isfinite(want).all():
                        continue  # reported as NaN in hand_joints / arm_pose
                    if want.shape != state.shape or not np.array_equal(want.astype(state.dtype), state):
                        out.append(f"{path}: demos/{name}/state differs from hand_joints ⊕ arm_pose")
    except (OSError, KeyError, ValueError) as e:
        out.append(f"{path}: corrupt content ({e})")
    return out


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
        out += value_problems(d, where)
        if k > 1 and np.isfinite(d.timestamps).all() and not np.all(np.diff(d.timestamps) > 0):
            out.append(f"{where}/timestamps must be strictly increasing")
    return out + stored_state_problems(path)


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
        files = sorted((p for p in path.glob("*.h5") if not p.name.startswith(".")),  # temporaries are dot-files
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
