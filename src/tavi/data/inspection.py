"""Looking at a demonstration: per-stream summary (rates, durations, gaps, dropped frames) and a figure.

Gaps and dropped frames: a stream's expected period is ``1 / nominal_rate_hz`` if the file records a nominal rate,
else the median interval. An interval longer than 1.5 expected periods is a **gap**; it stands for
``round(interval / period) - 1`` **dropped** samples.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from .demo import DemoFile

log = logging.getLogger(__name__)

GAP_FACTOR = 1.5


def stream_summary(timestamps: np.ndarray, nominal_rate_hz: float = 0.0) -> dict:
    """Rate, duration, gaps and dropped samples of one stream's timestamps (s)."""
    ts = np.asarray(timestamps, dtype=np.float64)
    n = len(ts)
    out = {"samples": n, "start_s": float(ts[0]) if n else None, "duration_s": float(ts[-1] - ts[0]) if n else 0.0,
           "nominal_rate_hz": float(nominal_rate_hz) or None}
    if n < 2:
        out.update(rate_hz=None, median_interval_s=None, max_interval_s=None, gaps=0, dropped=0)
        return out
    dt = np.diff(ts)
    median = float(np.median(dt))
    period = 1.0 / nominal_rate_hz if nominal_rate_hz > 0 else median
    long = dt[dt > GAP_FACTOR * period]
    out.update(
        rate_hz=round((n - 1) / (ts[-1] - ts[0]), 3) if ts[-1] > ts[0] else None,
        median_interval_s=median,
        max_interval_s=float(dt.max()),
        gaps=int(len(long)),
        dropped=int(np.sum(np.round(long / period) - 1)) if len(long) else 0,
    )
    return out


def inspect_demo(path: str | os.PathLike) -> dict:
    """Summary of a demonstration file: attributes and, per stream, shape, units and :func:`stream_summary`."""
    with DemoFile(path) as f:
        streams = {}
        for name, info in f.streams.items():
            s = stream_summary(info.timestamps, info.nominal_rate_hz)
            s.update(shape=list(info.shape[1:]), dtype=str(info.dtype), units=info.units)
            streams[name] = s
        starts = [s["start_s"] for s in streams.values() if s["start_s"] is not None]
        ends = [s["start_s"] + s["duration_s"] for s in streams.values() if s["start_s"] is not None]
        return {
            "path": str(path), "task": f.task, "robot": f.robot, "source": f.source,
            "format_version": f.format_version, "camera": f.camera,
            "duration_s": (max(ends) - min(starts)) if starts else 0.0,
            "overlap_s": (min(ends) - max(starts)) if starts else 0.0,
            "actions": 0 if f.actions is None else int(len(f.actions)),
            "streams": streams, "problems": f.problems(),
        }


def format_summary(summary: dict) -> str:
    """Human-readable table of :func:`inspect_demo`'s summary."""
    lines = [f"{summary['path']}: task {summary['task']!r}, robot {summary['robot']!r}, source {summary['source']!r},"
             f" format v{summary['format_version']}, {summary['duration_s']:.2f} s, {summary['actions']} actions"]
    lines.append(f"  {'stream':<15}{'samples':>8}{'rate Hz':>10}{'nominal':>9}{'dur s':>8}{'max dt s':>10}"
                 f"{'gaps':>6}{'dropped':>8}  shape / units")
    for name, s in summary["streams"].items():
        rate = f"{s['rate_hz']:.2f}" if s["rate_hz"] else "-"
        nominal = f"{s['nominal_rate_hz']:.0f}" if s["nominal_rate_hz"] else "-"
        maxdt = f"{s['max_interval_s']:.4f}" if s["max_interval_s"] is not None else "-"
        lines.append(f"  {name:<15}{s['samples']:>8}{rate:>10}{nominal:>9}{s['duration_s']:>8.2f}{maxdt:>10}"
                     f"{s['gaps']:>6}{s['dropped']:>8}  {tuple(s['shape'])} {s['units']}")
    for p in summary["problems"]:
        lines.append(f"  problem: {p}")
    return "\n".join(lines)


def plot_demo(path: str | os.PathLike, out: str | os.PathLike, frames: int = 8) -> Path:
    """Figure of a demonstration: tactile (normal force per finger), hand joints, palm position over time, and a
    strip of ``frames`` camera frames. Written as PNG (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io import atomic_file

    with DemoFile(path) as f:
        t0 = min(float(i.timestamps[0]) for i in f.streams.values() if len(i.timestamps))
        panels = [n for n in ("tactile", "hand_joints", "arm_pose") if n in f.streams]
        has_image = "image" in f.streams and f.streams["image"].shape[0] > 0
        fig = plt.figure(figsize=(11, 2.3 * len(panels) + (2.0 if has_image else 0)), dpi=90)
        rows = len(panels) + (1 if has_image else 0)
        heights = [1.0] * len(panels) + ([0.9] if has_image else [])
        grid = fig.add_gridspec(rows, 1, height_ratios=heights, hspace=0.45)
        for r, name in enumerate(panels):
            ax = fig.add_subplot(grid[r])
            info = f.streams[name]
            t = info.timestamps - t0
            data = f.read(name)
            if name == "tactile":  # sum of normal (z) readings per finger: thumb 0-2, index 3-6, ...
                z = data[..., 2].reshape(len(data), 15, -1).sum(-1)
                for label, pads in (("thumb", slice(0, 3)), ("index", slice(3, 7)), ("middle", slice(7, 11)),
                                    ("ring", slice(11, 15))):
                    ax.plot(t, z[:, pads].sum(1), label=label, lw=1)
                ax.set_ylabel(f"normal [{info.units}]")
                ax.set_title("tactile: summed normal reading per finger", fontsize=9)
            elif name == "hand_joints":
                ax.plot(t, data, lw=0.8)
                ax.set_ylabel("rad")
                ax.set_title("hand joint angles (16)", fontsize=9)
            else:
                for i, label in enumerate("xyz"):
                    ax.plot(t, data[:, i], label=label, lw=1)
                ax.set_ylabel("m")
                ax.set_title("palm position", fontsize=9)
            ax.legend(fontsize=7, loc="upper right", ncol=4) if name != "hand_joints" else None
            ax.tick_params(labelsize=7)
            ax.set_xlabel("time [s]", fontsize=7)
        if has_image:
            info = f.streams["image"]
            n = info.shape[0]
            pick = np.unique(np.linspace(0, n - 1, min(frames, n)).round().astype(int))
            imgs = f.read("image", pick)
            sub = grid[rows - 1].subgridspec(1, len(pick), wspace=0.05)
            for i, (k, img) in enumerate(zip(pick, imgs)):
                ax = fig.add_subplot(sub[i])
                ax.imshow(img)
                ax.set_axis_off()
                ax.set_title(f"{info.timestamps[k] - t0:.2f} s", fontsize=7)
        fig.suptitle(f"{Path(path).name}: {f.task} ({f.source})", fontsize=10)
        fig.subplots_adjust(top=0.93, bottom=0.03, left=0.07, right=0.98)
    out = Path(out)
    with atomic_file(out, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    log.info("wrote %s", out)
    return out
