"""Preprocessing speed: synthesise a long multi-rate recording, then time ``tavi data preprocess`` on it.

The synthetic recording has the simulator's default rates (camera 30 Hz, tactile 100 Hz, hand joints 300 Hz, arm
100 Hz, commands 10 Hz) with ±1 ms timestamp jitter, smooth joint and palm motion broken by still pauses (so the
still-step rule has work to do), sparse tactile contacts and gradient images. Writing it is not timed; the timed
part is the whole :func:`tavi.data.preprocess.preprocess` (open, check, align, FK, drop, write the output).
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from ..data.demo import Demo, Stream, save_demo
from ..data.preprocess import PreprocessConfig, preprocess

RATES = {"image": 30.0, "tactile": 100.0, "hand_joints": 300.0, "arm_pose": 100.0, "commands": 10.0}


def _times(rate: float, duration: float, rng: np.random.Generator) -> np.ndarray:
    t = np.arange(int(duration * rate) + 1) / rate
    t[1:] += rng.uniform(-1e-3, 1e-3, len(t) - 1)  # jitter; periods >= 3.3 ms keep the order
    return t


def _motion(t: np.ndarray, dims: int, rng: np.random.Generator, amp: float) -> np.ndarray:
    """Smooth random motion of ``dims`` channels that stands still during every other 3 s window."""
    knots = np.arange(0.0, t[-1] + 3.0, 1.0)
    values = np.cumsum(rng.normal(0, amp, (len(knots), dims)), axis=0)
    still = (knots // 3).astype(int) % 2 == 1
    for i in range(1, len(knots)):
        if still[i]:
            values[i] = values[i - 1]
    return np.stack([np.interp(t, knots, values[:, d]) for d in range(dims)], axis=1)


def synthetic_demo(duration_s: float = 120.0, image_size: int = 84, seed: int = 0) -> Demo:
    """A multi-rate recording of ``duration_s`` seconds at the default rates."""
    rng = np.random.default_rng(seed)
    ts = {k: _times(r, duration_s, rng) for k, r in RATES.items()}
    home = np.linspace(0.2, 1.0, 16)

    def joints(t: np.ndarray) -> np.ndarray:  # the same trajectory whatever the sample times
        return (home + _motion(t, 16, np.random.default_rng(seed + 1), 0.15)).astype(np.float32)

    def palm(t: np.ndarray) -> np.ndarray:
        pos = [0.05, 0.0, 0.2] + _motion(t, 3, np.random.default_rng(seed + 2), 0.03)
        return np.concatenate([pos, np.tile([1.0, 0, 0, 0], (len(t), 1))], axis=1).astype(np.float32)

    n_img = len(ts["image"])
    yy, xx = np.mgrid[0:image_size, 0:image_size]
    base = ((xx + yy) * (255.0 / (2 * image_size))).astype(np.uint8)
    shift = (np.arange(n_img) % image_size).astype(np.uint8)
    image = np.repeat(((base[None] + shift[:, None, None]) % 255).astype(np.uint8)[..., None], 3, axis=3)
    tactile = np.zeros((len(ts["tactile"]), 15, 4, 4, 3), np.float32)
    contact = rng.random(len(tactile)) < 0.3
    tactile[contact, rng.integers(0, 15), :, :, 2] = rng.uniform(0, 5, (int(contact.sum()), 1, 1)).astype(np.float32)
    cmd = ts["commands"]
    actions = np.concatenate([joints(cmd), palm(cmd)], axis=1)
    streams = {
        "image": Stream(image, ts["image"], "rgb", "synthetic", RATES["image"]),
        "tactile": Stream(tactile, ts["tactile"], "N", "synthetic", RATES["tactile"]),
        "hand_joints": Stream(joints(ts["hand_joints"]), ts["hand_joints"], "rad", "synthetic", RATES["hand_joints"]),
        "arm_pose": Stream(palm(ts["arm_pose"]), ts["arm_pose"], "m, quaternion wxyz", "synthetic", RATES["arm_pose"]),
        "hand_commanded": Stream(actions[:, :16].copy(), cmd, "rad", "synthetic", RATES["commands"]),
        "arm_commanded": Stream(actions[:, 16:].copy(), cmd, "m, quaternion wxyz", "synthetic", RATES["commands"]),
    }
    return Demo(task="synthetic", streams=streams, actions=actions, action_timestamps=cmd.copy(),
                metadata={"synthetic": True, "duration_s": duration_s})


def bench_preprocess(duration_s: float = 120.0, image_size: int = 84, repeats: int = 3, seed: int = 0) -> dict:
    """Best-of-``repeats`` wall time of preprocessing one synthetic ``duration_s`` recording."""
    with tempfile.TemporaryDirectory(prefix="tavi-bench-") as tmp:
        t0 = time.perf_counter()
        demo = synthetic_demo(duration_s, image_size, seed)
        path = save_demo(demo, Path(tmp) / "long.h5")
        synth_s = time.perf_counter() - t0
        times, summary = [], {}
        for r in range(repeats):
            out = Path(tmp) / f"aligned_{r}.h5"
            t0 = time.perf_counter()
            summary = preprocess(path, out, PreprocessConfig())
            times.append(time.perf_counter() - t0)
        size_mb = os.path.getsize(path) / 2**20
    return {
        "duration_s": duration_s,
        "image_size": image_size,
        "samples": {k: len(s) for k, s in demo.streams.items()},
        "input_mb": round(size_mb, 1),
        "grid_steps": summary["grid_per_demo"]["long"],
        "kept_steps": summary["kept_per_demo"]["long"],
        "preprocess_s_best": round(min(times), 3),
        "preprocess_s_all": [round(t, 3) for t in times],
        "synthesise_and_write_s": round(synth_s, 2),
        "machine": f"{platform.machine()} python {platform.python_version()}, {os.cpu_count()} cpus",
    }
