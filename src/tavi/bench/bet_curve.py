"""BC-BeT's training cost and held-out loss curve: how many steps BeT needs (not a success-rate measurement).

    python -m tavi.bench.bet_curve --task T --encoder IMAGE_ENCODER.pt --cache DEMO_CACHE_DIR [--steps 2000]
        [--every 100] [--val-demos 2] [--seed 0] [--json]

On the task's demos (the expert demo + 19 scripted, read from a ``run_baseline`` run's demo cache, e.g.
``RUN/encoders/TASK/cache``) and a frozen image encoder, it times the stages of a BeT fit — feature extraction,
k-means bins, a training step — and trains BeT (:class:`tavi.baselines.bet.BeTConfig` defaults, the 64 bins of all
demos) on all demos but the last ``val_demos``, logging every ``every`` steps the training loss and the loss on
the held-out demos' windows (focal + offset weight × offset MSE, dropout off, all windows), and the fraction of
held-out frames whose most likely bin is the true action's. It prints the curve and the first logged step whose
held-out loss is within 5 % of the curve's best.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch


def bet_curve(task: str, encoder: str, cache: str, steps: int = 2000, every: int = 100, val_demos: int = 2,
              seed: int = 0) -> dict:
    from tavi.baselines.bet import BeTConfig, BeTModel, _stats, bet_loss, kmeans_bins, window_indices
    from tavi.baselines.features import ObservationFeatures
    from tavi.encoders.cli import load_or_collect_demos
    from tavi.encoders.encoder import load_encoder

    torch.set_num_threads(1)
    demos = load_or_collect_demos(task, 19, seed, Path(cache), progress=False)
    cfg = BeTConfig(steps=steps, seed=seed)
    t = time.perf_counter()
    feats = ObservationFeatures(load_encoder(encoder), None, cfg.modalities)
    blocks = feats.demo_blocks(demos)
    t_feat = time.perf_counter() - t
    obs = np.concatenate([blocks[m] for m in cfg.modalities], -1).astype(np.float32)
    act = np.concatenate([d.action for d in demos]).astype(np.float32)
    lengths = [len(d) for d in demos]
    n_train = sum(lengths[:-val_demos])
    t = time.perf_counter()
    obs_stats, act_stats = _stats(obs[:n_train]), _stats(act[:n_train])
    x = np.clip((obs - obs_stats[0]) / obs_stats[1], -10, 10).astype(np.float32)
    a = ((act - act_stats[0]) / act_stats[1]).astype(np.float32)
    centres = torch.from_numpy(kmeans_bins(a[:n_train], cfg.n_bins, cfg.kmeans_iters, seed))
    t_kmeans = time.perf_counter() - t
    idx = window_indices(lengths, cfg.window)
    train_idx, val_idx = idx[:n_train], torch.from_numpy(idx[n_train:])
    xt, at = torch.from_numpy(x), torch.from_numpy(a)
    torch.manual_seed(seed)
    model = BeTModel(x.shape[1], a.shape[1], cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, betas=(0.9, 0.95))
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps, eta_min=cfg.lr * 0.1)
    rng = np.random.default_rng(seed)
    curve = []
    t_train = 0.0
    for step in range(steps + 1):
        if step % every == 0 or step == steps:
            model.eval()
            with torch.no_grad():
                val, _ = bet_loss(model, xt[val_idx], at[val_idx], centres, cfg.focal_gamma, cfg.offset_weight)
                logits, _ = model(xt[val_idx])
                true = torch.cdist(at[val_idx].reshape(-1, a.shape[1]), centres).argmin(1)
                top1 = float((logits.reshape(-1, cfg.n_bins).argmax(1) == true).float().mean())
            curve.append({"step": step, "train_loss": None if step == 0 else round(float(loss.detach()), 4),
                          "val_loss": round(float(val), 4), "val_bin_top1": round(top1, 3)})
            model.train()
        if step == steps:
            break
        t = time.perf_counter()
        w = torch.from_numpy(train_idx[rng.integers(0, len(train_idx), cfg.batch_size)])
        loss, _ = bet_loss(model, xt[w], at[w], centres, cfg.focal_gamma, cfg.offset_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        t_train += time.perf_counter() - t
    best = min(c["val_loss"] for c in curve)
    within = next(c["step"] for c in curve if c["val_loss"] <= 1.05 * best)
    return {"task": task, "frames": int(len(x)), "train_frames": int(n_train), "steps": steps,
            "features_s": round(t_feat, 2), "kmeans_s": round(t_kmeans, 2),
            "step_ms": round(1000 * t_train / steps, 1), "best_val_loss": best, "first_within_5pct_of_best": within,
            "curve": curve}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tavi.bench.bet_curve", description=__doc__.splitlines()[0])
    p.add_argument("--task", required=True)
    p.add_argument("--encoder", required=True, help="a TAVI image encoder file")
    p.add_argument("--cache", required=True, help="the demo cache directory of a run_baseline run")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--every", type=int, default=100)
    p.add_argument("--val-demos", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    res = bet_curve(args.task, args.encoder, args.cache, args.steps, args.every, args.val_demos, args.seed)
    if args.json:
        print(json.dumps(res))
    else:
        for c in res["curve"]:
            print(c)
        print(json.dumps({k: v for k, v in res.items() if k != "curve"}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
