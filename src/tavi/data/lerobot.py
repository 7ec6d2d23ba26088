"""Export aligned demonstrations to the LeRobot dataset v3.0 layout, and read such a dataset back.

Written with pyarrow and imageio-ffmpeg, without the ``lerobot`` package. Layout::

    meta/info.json                                codebase_version "v3.0", fps, features, totals, path templates
    meta/stats.json                               min / max / mean / std / count (+ q01, q10, q50, q90, q99)
    meta/tasks.parquet                            task_index, task
    meta/episodes/chunk-000/file-000.parquet      per episode: length, tasks, dataset_from/to_index, data and
                                                  video file indices, video from/to timestamps, tavi/* metadata
    meta/tavi.json                                what LeRobot has no place for: source format, preprocessing config
    data/chunk-000/file-000.parquet               one row per frame, all episodes
    videos/observation.images.front/chunk-000/file-000.mp4   all episodes' frames, H.264 yuv420p

Features (one row per kept step of the preprocessing, :mod:`tavi.data.preprocess`):

======================== ========================= ==========================================================
feature                  dtype, shape              content
======================== ========================= ==========================================================
observation.images.front video [H, W, 3]           camera image ``o_t``
observation.state        float32 [23]              ``s_t``: 16 joint angles (rad), palm position (m), quat wxyz
observation.tactile      float32 [15, 4, 4, 3]     ``τ_t`` in the source's units (info.units: ``N``/``counts``)
observation.fingertips   float32 [4, 3]            fingertip positions, palm frame (m)
observation.source_time  float64 [1]               recording time of the step (s); LeRobot's ``timestamp`` is
                                                   ``frame_index / fps`` because still steps may be dropped
observation.grid_index   int64 [1]                 index of the step in the 10 Hz grid
action                   float32 [23]              ``a_t``, the env's action order
timestamp, frame_index, episode_index, index, task_index   LeRobot's default features
======================== ========================= ==========================================================

Everything but the video reads back bit-exactly (:func:`read_lerobot`); video frames are lossy (H.264). One data
file and one video file hold all episodes (the writer does not split files at LeRobot's size limits). Frames must
have even width and height (yuv420p). All episodes must share one tactile unit and one image size.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import asdict
from pathlib import Path
from typing import Sequence

import numpy as np

from ..robot.allegro import JOINT_NAMES
from ..io import atomic_dir, check_not_input, check_output_dir
from .demo import DemoFormatError
from .preprocess import ALIGNED_FORMAT, AlignedDemo, PreprocessConfig, align_file, load_aligned
from .demo import iter_demo_paths

log = logging.getLogger(__name__)

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
IMAGE_KEY = "observation.images.front"
STATE_NAMES = list(JOINT_NAMES) + ["palm_x", "palm_y", "palm_z", "palm_qw", "palm_qx", "palm_qy", "palm_qz"]
TAVI_META = "meta/tavi.json"

#: Non-video features: name -> (AlignedDemo attribute, dtype, per-frame shape).
ARRAY_FEATURES: dict[str, tuple[str, str, tuple[int, ...]]] = {
    "observation.state": ("state", "float32", (23,)),
    "observation.tactile": ("tactile", "float32", (15, 4, 4, 3)),
    "observation.fingertips": ("fingertips", "float32", (4, 3)),
    "observation.source_time": ("timestamps", "float64", (1,)),
    "observation.grid_index": ("grid_index", "int64", (1,)),
    "action": ("action", "float32", (23,)),
}
DEFAULT_FEATURES = {
    "timestamp": ("float32", (1,)),
    "frame_index": ("int64", (1,)),
    "episode_index": ("int64", (1,)),
    "index": ("int64", (1,)),
    "task_index": ("int64", (1,)),
}


def _pa():
    import pyarrow as pa
    import pyarrow.parquet as pq

    return pa, pq


# ----------------------------------------------------------------------------------------------- arrow helpers
def _to_arrow(values: np.ndarray, dtype: str, shape: tuple[int, ...]):
    """Column for (N, *shape) values: scalar for (1,), fixed-size list for 1-d (HF Sequence), nested lists for
    more dimensions (the storage of HF ArrayND)."""
    pa, _ = _pa()
    v = np.ascontiguousarray(values, dtype=dtype).reshape((len(values),) + shape)
    if shape == (1,):
        return pa.array(v.reshape(-1))
    if len(shape) == 1:
        return pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1)), shape[0])
    arr = pa.array(v.reshape(-1))
    count = v.size
    for d in reversed(shape):
        count //= d
        arr = pa.ListArray.from_arrays(pa.array(np.arange(count + 1, dtype=np.int32) * d), arr)
    return arr


def _from_arrow(column, dtype: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    """Inverse of :func:`_to_arrow`; checks the value count."""
    pa, _ = _pa()
    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    n = len(arr)
    depth = 0 if shape == (1,) else len(shape)
    for _ in range(depth):
        if not (pa.types.is_list(arr.type) or pa.types.is_fixed_size_list(arr.type)
                or pa.types.is_large_list(arr.type)):
            raise DemoFormatError(f"{where} has type {column.type}, expected {len(shape)}-deep lists of {dtype}")
        arr = arr.flatten()
    if arr.null_count:
        raise DemoFormatError(f"{where} contains nulls")
    flat = arr.to_numpy(zero_copy_only=False)
    if flat.size != n * int(np.prod(shape)):
        raise DemoFormatError(f"{where} holds {flat.size} values for {n} rows, expected shape (N, "
                              f"{', '.join(map(str, shape))})")
    if flat.dtype != np.dtype(dtype):
        raise DemoFormatError(f"{where} has dtype {flat.dtype}, expected {dtype}")
    return flat.reshape((n,) + shape)


def _hf_feature(dtype: str, shape: tuple[int, ...]) -> dict:
    """The ``datasets`` feature spec LeRobot uses for a shape (kept in the parquet schema metadata)."""
    if shape == (1,):
        return {"dtype": dtype, "_type": "Value"}
    if len(shape) == 1:
        return {"feature": {"dtype": dtype, "_type": "Value"}, "length": shape[0], "_type": "Sequence"}
    return {"shape": list(shape), "dtype": dtype, "_type": f"Array{len(shape)}D"}


# ----------------------------------------------------------------------------------------------- export
def _features(image_shape: tuple[int, int, int], fps: int, tactile_units: str) -> dict:
    h, w, c = image_shape
    feats: dict[str, dict] = {
        IMAGE_KEY: {
            "dtype": "video", "shape": [h, w, c], "names": ["height", "width", "channels"],
            "info": {"video.height": h, "video.width": w, "video.codec": "h264", "video.pix_fmt": "yuv420p",
                     "video.is_depth_map": False, "video.fps": fps, "video.channels": c, "has_audio": False},
        },
        "observation.state": {"dtype": "float32", "shape": [23], "names": STATE_NAMES},
        "observation.tactile": {"dtype": "float32", "shape": [15, 4, 4, 3], "names": ["pad", "row", "col", "axis"],
                                "info": {"units": tactile_units, "axes": ["x", "y", "z (normal)"],
                                         "pads": "thumb 0-2, index 3-6, middle 7-10, ring 11-14 (proximal to tip)"}},
        "observation.fingertips": {"dtype": "float32", "shape": [4, 3], "names": ["finger", "xyz"],
                                   "info": {"units": "m", "frame": "palm", "fingers": ["index", "middle", "ring",
                                                                                      "thumb"]}},
        "observation.source_time": {"dtype": "float64", "shape": [1], "names": None, "info": {"units": "s"}},
        "observation.grid_index": {"dtype": "int64", "shape": [1], "names": None},
        "action": {"dtype": "float32", "shape": [23], "names": STATE_NAMES},
    }
    for name, (dtype, shape) in DEFAULT_FEATURES.items():
        feats[name] = {"dtype": dtype, "shape": list(shape), "names": None}
    return feats


def _stats(values: np.ndarray, image: bool = False) -> dict:
    v = np.asarray(values, dtype=np.float64)
    if image:  # per channel, in [0, 1], shaped (3, 1, 1) as LeRobot does
        v = v.reshape(-1, v.shape[-1]) / 255.0
        shape = (v.shape[1], 1, 1)
    else:
        v = v.reshape(len(v), -1)
        shape = values.shape[1:] if values.ndim > 1 else (1,)
    out = {"min": v.min(0), "max": v.max(0), "mean": v.mean(0), "std": v.std(0)}
    for q in (1, 10, 50, 90, 99):
        out[f"q{q:02d}"] = np.quantile(v, q / 100.0, axis=0)
    res = {k: np.asarray(x).reshape(shape).tolist() for k, x in out.items()}
    res["count"] = [int(len(v))]
    return res


def _write_video(frames: np.ndarray, path: Path, fps: int) -> None:
    import imageio.v2 as imageio

    h, w = frames.shape[1:3]
    if h % 2 or w % 2:
        raise ValueError(f"{path}: frames of {w}x{h} pixels; H.264 yuv420p needs even width and height")
    path.parent.mkdir(parents=True, exist_ok=True)
    with imageio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=1,
                            pixelformat="yuv420p", output_params=["-crf", "18", "-g", "2"],
                            ffmpeg_log_level="error") as wr:
        for f in frames:
            wr.append_data(np.ascontiguousarray(f, dtype=np.uint8))


def _finite(demos: Sequence[AlignedDemo], where: str) -> None:
    """Refuse NaN/inf in the exported arrays (images are uint8): LeRobot's stats and any learner would take
    them silently."""
    from .validate import value_problems

    problems = [p for d in demos for p in value_problems(d, f"{where}: demos/{d.name}")]
    if problems:
        raise DemoFormatError.from_problems(problems)


def _is_aligned(path: Path) -> bool:
    import h5py

    if not path.is_file():
        return False
    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("format") == ALIGNED_FORMAT
    except OSError:
        return False


def _gather(source, config: PreprocessConfig | None, progress: bool = False) -> tuple[list[AlignedDemo], dict]:
    from .._progress import progress_bar

    if isinstance(source, (list, tuple)) and source and isinstance(source[0], AlignedDemo):
        _finite(source, "<demos>")
        return list(source), asdict(config or PreprocessConfig())
    path = Path(source)
    if path.is_file():
        import h5py

        try:
            with h5py.File(path, "r") as f:
                fmt = f.attrs.get("format")
                cfg = json.loads(f.attrs.get("config", "{}")) if fmt == ALIGNED_FORMAT else None
        except OSError:
            fmt = None
        if fmt == ALIGNED_FORMAT:
            from .validate import stored_state_problems

            demos = load_aligned(path)
            _finite(demos, str(path))
            problems = stored_state_problems(path)
            if problems:
                raise DemoFormatError.from_problems(problems)
            return demos, cfg
    config = config or PreprocessConfig()
    paths = list(iter_demo_paths(path))
    return [align_file(p, config) for p in progress_bar(paths, progress, desc="preprocess", unit="demo")], \
        asdict(config)


def export_lerobot(source: str | os.PathLike | Sequence[AlignedDemo], out: str | os.PathLike, *,
                   config: PreprocessConfig | None = None, task: str | None = None,
                   robot_type: str | None = None, overwrite: bool = False, progress: bool = False) -> dict:
    """Export to a LeRobot v3.0 dataset directory ``out`` (atomically).

    ``source``: a ``tavi-aligned`` file (exported as is), a demonstration file or directory (preprocessed first
    with ``config``), or a list of :class:`AlignedDemo`. ``task`` overrides the task text of every episode.
    ``out`` is checked first: a non-empty directory needs ``overwrite``, and it may not be, contain or lie in
    ``source``. NaN or infinite values are refused. ``progress``: a bar of the demonstrations preprocessed.
    """
    pa, pq = _pa()
    if isinstance(source, (str, os.PathLike)):
        check_not_input(out, [source], "output directory")
        if _is_aligned(Path(source)) and config is not None and config != PreprocessConfig():
            raise DemoFormatError(f"{source}: already preprocessed (a {ALIGNED_FORMAT} file, exported with its own "
                                  "settings); the preprocessing options apply to demonstration files")
    if config is not None:
        config.validate()
        if abs(config.rate_hz - round(config.rate_hz)) > 1e-9:
            raise ValueError(f"--rate {config.rate_hz:g}: LeRobot needs an integer fps")
    check_output_dir(out, overwrite)
    demos, cfg = _gather(source, config, progress)
    if not demos:
        raise ValueError(f"{source}: nothing to export")
    rate = float(cfg.get("rate_hz", 10.0))
    if abs(rate - round(rate)) > 1e-9:
        raise ValueError(f"LeRobot needs an integer fps; the preprocessing rate is {rate} Hz")
    fps = int(round(rate))
    units = {d.tactile_units for d in demos}
    if len(units) != 1:
        raise ValueError(f"episodes mix tactile units {sorted(units)}; export each source separately")
    shapes = {d.image.shape[1:] for d in demos}
    if len(shapes) != 1:
        raise ValueError(f"episodes have different image sizes {sorted(shapes)}")
    for d in demos:
        if len(d) == 0:
            raise ValueError(f"episode {d.name!r} has no frames")
    image_shape = shapes.pop()
    tasks = sorted({task or d.task for d in demos})
    task_index = {t: i for i, t in enumerate(tasks)}
    features = _features(image_shape, fps, units.pop())

    lengths = np.array([len(d) for d in demos])
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    total = int(offsets[-1])
    columns: dict[str, np.ndarray] = {}
    for name, (attr, dtype, shape) in ARRAY_FEATURES.items():
        columns[name] = np.concatenate([np.asarray(getattr(d, attr)).reshape((len(d),) + shape) for d in demos])
    frame_index = np.concatenate([np.arange(n) for n in lengths]).astype(np.int64)
    columns["timestamp"] = (frame_index / fps).astype(np.float32)
    columns["frame_index"] = frame_index
    columns["episode_index"] = np.repeat(np.arange(len(demos)), lengths).astype(np.int64)
    columns["index"] = np.arange(total, dtype=np.int64)
    columns["task_index"] = np.repeat([task_index[task or d.task] for d in demos], lengths).astype(np.int64)
    images = np.concatenate([d.image for d in demos])

    with atomic_dir(out, overwrite) as tmp:
        # data
        shape_of = {**{k: v[2] for k, v in ARRAY_FEATURES.items()}, **{k: v[1] for k, v in DEFAULT_FEATURES.items()}}
        dtype_of = {**{k: v[1] for k, v in ARRAY_FEATURES.items()}, **{k: v[0] for k, v in DEFAULT_FEATURES.items()}}
        arrays = {k: _to_arrow(v, dtype_of[k], shape_of[k]) for k, v in columns.items()}
        hf = {"info": {"features": {k: _hf_feature(dtype_of[k], shape_of[k]) for k in arrays}}}
        table = pa.table(arrays).replace_schema_metadata({"huggingface": json.dumps(hf)})
        data_path = tmp / DATA_PATH.format(chunk_index=0, file_index=0)
        data_path.parent.mkdir(parents=True)
        pq.write_table(table, data_path)
        # video
        _write_video(images, tmp / VIDEO_PATH.format(video_key=IMAGE_KEY, chunk_index=0, file_index=0), fps)
        # episodes
        vid = f"videos/{IMAGE_KEY}"
        episodes = {
            "episode_index": pa.array(np.arange(len(demos), dtype=np.int64)),
            "tasks": pa.array([[task or d.task] for d in demos], type=pa.list_(pa.string())),
            "length": pa.array(lengths.astype(np.int64)),
            "data/chunk_index": pa.array(np.zeros(len(demos), np.int64)),
            "data/file_index": pa.array(np.zeros(len(demos), np.int64)),
            "dataset_from_index": pa.array(offsets[:-1].astype(np.int64)),
            "dataset_to_index": pa.array(offsets[1:].astype(np.int64)),
            f"{vid}/chunk_index": pa.array(np.zeros(len(demos), np.int64)),
            f"{vid}/file_index": pa.array(np.zeros(len(demos), np.int64)),
            f"{vid}/from_timestamp": pa.array(offsets[:-1] / fps),
            f"{vid}/to_timestamp": pa.array(offsets[1:] / fps),
            "meta/episodes/chunk_index": pa.array(np.zeros(len(demos), np.int64)),
            "meta/episodes/file_index": pa.array(np.zeros(len(demos), np.int64)),
            "tavi/name": pa.array([d.name for d in demos]),
            "tavi/task": pa.array([d.task for d in demos]),
            "tavi/source": pa.array([d.source for d in demos]),
            "tavi/robot": pa.array([d.robot for d in demos]),
            "tavi/tactile_units": pa.array([d.tactile_units for d in demos]),
            "tavi/grid_length": pa.array(np.array([d.grid_length for d in demos], np.int64)),
            "tavi/metadata": pa.array([json.dumps(d.metadata) for d in demos]),
            "tavi/indices": pa.array([json.dumps({k: v.tolist() for k, v in d.indices.items()}) for d in demos]),
        }
        ep_path = tmp / EPISODES_PATH
        ep_path.parent.mkdir(parents=True)
        pq.write_table(pa.table(episodes), ep_path)
        # tasks (pandas reads "task" back as the index, as LeRobot writes it)
        pandas_meta = {"index_columns": ["task"], "column_indexes": [], "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
             "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
             "metadata": None}], "creator": {"library": "pyarrow", "version": pa.__version__},
            "pandas_version": "2.2.0"}
        tasks_table = pa.table({"task_index": pa.array(np.arange(len(tasks), dtype=np.int64)),
                                "task": pa.array(tasks)}).replace_schema_metadata({"pandas": json.dumps(pandas_meta)})
        pq.write_table(tasks_table, tmp / "meta/tasks.parquet")
        # stats
        stats = {k: _stats(columns[k]) for k in columns}
        stats[IMAGE_KEY] = _stats(images, image=True)
        (tmp / "meta/stats.json").write_text(json.dumps(stats, indent=2))
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": robot_type or demos[0].robot or "unknown",
            "total_episodes": len(demos),
            "total_frames": total,
            "total_tasks": len(tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 500,
            "fps": fps,
            "splits": {"train": f"0:{len(demos)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH,
            "features": features,
        }
        (tmp / "meta/info.json").write_text(json.dumps(info, indent=4))
        (tmp / TAVI_META).write_text(json.dumps({"exporter": "tavi", "preprocess": cfg,
                                                 "episodes": [d.name for d in demos]}, indent=2))
    log.info("exported %d episodes (%d frames) to %s", len(demos), total, out)
    return {"out": str(out), "episodes": len(demos), "frames": total, "fps": fps,
            "frames_per_episode": {d.name: len(d) for d in demos}}


# ----------------------------------------------------------------------------------------------- reading
def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise DemoFormatError(f"{path}: missing (not a LeRobot v3 dataset?)")
    try:
        value = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DemoFormatError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(value, dict):
        raise DemoFormatError(f"{path}: expected a JSON object, got {type(value).__name__}")
    return value


def _read_parquet(path: Path):
    _, pq = _pa()
    if not path.is_file():
        raise DemoFormatError(f"{path}: missing")
    try:
        return pq.read_table(path)
    except Exception as e:  # pyarrow raises ArrowInvalid/OSError for truncated or foreign files
        raise DemoFormatError(f"{path}: not a readable parquet file ({e})") from None


def read_lerobot(path: str | os.PathLike, decode_video: bool = True) -> list[AlignedDemo]:
    """Read a dataset written by :func:`export_lerobot` back into :class:`AlignedDemo` s.

    Every non-video feature comes back bit-exactly; images are decoded from the mp4 (lossy), or left empty
    (0, H, W, 3) with ``decode_video=False``.
    """
    root = Path(path)
    info = _read_json(root / "meta/info.json")
    version = info.get("codebase_version")
    if version != CODEBASE_VERSION:
        raise DemoFormatError(f"{root / 'meta/info.json'}: field 'codebase_version' is {version!r}; "
                              f"this reader knows {CODEBASE_VERSION!r}")
    feats = info.get("features", {})
    for name, (_, dtype, shape) in ARRAY_FEATURES.items():
        ft = feats.get(name)
        if ft is None:
            raise DemoFormatError(f"{root / 'meta/info.json'}: features has no {name!r}")
        if tuple(ft.get("shape", ())) != shape or ft.get("dtype") != dtype:
            raise DemoFormatError(f"{root / 'meta/info.json'}: feature {name!r} is {ft.get('dtype')} "
                                  f"{ft.get('shape')}, expected {dtype} {list(shape)}")
    if IMAGE_KEY not in feats:
        raise DemoFormatError(f"{root / 'meta/info.json'}: features has no {IMAGE_KEY!r}")
    fps = info.get("fps")
    if not isinstance(fps, int) or fps <= 0:
        raise DemoFormatError(f"{root / 'meta/info.json'}: field 'fps' is {fps!r}, expected a positive integer")
    data_file = root / DATA_PATH.format(chunk_index=0, file_index=0)
    table = _read_parquet(data_file)
    episodes = _read_parquet(root / EPISODES_PATH).to_pydict()
    cols = {}
    for name, (_, dtype, shape) in ARRAY_FEATURES.items():
        if name not in table.column_names:
            raise DemoFormatError(f"{data_file}: missing column {name!r}")
        cols[name] = _from_arrow(table.column(name), dtype, shape, f"{data_file}: column {name!r}")
    n_rows = table.num_rows
    for key in ("dataset_from_index", "dataset_to_index", "tavi/name"):
        if key not in episodes:
            raise DemoFormatError(f"{root / EPISODES_PATH}: missing column {key!r}")
    images = None
    if decode_video:
        from .video import read_video

        images = read_video(root / VIDEO_PATH.format(video_key=IMAGE_KEY, chunk_index=0, file_index=0))
        if len(images) < n_rows:
            raise DemoFormatError(f"{root / VIDEO_PATH.format(video_key=IMAGE_KEY, chunk_index=0, file_index=0)}: "
                                  f"video has {len(images)} frames, the data {n_rows} rows")
    h, w, c = feats[IMAGE_KEY]["shape"]
    out = []
    for e in range(len(episodes["tavi/name"])):
        a, b = int(episodes["dataset_from_index"][e]), int(episodes["dataset_to_index"][e])
        if not 0 <= a < b <= n_rows:
            raise DemoFormatError(f"{root / EPISODES_PATH}: episode {e} rows [{a}, {b}) outside the data "
                                  f"({n_rows} rows)")
        if images is not None:
            f0 = int(round(episodes[f"videos/{IMAGE_KEY}/from_timestamp"][e] * fps))
            img = images[f0:f0 + (b - a)]
        else:
            img = np.empty((0, h, w, c), np.uint8)
        state = cols["observation.state"][a:b]
        out.append(AlignedDemo(
            name=episodes["tavi/name"][e], task=episodes["tavi/task"][e], source=episodes["tavi/source"][e],
            robot=episodes["tavi/robot"][e], tactile_units=episodes["tavi/tactile_units"][e],
            timestamps=cols["observation.source_time"][a:b, 0], grid_index=cols["observation.grid_index"][a:b, 0],
            hand_joints=state[:, :16].copy(), arm_pose=state[:, 16:].copy(),
            fingertips=cols["observation.fingertips"][a:b], tactile=cols["observation.tactile"][a:b],
            image=img, action=cols["action"][a:b],
            indices={k: np.asarray(v, np.int64) for k, v in json.loads(episodes["tavi/indices"][e]).items()},
            grid_length=int(episodes["tavi/grid_length"][e]), metadata=json.loads(episodes["tavi/metadata"][e]),
        ))
    return out


#: AlignedDemo attribute -> the LeRobot column it is read from (for naming the column in a problem).
_COLUMN_OF = {"state": "observation.state", "hand_joints": "observation.state", "arm_pose": "observation.state",
              "tactile": "observation.tactile", "fingertips": "observation.fingertips",
              "timestamps": "observation.source_time", "action": "action"}


def lerobot_problems(path: str | os.PathLike) -> list[str]:
    """Problems reading a LeRobot export (empty list = it reads back with finite values)."""
    try:
        demos = read_lerobot(path)
    except (DemoFormatError, ValueError) as e:
        return getattr(e, "problems", [str(e)])
    data_file = Path(path) / DATA_PATH.format(chunk_index=0, file_index=0)
    out = []
    for e, d in enumerate(demos):
        for attr in ("state", "tactile", "fingertips", "timestamps", "action"):
            v = np.asarray(getattr(d, attr))
            bad = ~np.isfinite(v.reshape(len(v), -1)).all(axis=1)
            if bad.any():
                out.append(f"{data_file}: column {_COLUMN_OF[attr]!r} contains NaN or infinite values (episode {e}, "
                           f"{int(bad.sum())} frames, first at frame {int(np.flatnonzero(bad)[0])})")
    return out


def is_lerobot(path: str | os.PathLike) -> bool:
    return (Path(path) / "meta/info.json").is_file()
