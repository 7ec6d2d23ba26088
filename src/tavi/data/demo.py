"""The demonstration format (HDF5, one file per demonstration), its reader, writer and checks.

Layout of ``demo.h5`` (format ``tavi-demo``, version 2)::

    /                            attrs: format = "tavi-demo", format_version = 2,
                                        robot, task, source ("sim" | "real"), control_hz,
                                        created (ISO 8601), camera (JSON), metadata (JSON)
    /streams/<name>/data         one sample per row, (N, ...)
    /streams/<name>/timestamps   (N,) float64 seconds, strictly increasing; one clock shared by all streams
                                 group attrs: units, description, nominal_rate_hz (0 = irregular / unknown)
    /actions/data                (T, 23) float32 commanded targets in the env's action order
    /actions/timestamps          (T,) float64 seconds: action k is sent at timestamps[k]
                                 group attrs: description (how the actions were obtained)

Every stream keeps its own timestamps and rate, so a real robot's camera, tactile sensors and joint encoders fit as
recorded, and the simulator records the same way (camera 30 Hz, tactile 100 Hz, hand joints 300 Hz, arm 100 Hz,
commands 10 Hz by default, see :mod:`tavi.data.record`). The clock's origin is arbitrary: the simulator starts at 0,
imported real recordings keep their Unix times. Known streams:

================ ========================= ================ =============================================
name             data                      units            meaning
================ ========================= ================ =============================================
image            (N, H, W, 3) uint8        rgb              the task camera (required)
tactile          (N, 15, 4, 4, 3) float32  ``N`` | counts   taxel readings [pad, row, col, (x, y, z)] (required)
hand_joints      (N, 16) float32           rad              measured joint angles, paper order (required)
arm_pose         (N, 7) float32            m, quaternion    palm position and unit quaternion (w, x, y, z) (required)
hand_commanded   (N, 16) float32           rad              joint targets, stamped when sent
arm_commanded    (N, 7) float32            m, quaternion    palm targets, stamped when sent
hand_efforts     (N, 16) float32           driver units     joint torques as reported by the hand's driver
================ ========================= ================ =============================================

Tactile units are part of the format: the simulator's readings are newtons (``"N"``); a real XELA sensor gives raw
``"counts"``. Encoders normalise per unit with :mod:`tavi.data.normalize`.

``camera`` (JSON) describes the camera: ``name``, ``width``, ``height`` and, for the simulator, ``fovy``, ``pos``,
``target``; for imported recordings ``id`` and ``source_file``. ``metadata`` holds the rest (placement, seed,
success, recording rates...).

Version 1 files (the same layout without ``camera`` and ``nominal_rate_hz``) are still read. Files are written to
a temporary name and renamed, so a failed write never leaves a partial demonstration. :func:`demo_problems` lists
every problem of a file (``tavi data validate``); :func:`load_demo` raises :class:`DemoFormatError` naming the file
and field of each.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable, Iterator

import h5py
import numpy as np

from ..io import atomic_file

log = logging.getLogger(__name__)

FORMAT_NAME = "tavi-demo"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
ACTION_DIM = 23

#: Expected per-sample shape (None = any), dtype kind and default units of each known stream.
STREAM_SPECS: dict[str, tuple[tuple[int | None, ...], str, str]] = {
    "image": ((None, None, 3), "u", "rgb"),
    "tactile": ((15, 4, 4, 3), "f", "N"),
    "hand_joints": ((16,), "f", "rad"),
    "hand_commanded": ((16,), "f", "rad"),
    "hand_efforts": ((16,), "f", "driver units"),
    "arm_pose": ((7,), "f", "m, quaternion wxyz"),
    "arm_commanded": ((7,), "f", "m, quaternion wxyz"),
}
REQUIRED_STREAMS = ("image", "tactile", "hand_joints", "arm_pose")
#: Units a tactile stream may have: simulator newtons, raw XELA counts.
TACTILE_UNITS = ("N", "counts")


class DemoFormatError(ValueError):
    """Input that does not follow its format; the message names the file and the field.

    ``problems`` lists every problem found (the message joins them).
    """

    def __init__(self, message: str, problems: list[str] | None = None):
        super().__init__(message)
        self.problems = list(problems) if problems else [message]

    @classmethod
    def from_problems(cls, problems: list[str]) -> "DemoFormatError":
        if len(problems) == 1:
            return cls(problems[0], problems)
        return cls(f"{len(problems)} problems:\n  " + "\n  ".join(problems), problems)


@dataclass
class Stream:
    """One sensor or command stream: ``data`` (N, ...) and its ``timestamps`` (N,) float64 seconds."""

    data: np.ndarray
    timestamps: np.ndarray
    units: str = ""
    description: str = ""
    nominal_rate_hz: float = 0.0

    def __len__(self) -> int:
        return len(self.timestamps)

    @property
    def rate_hz(self) -> float:
        """Measured mean rate (samples per second)."""
        if len(self.timestamps) < 2:
            return float("nan")
        return float((len(self.timestamps) - 1) / (self.timestamps[-1] - self.timestamps[0]))


@dataclass
class Demo:
    """One demonstration: named streams at their own rates, the commanded actions, and metadata."""

    task: str
    streams: dict[str, Stream]
    actions: np.ndarray
    action_timestamps: np.ndarray
    robot: str = "tavi-sim-allegro"
    source: str = "sim"
    control_hz: float = 10.0
    metadata: dict = field(default_factory=dict)
    camera: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def units(self) -> dict[str, str]:
        return {name: s.units for name, s in self.streams.items()}


# ------------------------------------------------------------------------------------------------------- checks
def timestamp_problems(where: str, ts: np.ndarray, n: int) -> list[str]:
    """Problems of a timestamp vector meant to label ``n`` samples; ``where`` names it (``"file: field"``)."""
    ts = np.asarray(ts)
    if ts.ndim != 1 or len(ts) != n:
        return [f"{where} has shape {ts.shape}, expected ({n},) to match data"]
    if ts.dtype.kind not in "fiu":
        return [f"{where} has dtype {ts.dtype}, expected float seconds"]
    if not np.all(np.isfinite(ts)):
        k = int(np.flatnonzero(~np.isfinite(ts))[0])
        return [f"{where} contains NaN or infinite values (first at sample {k})"]
    d = np.diff(ts)
    if n > 1 and not np.all(d > 0):
        k = int(np.flatnonzero(d <= 0)[0])
        kind = "duplicated" if d[k] == 0 else "non-monotonic"
        return [f"{where} must be strictly increasing ({kind}): sample {k + 1} ({ts[k + 1]!r}) "
                f"follows {ts[k]!r}"]
    return []


def shape_problems(where: str, name: str, shape: tuple, dtype: np.dtype) -> list[str]:
    """Problems of a known stream's data shape and dtype; unknown streams are not constrained."""
    if name not in STREAM_SPECS:
        return []
    want, kind, _ = STREAM_SPECS[name]
    sample = tuple(shape[1:])
    out = []
    if len(sample) != len(want) or any(e is not None and e != a for e, a in zip(want, sample)):
        spec = "(N, " + ", ".join("*" if e is None else str(e) for e in want) + ")"
        out.append(f"{where}/data has shape {tuple(shape)}, expected {spec}")
    if np.dtype(dtype).kind != kind:
        out.append(f"{where}/data has dtype {np.dtype(dtype)}, expected kind {kind!r}")
    return out


