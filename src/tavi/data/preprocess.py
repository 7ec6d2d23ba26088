"""The paper's preprocessing (§IV-A): align the streams by timestamp, subsample to 10 Hz, drop still transitions.

Input: demonstrations in the ``tavi-demo`` format (simulated or imported from a real robot). Output: per
demonstration, aligned tuples ``(s_t, τ_t, o_t, a_t)`` (:class:`AlignedDemo`), saved as one ``tavi-aligned`` HDF5
file. The rules, exactly:

1. **Time grid.** ``t0`` = the latest first timestamp over the streams used (image, tactile, hand_joints, arm_pose,
   and hand_commanded / arm_commanded where present), ``t_end`` = the earliest last timestamp over the observation
   streams (image, tactile, hand_joints, arm_pose). Grid times ``t_k = t0 + k / rate`` for every
   ``t_k <= t_end`` (``rate`` = 10 Hz by default). Streams that do not overlap in time are an error.
2. **Which sample of each stream.** For an observation stream (image, tactile, hand_joints, arm_pose) the sample at
   ``t_k`` is the **latest sample at or before** ``t_k`` (zero-order hold: what a controller running at ``t_k``
   would have seen; 1 µs tolerance for clock rounding). This differs from the reference code, which takes the first
   sample at or after. In simulation every stream has a sample exactly at each 0.1 s, so the tuples equal the
   env's observations.
3. **Action.** ``a_t`` (23: 16 joint targets, palm position, quaternion w, x, y, z; the env's action order) is the
   target for the control period starting at ``t_k``: the **latest command sent before** ``t_k + 1/rate`` from
   ``hand_commanded`` and ``arm_commanded``. Without a command stream (a Kinova arm's commands are not recorded), the
   measured state at ``t_k + 1/rate`` stands in, as in the reference code (latest sample at or before; the last
   grid time uses the last sample). Version-1 files use their ``actions`` group as the command streams.
4. **Movement.** Fingertip positions come from forward kinematics of the measured joints
   (:func:`tavi.robot.allegro.fingertip_positions`, **palm frame**, so finger motion is measured independently of
   the arm); the arm's movement is the palm **position** (orientation is not counted, as in the reference).
   Per grid step, hand movement = L2 norm of the change of the 12-d stacked fingertip vector (4 tips × xyz, m),
   arm movement = L2 norm of the change of the palm position (m).
5. **Dropping still transitions.** The first grid sample is kept. With ``accumulate="path"`` (default, the paper's
   "cumulative movement") hand and arm movements are summed step by step along the 10 Hz grid since the last kept
   sample, and sample ``k`` is kept when either sum reaches its threshold (``hand_threshold_m`` /
   ``arm_threshold_m``, 1 cm each by default); the sums then restart from zero. With ``accumulate="displacement"``
   (the reference code) the straight-line displacement from the last kept sample is compared instead, so motion
   that returns to where it was does not count. The last grid sample is always kept (``keep_last``), since the
   final state is the one the OT reward matches. ``drop_still=False`` keeps the whole 10 Hz grid.

The state is ``s_t = hand_joints ⊕ arm_pose`` (23, in the action's order; the paper writes ``s_arm ⊕ s_hand``,
the concatenation order is a convention), stored with the fingertip positions ``(K, 4, 3)``. ``τ_t`` is the raw
tactile reading in the source's units (``tactile_units``: ``"N"`` or ``"counts"``; see
:mod:`tavi.data.normalize`), ``o_t`` the camera image.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Protocol, Sequence

import h5py
import numpy as np

from ..robot.allegro import fingertip_positions
from ..io import atomic_file, check_not_input, check_output_file
from .demo import Demo, DemoFile, DemoFormatError, iter_demo_paths, plain

log = logging.getLogger(__name__)

ALIGNED_FORMAT = "tavi-aligned"
ALIGNED_VERSION = 1
OBSERVATION_STREAMS = ("image", "tactile", "hand_joints", "arm_pose")
COMMAND_STREAMS = ("hand_commanded", "arm_commanded")
TOLERANCE_S = 1e-6
TOLERANCE_M = 1e-9  # float round-off in summed movements: 1 nm


@dataclass(frozen=True)
class PreprocessConfig:
    """Parameters of the preprocessing rules (module docstring)."""

    rate_hz: float = 10.0
    hand_threshold_m: float = 0.01
    arm_threshold_m: float = 0.01
    accumulate: str = "path"
    drop_still: bool = True
    keep_last: bool = True

    def validate(self) -> None:
        if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz!r}")
        for name in ("hand_threshold_m", "arm_threshold_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a non-negative number of metres, got {v!r}")
        if self.accumulate not in ("path", "displacement"):
            raise ValueError(f"accumulate must be 'path' or 'displacement', got {self.accumulate!r}")


@dataclass
class AlignedDemo:
    """Aligned tuples of one demonstration; K = kept steps (every 10 Hz step when nothing is dropped, as for
    training: :mod:`tavi.data.training`). Arrays are float32 unless stated. The one 10 Hz demonstration type:
    preprocessing, training, the encoders, the baselines and the LeRobot export all use it."""

    name: str
    task: str
    source: str
    robot: str
    tactile_units: str
    timestamps: np.ndarray  #: (K,) float64 s, the kept grid times
    grid_index: np.ndarray  #: (K,) int64, index of each kept step in the 10 Hz grid
    hand_joints: np.ndarray  #: (K, 16) rad
    arm_pose: np.ndarray  #: (K, 7) m + quaternion (w, x, y, z)
    fingertips: np.ndarray  #: (K, 4, 3) m, palm frame (index, middle, ring, thumb)
    tactile: np.ndarray | None  #: (K, 15, 4, 4, 3) in ``tactile_units`` (None only for arrays made without touch)
    image: np.ndarray  #: (K, H, W, 3) uint8
    action: np.ndarray  #: (K, 23) targets for the control period starting at each kept time
    indices: dict[str, np.ndarray] = field(default_factory=dict)  #: stream -> (K,) int64 rows taken
    grid_length: int = 0  #: number of 10 Hz grid samples before dropping
    metadata: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.timestamps)

    @property
    def state(self) -> np.ndarray:
        """(K, 23) ``s_t`` = hand joints ⊕ arm pose."""
        return np.concatenate([self.hand_joints, self.arm_pose], axis=1).astype(np.float32)

    @property
    def success(self) -> bool:
        """Whether the demonstration achieved the task, as its recording says (``metadata["demo"]["success"]``;
        True when it does not say, as for a real demonstration)."""
        return bool(self.metadata.get("demo", {}).get("success", True))

    @classmethod
    def from_arrays(cls, image: np.ndarray, hand_joints: np.ndarray, arm_pose: np.ndarray, action: np.ndarray,
                    tactile: np.ndarray | None = None, success: bool = True, name: str = "demo", task: str = "",
                    rate_hz: float = 10.0) -> "AlignedDemo":
        """A demonstration from per-step arrays at ``rate_hz`` (every grid step kept): ``image`` (K, H, W, 3)
        uint8, ``hand_joints`` (K, 16) rad, ``arm_pose`` (K, 7), ``action`` (K, 23) (``action[t]`` the command
        sent after frame t), ``tactile`` (K, 15, 4, 4, 3) N or None. Fingertips come from forward kinematics.
        Shapes are checked (``ValueError``); K >= 2."""
        image = np.asarray(image)
        k = len(image)
        if image.ndim != 4 or image.shape[-1] != 3 or image.dtype != np.uint8:
            raise ValueError(f"image must be (K, H, W, 3) uint8, got {image.shape} {image.dtype}")
        arrays = {"hand_joints": (hand_joints, 16), "arm_pose": (arm_pose, 7), "action": (action, 23)}
        for key, (a, dim) in arrays.items():
            if np.shape(a) != (k, dim):
                raise ValueError(f"{key} must have shape ({k}, {dim}), got {np.shape(a)}")
        if tactile is not None and np.shape(tactile) != (k, 15, 4, 4, 3):
            raise ValueError(f"tactile must have shape ({k}, 15, 4, 4, 3), got {np.shape(tactile)}")
        if k < 2:
            raise ValueError(f"a demonstration needs at least 2 steps, got {k}")
        joints = np.asarray(hand_joints, np.float32)
        return cls(name=name, task=task, source="", robot="", tactile_units="N" if tactile is not None else "",
                   timestamps=np.arange(k) / rate_hz, grid_index=np.arange(k, dtype=np.int64), hand_joints=joints,
                   arm_pose=np.asarray(arm_pose, np.float32),
                   fingertips=fingertip_positions(joints).astype(np.float32),
                   tactile=None if tactile is None else np.asarray(tactile, np.float32), image=image,
                   action=np.asarray(action, np.float32), grid_length=k, metadata={"demo": {"success": bool(success)}})

    def select(self, rows: np.ndarray) -> "AlignedDemo":
        """The demonstration with only ``rows`` (sorted step indices) kept, e.g. after dropping still steps."""
        from dataclasses import replace

        rows = np.asarray(rows, dtype=np.int64)
        per_step = {k: getattr(self, k)[rows] for k in ("timestamps", "grid_index", "hand_joints", "arm_pose",
                                                         "fingertips", "image", "action")}
        return replace(self, tactile=None if self.tactile is None else self.tactile[rows],
                       indices={k: v[rows] for k, v in self.indices.items()}, metadata=dict(self.metadata),
                       **per_step)


# ----------------------------------------------------------------------------------------------- sample choice
def latest_at_or_before(timestamps: np.ndarray, t: np.ndarray, tol: float = TOLERANCE_S) -> np.ndarray:
    """Row of the latest sample with ``timestamp <= t + tol`` for each ``t``; -1 where there is none."""
    return np.searchsorted(timestamps, np.asarray(t) + tol, side="right") - 1


def latest_before(timestamps: np.ndarray, t: np.ndarray, tol: float = TOLERANCE_S) -> np.ndarray:
    """Row of the latest sample with ``timestamp < t - tol`` for each ``t``; -1 where there is none."""
    return np.searchsorted(timestamps, np.asarray(t) - tol, side="left") - 1


def time_grid(starts: dict[str, float], ends: dict[str, float], rate_hz: float, where: str = "") -> np.ndarray:
    """Grid ``t0 + k / rate`` from the latest start to the earliest end (rule 1)."""
    first = max(starts, key=starts.get)
    last = min(ends, key=ends.get)
    t0, t_end = starts[first], ends[last]
    if t_end < t0 - TOLERANCE_S:
        raise DemoFormatError(f"{where}: streams do not overlap in time: streams/{last} ends at {t_end!r} s, "
                              f"before streams/{first} starts at {t0!r} s")
    n = int(np.floor((t_end - t0) * rate_hz + 1e-6)) + 1
    return t0 + np.arange(n) / rate_hz


# ----------------------------------------------------------------------------------------------- movement
def step_movements(fingertips: np.ndarray, arm_position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per grid step movement (N-1,) of the hand (12-d fingertip change, m) and of the palm position (m)."""
    tips = np.asarray(fingertips, dtype=np.float64).reshape(len(fingertips), -1)
    pos = np.asarray(arm_position, dtype=np.float64)
    return np.linalg.norm(np.diff(tips, axis=0), axis=1), np.linalg.norm(np.diff(pos, axis=0), axis=1)


