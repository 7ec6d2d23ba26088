"""The run report: ``report.html`` with the success table, training curves, reward matrices and a video."""

from __future__ import annotations

import html
import os
from pathlib import Path

import numpy as np


def _plot_curves(history: list[dict], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = np.array([h["episode"] for h in history])
    rew = np.array([h["reward"] for h in history])
    suc = np.array([float(h["success"]) for h in history])
    w = max(1, min(10, len(ep)))
    kernel = np.ones(w) / w
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(ep, rew, ".", alpha=0.4, label="episode")
    if len(ep) >= w:
        ax[0].plot(ep[w - 1:], np.convolve(rew, kernel, "valid"), label=f"mean of {w}")
    ax[0].set(xlabel="episode", ylabel="OT reward (sum)", title="reward")
    ax[0].legend()
    if len(ep) >= w:
        ax[1].plot(ep[w - 1:], np.convolve(suc, kernel, "valid"))
    ax[1].set(xlabel="episode", ylabel=f"success (mean of {w})", ylim=(-0.05, 1.05), title="training success")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _plot_matrices(examples: dict[str, dict], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in ("success", "failure") if k in examples]
    fig, axes = plt.subplots(1, max(1, len(keys)), figsize=(4 * max(1, len(keys)), 3.2), squeeze=False)
    vmax = max([1e-6] + [float(np.max(examples[k]["cost"])) for k in keys])  # one colour scale for both
    for ax, k in zip(axes[0], keys):
        c = np.asarray(examples[k]["cost"])
        im = ax.imshow(c.T, aspect="auto", cmap="viridis", vmin=0, vmax=vmax)
        ax.set(title=f"{k}: episode {examples[k]['episode']}, mean cost {c.mean():.3f}",
               xlabel="matched episode frame", ylabel="expert frame")
        fig.colorbar(im, ax=ax, label="cosine distance")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_report(run_dir: str | os.PathLike, results: dict, history: list[dict], examples: dict[str, dict],
                 video: str | None = None) -> Path:
    """Write ``report.html`` (and its PNGs) into ``run_dir``; returns its path."""
    run_dir = Path(run_dir)
    curves = _plot_curves(history, run_dir / "curves.png") if history else None
    mats = _plot_matrices(examples, run_dir / "cost_matrices.png") if examples else None
    rows = "".join(
        f"<tr><td>{html.escape(name)}</td><td>{v['successes']}/{v['episodes']}</td></tr>"
        for name, v in results.get("table", {}).items())
    meta = "".join(f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(str(v))}</td></tr>"
                   for k, v in results.items() if k != "table")
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>TAVI run report</title>",
        "<style>body{font-family:sans-serif;max-width:960px;margin:2em auto}td{padding:2px 10px}"
        "table{border-collapse:collapse}tr:nth-child(even){background:#f3f3f3}</style></head><body>",
        f"<h1>TAVI — {html.escape(str(results.get('task', '')))}</h1>",
        "<h2>Success at the 10 evaluation placements</h2>",
        f"<table><tr><th>policy</th><th>successes</th></tr>{rows}</table>",
        f"<h2>Run</h2><table>{meta}</table>",
    ]
    if curves:
        parts.append(f"<h2>Training</h2><img src='{curves.name}' alt='reward and success curves'>")
    if mats:
        parts.append("<h2>Reward: cost matrices of a success and a failure</h2>"
                     f"<img src='{mats.name}' alt='cost matrices'>")
    if video:
        rel = os.path.relpath(video, run_dir)
        parts.append(f"<h2>Rollout</h2><video src='{html.escape(rel)}' controls width='384'></video>")
    parts.append("</body></html>")
    out = run_dir / "report.html"
    tmp = run_dir / ".report.html.tmp"
    tmp.write_text("\n".join(parts))
    os.replace(tmp, out)
    return out