def finite_problems(where: str, data: np.ndarray) -> list[str]:
    d = np.asarray(data)
    if d.dtype.kind != "f" or np.all(np.isfinite(d)):
        return []
    bad = ~np.isfinite(d.reshape(len(d), -1)).all(axis=1)
    k = int(np.flatnonzero(bad)[0])
    return [f"{where} contains NaN or infinite values ({int(bad.sum())} samples, first at sample {k})"]


def stream_problems(path, name: str, s: Stream) -> list[str]:
    where = f"{path}: streams/{name}"
    d = np.asarray(s.data)
    if d.ndim == 0 or len(d) == 0:
        return [f"{where} is empty (no samples)"]
    out = shape_problems(where, name, d.shape, d.dtype)
    out += timestamp_problems(f"{where}/timestamps", np.asarray(s.timestamps), len(d))
    out += finite_problems(f"{where}/data", d)
    if name == "tactile" and s.units not in TACTILE_UNITS:
        out.append(f"{where} attribute 'units' is {s.units!r}, expected one of {', '.join(TACTILE_UNITS)}")
    return out


def action_problems(path, actions: np.ndarray, timestamps: np.ndarray) -> list[str]:
    a = np.asarray(actions)
    if a.ndim != 2 or a.shape[1] != ACTION_DIM or len(a) == 0:
        return [f"{path}: actions/data has shape {a.shape}, expected (T, {ACTION_DIM}) with T > 0"]
    out = finite_problems(f"{path}: actions/data", a)
    out += timestamp_problems(f"{path}: actions/timestamps", np.asarray(timestamps), len(a))
    return out


