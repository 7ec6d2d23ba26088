"""Demonstrations as training input: any demonstration source, read as 10 Hz :class:`AlignedDemo` s and checked
against the task before anything is trained.

``--demo PATH`` of ``tavi run``, ``tavi train`` and ``tavi eval --policy openloop`` takes any of:

* a ``tavi-demo`` file (simulated by ``tavi demo``, or imported from a real robot by ``tavi data import``);
* a directory of such files (``*.h5``; ``tavi-aligned`` files may be among them), read in natural file order;
* a ``tavi-aligned`` file (``tavi data preprocess``), its demonstrations in the file's order;
* a LeRobot v3 dataset directory as written by ``tavi data export`` (episodes in order).

A ``tavi-demo`` file is aligned here on the whole 10 Hz control grid (:mod:`tavi.data.preprocess` with
``drop_still=False``): row ``t`` is what the robot observed at ``t / 10`` s and the command it was sent for the
next 0.1 s. For a simulated demonstration these rows are exactly the env's observations and actions.

The **first** demonstration is *the* demonstration (the paper's one expert demonstration): the base policy replays
its commands, the OT reward matches its frames and the policy's normalisation statistics come from it. The image
encoder trains on the frames of all of them. The first one must cover the whole control grid (an aligned file
or LeRobot export made with still steps dropped has gaps in its commands and is refused in that role; it may
still serve as encoder frames).

:func:`check_demo_fits` refuses a demonstration whose streams do not fit the task (action size, camera
resolution, missing tactile or other units, length beyond an episode), one line naming the file and field.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io import InputError
from .demo import FORMAT_NAME, DemoFormatError, natural_key
from .preprocess import ALIGNED_FORMAT, AlignedDemo, PreprocessConfig, align_demo, align_file, load_aligned

log = logging.getLogger(__name__)

#: The control rate every training demonstration is aligned to (Hz); the env steps at this rate.
CONTROL_HZ = 10.0
#: The preprocessing of training input: the whole control grid, nothing dropped.
TRAINING_ALIGNMENT = PreprocessConfig(rate_hz=CONTROL_HZ, drop_still=False)


@dataclass(frozen=True)
class DemoRequirements:
    """What a task's env needs of a demonstration.

    Attributes:
        task: the task name (a demonstration of another task is refused).
        image_size: the policy's camera image side (px); frames must be (image_size, image_size, 3) (None: any
            size, for a replay that looks at no image).
        episode_length: control steps per episode; a demonstration with more commands does not fit.
        tactile_units: the env's tactile units (the simulator reads newtons, ``"N"``).
    """

    task: str
    image_size: int | None
    episode_length: int
    tactile_units: str = "N"

    @classmethod
    def of_task(cls, task, image_size: int | None) -> "DemoRequirements":
        """From a :class:`tavi.tasks.Task` (its config's name and episode length)."""
        return cls(task.config.name, None if image_size is None else int(image_size),
                   int(task.config.episode_length))


def _hdf5_format(path: Path) -> str | None:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format")
    except OSError as e:
        raise InputError(f"{path}: not a readable HDF5 file, truncated or corrupt ({e})") from None
    return None if fmt is None else str(fmt.decode() if isinstance(fmt, bytes) else fmt)


def _load_file(path: Path) -> list[AlignedDemo]:
    fmt = _hdf5_format(path)
    if fmt == FORMAT_NAME:
        return _read_from([align_file(path, TRAINING_ALIGNMENT)], path, single=True)
    if fmt == ALIGNED_FORMAT:
        return _read_from(load_aligned(path), path)
    raise InputError(f"{path}: attribute 'format' is {fmt!r}, expected {FORMAT_NAME!r} or {ALIGNED_FORMAT!r} "
                     "(a demonstration)")


def _read_from(demos: list[AlignedDemo], path: Path, single: bool = False) -> list[AlignedDemo]:
    """Note where each demonstration was read (``metadata["read_from"]``: the file, and its name inside a file
    that holds several), for messages."""
    for d in demos:
        d.metadata["read_from"] = str(path) if single else f"{path}: {d.name}"
    return demos


def load_demos(path: str | os.PathLike) -> list[AlignedDemo]:
    """Every demonstration of a source (module docstring) as 10 Hz aligned tuples, in order.

    Raises :class:`tavi.io.InputError` (or :class:`tavi.data.DemoFormatError`, also a ``ValueError``) naming
    the file and field of the first problem.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such demonstration file or directory")
    try:
        if path.is_dir():
            from .holodex import is_holodex
            from .lerobot import is_lerobot, read_lerobot

            if is_lerobot(path):
                demos = _read_from(read_lerobot(path), path)
            elif is_holodex(path):
                raise InputError(f"{path}: a Holo-Dex recording; import it first (tavi data import {path} --format "
                                 "holodex --out DIR --task TASK --image-size PX) and give the imported directory")
            else:
                files = sorted((p for p in path.glob("*.h5") if not p.name.startswith(".")),
                               key=lambda p: natural_key(p.name))
                if not files:
                    raise InputError(f"{path}: no demonstrations here (no *.h5 files, no LeRobot meta/info.json)")
                demos = [d for p in files for d in _load_file(p)]
        else:
            demos = _load_file(path)
    except DemoFormatError as e:
        raise InputError(str(e).splitlines()[0] if len(e.problems) == 1 else e.problems[0]) from None
    if not demos:
        raise InputError(f"{path}: holds no demonstrations")
    log.info("read %d demonstration(s) from %s: %s steps", len(demos), path, [len(d) for d in demos])
    return demos


def demo_from_memory(demo, name: str = "demo") -> AlignedDemo:
    """A :class:`tavi.data.Demo` in memory (e.g. just recorded) aligned exactly as a file would be."""
    return align_demo(demo, TRAINING_ALIGNMENT, name)


def _where(d: AlignedDemo) -> str:
    return str(d.metadata.get("read_from") or d.metadata.get("source_file") or d.name)


def check_demo_fits(d: AlignedDemo, req: DemoRequirements, expert: bool = True) -> None:
    """Raise :class:`tavi.io.InputError` (one line, naming the file and field) unless ``d`` fits the task.

    ``expert``: ``d`` is the demonstration the base policy replays (it must then also cover the whole control
    grid and fit in an episode); otherwise it only gives encoder frames.
    """
    where = _where(d)
    k = len(d)
    if k < 2:
        raise InputError(f"{where}: {k} aligned step(s), a demonstration needs at least 2")
    if d.task and d.task != req.task:
        raise InputError(f"{where}: task is {d.task!r}, not the run's task {req.task!r}")
    action = np.asarray(d.action)
    if action.ndim != 2 or action.shape != (k, 23):
        raise InputError(f"{where}: action has shape {action.shape}, expected ({k}, 23): 16 joint targets, palm "
                         "position and quaternion (the task's action size)")
    for name, shape in (("hand_joints", (16,)), ("arm_pose", (7,)), ("tactile", (15, 4, 4, 3))):
        a = np.asarray(getattr(d, name))
        if a.shape != (k,) + shape:
            missing = " (no tactile stream)" if name == "tactile" and a.size == 0 else ""
            raise InputError(f"{where}: {name} has shape {a.shape}{missing}, expected {(k,) + shape}")
    image = np.asarray(d.image)
    side = req.image_size or (image.shape[1] if image.ndim == 4 else "H")
    if image.ndim != 4 or len(image) != k or image.shape[-1] != 3:
        raise InputError(f"{where}: image has shape {image.shape}, expected ({k}, {side}, {side}, 3) camera "
                         "frames")
    if req.image_size is not None and image.shape[1:] != (req.image_size, req.image_size, 3):
        raise InputError(f"{where}: image is {image.shape[2]}x{image.shape[1]} px (camera resolution), the run "
                         f"needs {req.image_size}x{req.image_size} (image_size; tavi data import --image-size "
                         "resizes real recordings)")
    if image.dtype != np.uint8:
        raise InputError(f"{where}: image has dtype {image.dtype}, expected uint8")
    if d.tactile_units and d.tactile_units != req.tactile_units:
        raise InputError(f"{where}: tactile_units is {d.tactile_units!r}, the task's env reads "
                         f"{req.tactile_units!r}")
    for name in ("hand_joints", "arm_pose", "tactile", "action"):
        a = np.asarray(getattr(d, name))
        if not np.isfinite(a).all():
            row = int(np.flatnonzero(~np.isfinite(a.reshape(k, -1)).all(axis=1))[0])
            raise InputError(f"{where}: {name} contains NaN or infinite values (first at step {row})")
    norms = np.linalg.norm(action[:, 19:], axis=1)
    if np.any(norms < 1e-6):
        raise InputError(f"{where}: action has a zero wrist quaternion (dims 19-22) at step "
                         f"{int(np.flatnonzero(norms < 1e-6)[0])}")
    if not expert:
        return
    grid = np.asarray(d.grid_index)
    if len(grid) != k or not np.array_equal(grid, np.arange(k)) or (d.grid_length and d.grid_length != k):
        raise InputError(f"{where}: grid_index skips control steps (preprocessed with still steps dropped); the "
                         "demonstration the base policy replays needs every 10 Hz step (tavi data preprocess or export "
                         "--no-drop, or give the tavi-demo file)")
    step = np.diff(np.asarray(d.timestamps, dtype=np.float64))
    if len(step) and not np.allclose(step, 1.0 / CONTROL_HZ, atol=1e-3):
        raise InputError(f"{where}: timestamps are {float(np.median(step)):g} s apart, the control period is "
                         f"{1.0 / CONTROL_HZ:g} s (preprocessed at another rate; use --rate {CONTROL_HZ:g})")
    if k - 1 > req.episode_length:
        raise InputError(f"{where}: {k - 1} commands at 10 Hz ({(k - 1) / CONTROL_HZ:g} s), longer than a "
                         f"{req.task} episode ({req.episode_length} steps): it does not fit the task's episode "
                         "length")


def load_training_demos(path: str | os.PathLike, req: DemoRequirements,
                        more: list[str | os.PathLike] | tuple = ()) -> list[AlignedDemo]:
    """:func:`load_demos` of ``path`` then of each of ``more``, every one checked (:func:`check_demo_fits`); the
    first demonstration of ``path`` is the expert demonstration."""
    demos = load_demos(path)
    for p in more:
        demos += load_demos(p)
    for i, d in enumerate(demos):
        check_demo_fits(d, req, expert=i == 0)
    return demos


def base_actions(d: AlignedDemo) -> np.ndarray:
    """(T, 23) float64 the commands the base policy replays: one per control step of the demonstration (the
    last aligned row, whose period lies past the recording, is left out; past the end the base holds the last).

    Each wrist quaternion (dims 19-22) is normalised in float64, as the env normalises a commanded one: a file
    stores float32, which leaves a unit quaternion up to 1e-7 off unit length."""
    a = np.array(d.action[:-1], dtype=np.float64)
    for row in a:  # row by row, the env's own operation (a vectorised norm may round differently)
        row[19:] = row[19:] / np.linalg.norm(row[19:])
    return a


def observations(d: AlignedDemo) -> list[dict[str, np.ndarray]]:
    """The demonstration's T + 1 observations as the env's observation dicts (image, tactile, hand_joints,
    arm_pose)."""
    return [{"image": d.image[t], "tactile": d.tactile[t], "hand_joints": d.hand_joints[t],
             "arm_pose": d.arm_pose[t]} for t in range(len(d))]


def config_path(path: str | os.PathLike, run_dir: str | os.PathLike) -> str:
    """How a run's ``config.json`` records a demonstration path: relative to the run directory when the
    demonstration lies inside it or inside the directory holding it (a ``tavi run`` output, whose ``train/`` is the
    run), so the run moves with it; absolute otherwise."""
    p, run = Path(path).resolve(), Path(run_dir).resolve()
    for base in (run, run.parent):
        try:
            p.relative_to(base)
        except ValueError:
            continue
        return os.path.relpath(p, run)
    return str(p)