def keep_mask(fingertips: np.ndarray, arm_position: np.ndarray, config: PreprocessConfig) -> np.ndarray:
    """Which grid samples survive the still-transition rule (rule 5); (N,) bool.

    Args:
        fingertips: (N, 4, 3) fingertip positions (m, palm frame) at the grid times.
        arm_position: (N, 3) palm positions (m).
    """
    n = len(fingertips)
    keep = np.zeros(n, dtype=bool)
    if n == 0:
        return keep
    keep[0] = True
    if not config.drop_still:
        keep[:] = True
        return keep
    tips = np.asarray(fingertips, dtype=np.float64).reshape(n, -1)
    pos = np.asarray(arm_position, dtype=np.float64)
    th_hand, th_arm = config.hand_threshold_m - TOLERANCE_M, config.arm_threshold_m - TOLERANCE_M
    if config.accumulate == "path":
        d_hand, d_arm = step_movements(fingertips, pos)
        acc_hand = acc_arm = 0.0
        for i in range(1, n):
            acc_hand += d_hand[i - 1]
            acc_arm += d_arm[i - 1]
            if acc_hand >= th_hand or acc_arm >= th_arm:
                keep[i] = True
                acc_hand = acc_arm = 0.0
    else:
        last = 0
        for i in range(1, n):
            if np.linalg.norm(tips[i] - tips[last]) >= th_hand or np.linalg.norm(pos[i] - pos[last]) >= th_arm:
                keep[i] = True
                last = i
    if config.keep_last:
        keep[-1] = True
    return keep