def problems(demo: Demo, path: str | os.PathLike = "<demo>") -> list[str]:
    """Every problem of an in-memory demonstration (empty if it is well formed)."""
    out = [f"{path}: missing stream {name!r} (required: {', '.join(REQUIRED_STREAMS)})"
           for name in REQUIRED_STREAMS if name not in demo.streams]
    for name, s in demo.streams.items():
        out += stream_problems(path, name, s)
    out += action_problems(path, demo.actions, demo.action_timestamps)
    return out


def validate(demo: Demo, path: str | os.PathLike = "<demo>") -> None:
    """Raise :class:`DemoFormatError` (listing every problem) if the demonstration is malformed."""
    found = problems(demo, path)
    if found:
        raise DemoFormatError.from_problems(found)


# ------------------------------------------------------------------------------------------------------- writing
def _default_units(name: str) -> str:
    return STREAM_SPECS.get(name, ((), "", ""))[2]


class DemoWriter:
    """Write a demonstration file stream by stream (used by :func:`save_demo` and the importers).

    Use as a context manager on a temporary path (see :func:`tavi.io.atomic_file`); large image streams
    can be appended frame by frame with :meth:`write_frames` so they never need to fit in memory.
    """

    def __init__(self, path: str | os.PathLike, *, task: str, robot: str, source: str, control_hz: float,
                 metadata: dict | None = None, camera: dict | None = None):
        self.path = Path(path)
        self._f = h5py.File(self.path, "w")
        self._f.attrs.update(
            format=FORMAT_NAME,
            format_version=FORMAT_VERSION,
            robot=robot,
            task=task,
            source=source,
            control_hz=float(control_hz),
            created=datetime.now(timezone.utc).isoformat(timespec="seconds"),
            metadata=json.dumps(metadata or {}),
            camera=json.dumps(camera or {}),
        )

    def __enter__(self) -> "DemoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None

    def _group(self, name: str, units: str, description: str, nominal_rate_hz: float) -> h5py.Group:
        g = self._f.create_group(f"streams/{name}")
        g.attrs["units"] = units or _default_units(name)
        g.attrs["description"] = description
        g.attrs["nominal_rate_hz"] = float(nominal_rate_hz)
        return g

    def write_stream(self, name: str, s: Stream) -> None:
        g = self._group(name, s.units, s.description, s.nominal_rate_hz)
        data = np.asarray(s.data)
        if data.dtype == np.uint8:  # images: one frame per chunk, so single frames read fast
            g.create_dataset("data", data=data, chunks=(1,) + data.shape[1:], compression="gzip",
                             compression_opts=4)
        else:
            g.create_dataset("data", data=data)
        g.create_dataset("timestamps", data=np.asarray(s.timestamps, dtype=np.float64))

    def write_frames(self, name: str, frames: Iterable[np.ndarray], timestamps: np.ndarray, units: str = "rgb",
                     description: str = "", nominal_rate_hz: float = 0.0, compression: str = "lzf") -> int:
        """Append uint8 frames (H, W, 3) one at a time; returns how many were written."""
        g = self._group(name, units, description, nominal_rate_hz)
        ds = None
        n = 0
        for frame in frames:
            frame = np.asarray(frame, dtype=np.uint8)
            if ds is None:
                ds = g.create_dataset("data", shape=(0,) + frame.shape, maxshape=(None,) + frame.shape,
                                      dtype=np.uint8, chunks=(1,) + frame.shape, compression=compression)
            if frame.shape != ds.shape[1:]:
                raise DemoFormatError(f"{self.path}: streams/{name}: frame {n} has shape {frame.shape}, "
                                      f"earlier frames {ds.shape[1:]}")
            ds.resize(n + 1, axis=0)
            ds[n] = frame
            n += 1
        if ds is None:
            g.create_dataset("data", shape=(0, 0, 0, 3), dtype=np.uint8)
        g.create_dataset("timestamps", data=np.asarray(timestamps, dtype=np.float64))
        return n

    def write_actions(self, actions: np.ndarray, timestamps: np.ndarray, description: str = "") -> None:
        g = self._f.create_group("actions")
        g.attrs["description"] = description
        g.create_dataset("data", data=np.asarray(actions, dtype=np.float32))
        g.create_dataset("timestamps", data=np.asarray(timestamps, dtype=np.float64))


