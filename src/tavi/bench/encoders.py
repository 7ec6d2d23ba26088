"""Encoder benchmarks: latency of encoding one observation on one CPU core, and the TAVI encoder's training time."""

from __future__ import annotations

import logging
import time

import numpy as np

log = logging.getLogger(__name__)


def _latency_ms(fn, x, repeats: int) -> dict[str, float]:
    for _ in range(10):
        fn(x)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(x)
        ts.append(time.perf_counter() - t0)
    ts = np.asarray(ts) * 1e3
    return {"median_ms": float(np.median(ts)), "p90_ms": float(np.percentile(ts, 90))}


def bench_encode(image_size: int = 84, repeats: int = 200, resnet: bool = True) -> dict:
    """Wall time of ``Encoder.encode`` on one raw observation (preprocessing included), torch on 1 thread, CPU."""
    import torch

    from ..encoders.encoder import TACTILE_BACKBONES, Encoder
    from ..encoders.resnet import ResNet18

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (image_size, image_size, 3), dtype=np.uint8)
    tac = rng.normal(0, 0.1, (15, 4, 4, 3)).astype(np.float32)
    out: dict = {"threads": torch.get_num_threads(), "device": "cpu", "image_size": image_size}
    enc = Encoder({"modality": "image", "backbone": "small_cnn", "image_size": image_size}).to("cpu")
    out["image_small_cnn"] = _latency_ms(enc.encode, img, repeats)
    for kind, backbone in TACTILE_BACKBONES.items():
        t = Encoder({"modality": "tactile", "backbone": backbone, "tactile_repr": kind}).to("cpu")
        out[f"tactile_{kind}"] = _latency_ms(t.encode, tac, repeats)
    if resnet:
        r = Encoder({"modality": "image", "backbone": "resnet18", "image_size": image_size},
                    backbone=ResNet18()).to("cpu")
        out["image_resnet18"] = _latency_ms(r.encode, img, max(20, repeats // 5))
    return out


def bench_train(task: str = "sponge_flipping", steps: int = 1500, demos: int = 19, threads: int = 1) -> dict:
    """Collect the task data and train the TAVI image encoder with the default settings; wall times in seconds."""
    from ..encoders.data import collect_task_demos, split_by_demo
    from ..encoders.train import TrainConfig, train_image_encoder

    t0 = time.perf_counter()
    all_demos = collect_task_demos(task, n_extra=demos, progress=False)
    t_data = time.perf_counter() - t0
    train, val = split_by_demo(all_demos, 0.1)
    enc, hist = train_image_encoder(train, TrainConfig(loss="tavi", steps=steps, threads=threads), val, task=task,
                                    progress=False)
    return {"task": task, "steps": steps, "demos": len(all_demos), "collect_s": t_data,
            "train_s": hist["seconds"], "total_s": time.perf_counter() - t0, "threads": threads}