# ----------------------------------------------------------------------------------------------- sources
class _Source(Protocol):
    path: Path
    format_version: int

    def timestamps(self, name: str) -> np.ndarray: ...

    def has(self, name: str) -> bool: ...

    def read(self, name: str, rows: np.ndarray) -> np.ndarray: ...


class _FileSource:
    """Reads from an open :class:`DemoFile`, only the rows needed."""

    def __init__(self, f: DemoFile):
        self.f, self.path, self.format_version = f, f.path, f.format_version

    def has(self, name: str) -> bool:
        return name in self.f.streams or (name == "actions" and self.f.actions is not None)

    def timestamps(self, name: str) -> np.ndarray:
        return self.f.action_timestamps if name == "actions" else self.f.streams[name].timestamps

    def read(self, name: str, rows: np.ndarray) -> np.ndarray:
        return self.f.actions[rows] if name == "actions" else self.f.read(name, rows)


class _MemorySource:
    def __init__(self, demo: Demo, name: str):
        self.demo, self.path, self.format_version = demo, Path(name), 2

    def has(self, name: str) -> bool:
        return name in self.demo.streams or (name == "actions" and len(self.demo.actions) > 0)

    def timestamps(self, name: str) -> np.ndarray:
        return np.asarray(self.demo.action_timestamps if name == "actions" else self.demo.streams[name].timestamps)

    def read(self, name: str, rows: np.ndarray) -> np.ndarray:
        data = self.demo.actions if name == "actions" else self.demo.streams[name].data
        return np.asarray(data)[rows]