def save_demo(demo: Demo, path: str | os.PathLike) -> Path:
    """Validate ``demo`` and write it to ``path`` atomically (temporary file, then rename)."""
    path = Path(path)
    validate(demo, path)
    with atomic_file(path) as tmp:
        with DemoWriter(tmp, task=demo.task, robot=demo.robot, source=demo.source, control_hz=demo.control_hz,
                        metadata=demo.metadata, camera=demo.camera) as w:
            for name, s in demo.streams.items():
                w.write_stream(name, s)
            w.write_actions(demo.actions, demo.action_timestamps,
                            description=str(demo.metadata.get("actions", "")))
    log.info("wrote %s (%d streams, %d actions)", path, len(demo.streams), len(demo.actions))
    return path


# ------------------------------------------------------------------------------------------------------- reading
@dataclass
class StreamInfo:
    """What is known about a stream without reading its data: shape, dtype, timestamps and attributes."""

    name: str
    shape: tuple
    dtype: np.dtype
    timestamps: np.ndarray
    units: str
    description: str
    nominal_rate_hz: float


def plain(value):
    """An HDF5 attribute as a plain Python value (for messages): numpy scalars unwrapped, bytes decoded."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return value


def _json_attr(f: h5py.File, path: Path, key: str) -> dict:
    raw = f.attrs.get(key, "{}")
    try:
        value = json.loads(raw)
    except (TypeError, json.JSONDecodeError) as e:
        raise DemoFormatError(f"{path}: attribute {key!r} is not valid JSON ({e})") from None
    if not isinstance(value, dict):
        raise DemoFormatError(f"{path}: attribute {key!r} must be a JSON object, got {type(value).__name__}")
    return value


def _read_rows(ds: h5py.Dataset, rows: np.ndarray) -> np.ndarray:
    """Rows (sorted, unique) of a dataset: h5py's point selection is slow, so read contiguous runs as slices,
    or the whole span when the rows cover most of it."""
    lo, hi = int(rows[0]), int(rows[-1]) + 1
    if hi - lo <= 2 * len(rows):
        return ds[lo:hi][rows - lo]
    breaks = np.flatnonzero(np.diff(rows) != 1) + 1
    return np.concatenate([ds[int(run[0]):int(run[-1]) + 1] for run in np.split(rows, breaks)])


class DemoFile:
    """An open demonstration file: attributes and stream layout up front, data read on request.

    Opening checks the format name and version, and that every stream group has ``data`` and ``timestamps``;
    :meth:`problems` runs the remaining checks. Use as a context manager.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.is_file():
            raise DemoFormatError(f"{self.path}: no such demonstration file")
        try:
            self._f = h5py.File(self.path, "r")
        except OSError as e:
            raise DemoFormatError(f"{self.path}: not a readable HDF5 file, truncated or corrupt ({e})") from None
        try:
            self._read_header()
        except BaseException:
            self._f.close()
            raise

    def _read_header(self) -> None:
        f, path = self._f, self.path
        fmt = plain(f.attrs.get("format"))
        if fmt != FORMAT_NAME:
            raise DemoFormatError(f"{path}: attribute 'format' is {fmt!r}, expected {FORMAT_NAME!r}")
        version = plain(f.attrs.get("format_version"))
        if version not in READABLE_VERSIONS:
            raise DemoFormatError(f"{path}: attribute 'format_version' is {version!r}; this reader knows versions "
                                  f"{', '.join(map(str, READABLE_VERSIONS))}")
        self.format_version = int(version)
        self.task = str(f.attrs.get("task", ""))
        self.robot = str(f.attrs.get("robot", ""))
        self.source = str(f.attrs.get("source", ""))
        self.control_hz = float(f.attrs.get("control_hz", 10.0))
        self.metadata = _json_attr(f, path, "metadata")
        self.camera = _json_attr(f, path, "camera")
        self.streams: dict[str, StreamInfo] = {}
        try:
            for name, g in f.get("streams", {}).items():
                for key in ("data", "timestamps"):
                    if key not in g:
                        raise DemoFormatError(f"{path}: streams/{name} has no {key!r} dataset")
                ds = g["data"]
                self.streams[name] = StreamInfo(
                    name=name, shape=tuple(ds.shape), dtype=ds.dtype, timestamps=g["timestamps"][()],
                    units=str(g.attrs.get("units", "")), description=str(g.attrs.get("description", "")),
                    nominal_rate_hz=float(g.attrs.get("nominal_rate_hz", 0.0)),
                )
            self.actions = self.action_timestamps = None
            self.actions_description = ""
            self._actions_problem = ""
            if "actions" not in f:
                self._actions_problem = f"{path}: missing group 'actions'"
            elif not all(key in f["actions"] for key in ("data", "timestamps")):
                self._actions_problem = f"{path}: group 'actions' needs datasets 'data' and 'timestamps'"
            else:
                self.actions = f["actions/data"][()]
                self.action_timestamps = f["actions/timestamps"][()]
                self.actions_description = str(f["actions"].attrs.get("description", ""))
        except (OSError, KeyError, TypeError, ValueError) as e:
            if isinstance(e, DemoFormatError):
                raise
            raise DemoFormatError(f"{path}: corrupt content ({e})") from None

    def __enter__(self) -> "DemoFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._f.close()

    def read(self, name: str, indices: np.ndarray | None = None) -> np.ndarray:
        """Read a stream's data, all of it or the rows ``indices`` (any order, repeats allowed)."""
        if name not in self.streams:
            raise DemoFormatError(f"{self.path}: missing stream {name!r}")
        ds = self._f[f"streams/{name}/data"]
        try:
            if indices is None:
                return ds[()]
            idx = np.asarray(indices, dtype=np.int64)
            if len(idx) == 0:
                return np.empty((0,) + tuple(ds.shape[1:]), dtype=ds.dtype)
            uniq, inverse = np.unique(idx, return_inverse=True)
            if uniq[0] < 0 or uniq[-1] >= ds.shape[0]:
                raise DemoFormatError(f"{self.path}: streams/{name}: row indices out of range")
            return _read_rows(ds, uniq)[inverse]
        except OSError as e:
            raise DemoFormatError(f"{self.path}: streams/{name}/data cannot be read, corrupt ({e})") from None

    def stream(self, name: str) -> Stream:
        info = self.streams[name]
        return Stream(self.read(name), info.timestamps, info.units, info.description, info.nominal_rate_hz)

    def problems(self, check_values: bool = True) -> list[str]:
        """Every problem of the file's content; ``check_values`` also scans float data for NaN/inf."""
        path = self.path
        out = [f"{path}: missing stream {name!r} (required: {', '.join(REQUIRED_STREAMS)})"
               for name in REQUIRED_STREAMS if name not in self.streams]
        for name, info in self.streams.items():
            where = f"{path}: streams/{name}"
            if len(info.shape) == 0 or info.shape[0] == 0:
                out.append(f"{where} is empty (no samples)")
                continue
            out += shape_problems(where, name, info.shape, info.dtype)
            out += timestamp_problems(f"{where}/timestamps", info.timestamps, info.shape[0])
            if name == "tactile" and info.units not in TACTILE_UNITS:
                out.append(f"{where} attribute 'units' is {info.units!r}, expected one of "
                           f"{', '.join(TACTILE_UNITS)}")
            if check_values and info.dtype.kind == "f":
                try:
                    out += finite_problems(f"{where}/data", self.read(name))
                except DemoFormatError as e:
                    out.append(str(e))
        if self._actions_problem:
            out.append(self._actions_problem)
        else:
            out += action_problems(path, self.actions, self.action_timestamps)
        return out

    def check(self) -> None:
        """Raise :class:`DemoFormatError` listing every problem, if any."""
        found = self.problems()
        if found:
            raise DemoFormatError.from_problems(found)

    def to_demo(self) -> Demo:
        metadata = dict(self.metadata)
        return Demo(
            task=self.task,
            streams={name: self.stream(name) for name in self.streams},
            actions=self.actions,
            action_timestamps=self.action_timestamps,
            robot=self.robot,
            source=self.source,
            control_hz=self.control_hz,
            metadata=metadata,
            camera=dict(self.camera),
        )