def _command_sources(src: _Source) -> dict[str, tuple[str, slice]]:
    """Where the hand and arm commands come from: (stream, columns) per part, or absent (fallback)."""
    if src.format_version < 2 and src.has("actions"):
        return {"hand": ("actions", slice(0, 16)), "arm": ("actions", slice(16, 23))}
    out = {}
    if src.has("hand_commanded"):
        out["hand"] = ("hand_commanded", slice(None))
    if src.has("arm_commanded"):
        out["arm"] = ("arm_commanded", slice(None))
    return out


def _grid(src: _Source, config: PreprocessConfig) -> tuple[np.ndarray, dict[str, np.ndarray], dict]:
    """Rule 1: the time grid, the timestamps of the streams used, and where the commands come from."""
    where = str(src.path)
    for s in OBSERVATION_STREAMS:
        if not src.has(s):
            raise DemoFormatError(f"{where}: missing stream {s!r} (required: {', '.join(OBSERVATION_STREAMS)})")
    commands = _command_sources(src)
    ts = {s: np.asarray(src.timestamps(s)) for s in OBSERVATION_STREAMS}
    for stream, _ in commands.values():
        ts[stream] = np.asarray(src.timestamps(stream))
    for s, t in ts.items():
        if len(t) == 0:
            raise DemoFormatError(f"{where}: streams/{s} is empty (no samples)")
    starts = {s: float(t[0]) for s, t in ts.items()}
    ends = {s: float(ts[s][-1]) for s in OBSERVATION_STREAMS}
    return time_grid(starts, ends, config.rate_hz, where), ts, commands