def open_demo(path: str | os.PathLike) -> DemoFile:
    """Open a demonstration for lazy reading (checks the header only); see :class:`DemoFile`."""
    return DemoFile(path)


def load_demo(path: str | os.PathLike) -> Demo:
    """Read and validate a demonstration; malformed files raise :class:`DemoFormatError`."""
    with DemoFile(path) as f:
        f.check()
        return f.to_demo()


def demo_problems(path: str | os.PathLike) -> list[str]:
    """Every problem of a demonstration file, as messages naming the file and field (empty list = valid)."""
    try:
        with DemoFile(path) as f:
            return f.problems()
    except DemoFormatError as e:
        return e.problems


def is_demo_file(path: str | os.PathLike) -> bool:
    """True if ``path`` is an HDF5 file whose ``format`` attribute says ``tavi-demo``."""
    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("format") == FORMAT_NAME
    except (OSError, ValueError):
        return False


def natural_key(name: str) -> list:
    """Sort key that orders ``demonstration_2`` before ``demonstration_10``."""
    import re

    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def iter_demo_paths(path: str | os.PathLike) -> Iterator[Path]:
    """A demonstration file itself, or the ``*.h5`` files of a directory in natural order."""
    path = Path(path)
    if path.is_dir():
        files = sorted((p for p in path.glob("*.h5") if not p.name.startswith(".")), key=lambda p: natural_key(p.name))
        if not files:
            raise DemoFormatError(f"{path}: directory contains no demonstration files (*.h5)")
        yield from files
    elif path.exists():
        yield path
    else:
        raise DemoFormatError(f"{path}: no such file or directory")