def _actions(src: _Source, ts: dict[str, np.ndarray], commands: dict, times: np.ndarray,
             config: PreprocessConfig) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Rule 3: (n, 23) action for the control period starting at each of ``times``, and the rows used."""
    period_end = np.asarray(times) + 1.0 / config.rate_hz
    action = np.empty((len(period_end), 23), dtype=np.float32)
    rows_used: dict[str, np.ndarray] = {}
    for part, cols, fallback in (("hand", slice(0, 16), "hand_joints"), ("arm", slice(16, 23), "arm_pose")):
        if part in commands:
            stream, src_cols = commands[part]
            r = np.maximum(latest_before(ts[stream], period_end), 0)
            action[:, cols] = src.read(stream, r)[:, src_cols]
        else:
            stream = fallback
            r = latest_at_or_before(ts[stream], period_end)
            action[:, cols] = src.read(stream, r)
        rows_used[f"action_{part}:{stream}"] = r.astype(np.int64)
    return action, rows_used


def _align(src: _Source, config: PreprocessConfig, name: str, meta: dict) -> AlignedDemo:
    grid, ts, commands = _grid(src, config)
    # Rule 2: the latest sample at or before each grid time, for every observation stream.
    rows = {s: latest_at_or_before(ts[s], grid) for s in OBSERVATION_STREAMS}
    joints = src.read("hand_joints", rows["hand_joints"]).astype(np.float32)
    arm = src.read("arm_pose", rows["arm_pose"]).astype(np.float32)
    tips = fingertip_positions(joints).astype(np.float32)
    k = np.flatnonzero(keep_mask(tips, arm[:, :3], config))  # rules 4 and 5
    indices = {s: rows[s][k].astype(np.int64) for s in OBSERVATION_STREAMS}
    action, action_rows = _actions(src, ts, commands, grid[k], config)
    indices.update(action_rows)
    return AlignedDemo(
        name=name,
        task=meta.get("task", ""),
        source=meta.get("source", ""),
        robot=meta.get("robot", ""),
        tactile_units=meta.get("tactile_units", ""),
        timestamps=grid[k],
        grid_index=k.astype(np.int64),
        hand_joints=joints[k],
        arm_pose=arm[k],
        fingertips=tips[k],
        tactile=src.read("tactile", indices["tactile"]).astype(np.float32),
        image=src.read("image", indices["image"]),
        action=action,
        indices=indices,
        grid_length=len(grid),
        metadata={"demo": meta.get("metadata", {}), "camera": meta.get("camera", {}),
                  "source_file": str(src.path)},
    )


def control_actions(demo: Demo, config: PreprocessConfig | None = None, name: str = "demo"
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Actions on the whole control grid (no dropping), (N, 23) float32, and the grid times (N,) s.

    Used to derive ``Demo.actions`` for imported recordings; only timestamps are read from the image stream.
    """
    config = config or PreprocessConfig()
    src = _MemorySource(demo, name)
    src.format_version = 2
    grid, ts, commands = _grid(src, config)
    action, _ = _actions(src, ts, commands, grid, config)
    return action, grid


def align_file(path: str | os.PathLike, config: PreprocessConfig | None = None, name: str | None = None,
               check: bool = True) -> AlignedDemo:
    """Preprocess one demonstration file (reads only the image rows it keeps)."""
    config = config or PreprocessConfig()
    config.validate()
    with DemoFile(path) as f:
        if check:
            f.check()
        meta = {"task": f.task, "source": f.source, "robot": f.robot, "metadata": f.metadata, "camera": f.camera,
                "tactile_units": f.streams["tactile"].units if "tactile" in f.streams else ""}
        return _align(_FileSource(f), config, name or Path(path).stem, meta)


def align_demo(demo: Demo, config: PreprocessConfig | None = None, name: str = "demo") -> AlignedDemo:
    """Preprocess an in-memory :class:`Demo`."""
    config = config or PreprocessConfig()
    config.validate()
    meta = {"task": demo.task, "source": demo.source, "robot": demo.robot, "metadata": demo.metadata,
            "camera": demo.camera, "tactile_units": demo.streams["tactile"].units if "tactile" in demo.streams
            else ""}
    return _align(_MemorySource(demo, name), config, name, meta)


# ----------------------------------------------------------------------------------------------- aligned files
_ARRAYS = ("timestamps", "grid_index", "state", "hand_joints", "arm_pose", "fingertips", "tactile", "image", "action")


def save_aligned(demos: Sequence[AlignedDemo], path: str | os.PathLike,
                 config: PreprocessConfig | None = None) -> Path:
    """Write aligned demonstrations to one ``tavi-aligned`` HDF5 file, atomically.

    Layout: root attrs ``format``, ``format_version``, ``config`` (JSON), ``created``, ``order`` (JSON list of
    names); ``/demos/<name>/`` holds the arrays of :class:`AlignedDemo` plus ``state`` and ``indices/<stream>``,
    attrs ``task``, ``source``, ``robot``, ``tactile_units``, ``grid_length``, ``metadata`` (JSON).
    """
    path = Path(path)
    if not demos:
        raise ValueError(f"{path}: no demonstrations to write")
    names = [d.name for d in demos]
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: demonstration names are not unique: {names}")
    with atomic_file(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs.update(format=ALIGNED_FORMAT, format_version=ALIGNED_VERSION,
                           config=json.dumps(asdict(config or PreprocessConfig())),
                           created=datetime.now(timezone.utc).isoformat(timespec="seconds"),
                           order=json.dumps(names))
            for d in demos:
                g = f.create_group(f"demos/{d.name}")
                g.attrs.update(task=d.task, source=d.source, robot=d.robot, tactile_units=d.tactile_units,
                               grid_length=int(d.grid_length), metadata=json.dumps(d.metadata))
                for key in _ARRAYS:
                    value = getattr(d, key)
                    if key == "image":
                        g.create_dataset(key, data=value, chunks=(1,) + value.shape[1:] if len(value) else None,
                                         compression="gzip", compression_opts=1)
                    else:
                        g.create_dataset(key, data=value)
                for key, value in d.indices.items():
                    g.create_dataset(f"indices/{key}", data=value)
    return path


def load_aligned(path: str | os.PathLike) -> list[AlignedDemo]:
    """Read a ``tavi-aligned`` file written by :func:`save_aligned`."""
    path = Path(path)
    if not path.is_file():
        raise DemoFormatError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DemoFormatError(f"{path}: not a readable HDF5 file, truncated or corrupt ({e})") from None
    with f:
        fmt, version = plain(f.attrs.get("format")), plain(f.attrs.get("format_version"))
        if fmt != ALIGNED_FORMAT:
            raise DemoFormatError(f"{path}: attribute 'format' is {fmt!r}, expected {ALIGNED_FORMAT!r}")
        if version != ALIGNED_VERSION:
            raise DemoFormatError(f"{path}: attribute 'format_version' is {version!r}; "
                                  f"this reader knows version {ALIGNED_VERSION}")
        out = []
        try:
            for name in json.loads(f.attrs.get("order", "[]")):
                g = f[f"demos/{name}"]
                arrays = {key: g[key][()] for key in _ARRAYS if key != "state"}
                out.append(AlignedDemo(
                    name=name, task=str(g.attrs["task"]), source=str(g.attrs["source"]),
                    robot=str(g.attrs["robot"]), tactile_units=str(g.attrs["tactile_units"]),
                    indices={k: v[()] for k, v in g.get("indices", {}).items()},
                    grid_length=int(g.attrs["grid_length"]), metadata=json.loads(g.attrs["metadata"]), **arrays,
                ))
        except (KeyError, OSError, TypeError, json.JSONDecodeError) as e:
            raise DemoFormatError(f"{path}: corrupt content ({e})") from None
    return out


def preprocess(path: str | os.PathLike | Sequence[str | os.PathLike], out: str | os.PathLike,
               config: PreprocessConfig | None = None, overwrite: bool = False, progress: bool = False) -> dict:
    """Preprocess a demonstration file, a directory of them, or a list of files, into one aligned file ``out``.

    ``out`` is checked first (an existing file needs ``overwrite``; an input is never overwritten), then every
    input; nothing is written unless all succeed. ``progress`` shows a bar of the demonstrations on stderr.
    Returns a summary with ``kept_per_demo`` (kept steps per demonstration name), ``grid_per_demo`` (10 Hz
    samples before dropping) and the config.
    """
    from .._progress import progress_bar

    config = config or PreprocessConfig()
    config.validate()
    t0 = time.perf_counter()
    items = [path] if isinstance(path, (str, os.PathLike)) else list(path)
    paths = [p for item in items for p in iter_demo_paths(item)]
    check_not_input(out, paths, "output")
    check_output_file(out, overwrite)
    names: list[str] = []
    for p in paths:
        stem = Path(p).stem
        names.append(stem if stem not in names else f"{stem}_{len(names)}")
    demos = [align_file(p, config, name) for p, name in progress_bar(list(zip(paths, names)), progress,
                                                                       desc="preprocess", unit="demo")]
    save_aligned(demos, out, config)
    summary = {
        "out": str(out),
        "demos": len(demos),
        "kept_per_demo": {d.name: len(d) for d in demos},
        "grid_per_demo": {d.name: d.grid_length for d in demos},
        "config": asdict(config),
        "wall_s": round(time.perf_counter() - t0, 3),
    }
    log.info("preprocessed %d demonstrations into %s: kept %s", len(demos), out, summary["kept_per_demo"])
    return summary
