"""The run report: ``report.html`` and its figures, for a person to see what a run did and where it failed.

Sections, in the order a reader looks for them: the success table; a map of the evaluation conditions (each
placement relative to the demonstration's, marked success or failure, one panel per policy); the final frame of
every evaluation rollout beside the expert demonstration's final frame; the training curves; the OT reward of a
successful and a failed training episode; a rollout video; the run's settings as a table.
"""

from __future__ import annotations

import html
import os
from pathlib import Path

import numpy as np

from ..io import atomic_file


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    with atomic_file(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    _pyplot().close(fig)
    return path


def _plot_curves(history: list[dict], path: Path) -> Path:
    plt = _pyplot()
    ep = np.array([h["episode"] for h in history])
    rew = np.array([h["reward"] for h in history])
    suc = np.array([float(h["success"]) for h in history])
    w = max(1, min(10, len(ep)))
    kernel = np.ones(w) / w
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(ep, rew, ".", alpha=0.4, label="episode")
    if len(ep) >= w:
        ax[0].plot(ep[w - 1:], np.convolve(rew, kernel, "valid"), label=f"mean of {w}")
    ax[0].set(xlabel="training episode", ylabel="OT reward (episode sum)", title="reward")
    ax[0].legend()
    if len(ep) >= w:
        ax[1].plot(ep[w - 1:], np.convolve(suc, kernel, "valid"))
    ax[1].set(xlabel="training episode", ylabel=f"success (mean of {w})", ylim=(-0.05, 1.05),
              title="training success")
    fig.tight_layout()
    return _save(fig, path)


def _plot_reward_examples(examples: dict[str, dict], path: Path) -> Path:
    """The OT cost of a successful and a failed training episode. A cost matrix with a single expert (or episode)
    frame is drawn as the cost of each matched frame, the two episodes on one axis; a full matrix as a heat map."""
    plt = _pyplot()
    keys = [k for k in ("success", "failure") if k in examples]
    costs = {k: np.atleast_2d(np.asarray(examples[k]["cost"], dtype=float)) for k in keys}
    colours = {"success": "tab:green", "failure": "tab:red"}
    if all(min(c.shape) == 1 for c in costs.values()):
        fig, ax = plt.subplots(figsize=(6, 3.2))
        for k in keys:
            c = costs[k].reshape(-1)
            ax.plot(np.arange(1, len(c) + 1), c, "o-", color=colours[k],
                    label=f"{k} (episode {examples[k]['episode']}, reward {examples[k]['reward']:.2f})")
        n = max(len(c.reshape(-1)) for c in costs.values())
        ax.set(xlabel=f"matched episode frame (the last {n})", ylabel="cosine distance to the expert",
               title="OT cost against the expert's final frame(s)")
        ax.set_xticks(np.arange(1, n + 1))
        ax.legend(fontsize=8)
    else:
        fig, axes = plt.subplots(1, len(keys), figsize=(4.5 * len(keys), 3.4), squeeze=False)
        vmax = max(float(c.max()) for c in costs.values())
        for ax, k in zip(axes[0], keys):
            im = ax.imshow(costs[k].T, aspect="auto", cmap="viridis", vmin=0, vmax=vmax, origin="lower")
            ax.set(title=f"{k}: episode {examples[k]['episode']}, reward {examples[k]['reward']:.2f}",
                   xlabel="episode frame", ylabel="expert frame")
            fig.colorbar(im, ax=ax, label="cosine distance")
    fig.tight_layout()
    return _save(fig, path)


def _plot_condition_map(per_episode: dict[str, list[dict]], nominal: list[float] | None, path: Path) -> Path:
    """Each policy's evaluation placements relative to the demonstration's (cm), success (o) or failure (x)."""
    plt = _pyplot()
    names = [k for k, v in per_episode.items() if v]
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.4), squeeze=False, sharex=True, sharey=True)
    ref = np.asarray(nominal[:2] if nominal else [0.0, 0.0], dtype=float)
    for ax, name in zip(axes[0], names):
        rows = per_episode[name]
        xy = np.array([r["placement"][:2] for r in rows], dtype=float) - ref
        ok = np.array([bool(r["success"]) for r in rows])
        ax.scatter(100 * xy[ok, 0], 100 * xy[ok, 1], marker="o", s=50, facecolors="none", edgecolors="tab:green",
                   label="success")
        ax.scatter(100 * xy[~ok, 0], 100 * xy[~ok, 1], marker="x", s=50, color="tab:red", label="failure")
        for i, (x, y) in enumerate(100 * xy):
            ax.annotate(str(i), (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7)
        ax.plot([0], [0], "k+", ms=10, label="demo")
        ax.set(title=f"{name}: {int(ok.sum())}/{len(ok)}", xlabel="x offset (cm)")
        ax.set_aspect("equal", adjustable="box")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("y offset (cm)")
    axes[0][-1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return _save(fig, path)


def _plot_final_frames(final_frames: dict[str, list[np.ndarray]], outcomes: dict[str, list[bool]],
                       expert_final: np.ndarray | None, path: Path) -> Path:
    """One row per policy: the expert's final frame, then each evaluation rollout's, framed by its outcome."""
    plt = _pyplot()
    names = [k for k, v in final_frames.items() if v]
    cols = 1 + max(len(final_frames[k]) for k in names)
    fig, axes = plt.subplots(len(names), cols, figsize=(1.3 * cols, 1.5 * len(names)), squeeze=False)
    for r, name in enumerate(names):
        for c in range(cols):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c == 0:
                if expert_final is not None:
                    ax.imshow(expert_final)
                ax.set_title("expert", fontsize=7)
                ax.set_ylabel(name, fontsize=8)
                continue
            if c - 1 >= len(final_frames[name]):
                ax.axis("off")
                continue
            ax.imshow(final_frames[name][c - 1])
            ok = outcomes.get(name, [])[c - 1] if c - 1 < len(outcomes.get(name, [])) else None
            colour = {True: "tab:green", False: "tab:red", None: "grey"}[ok]
            for s in ax.spines.values():
                s.set_edgecolor(colour)
                s.set_linewidth(3)
            ax.set_title(f"{c - 1}: {'ok' if ok else 'fail' if ok is False else ''}", fontsize=7, color=colour)
    fig.tight_layout()
    return _save(fig, path)


def flatten_settings(d: dict, prefix: str = "") -> list[tuple[str, str]]:
    """Nested settings as ``(dotted.name, value)`` rows; lists shown comma-separated, ``None`` as "—"."""
    rows = []
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            rows += flatten_settings(v, f"{name}.")
        elif isinstance(v, (list, tuple)):
            rows.append((name, ", ".join(str(x) for x in v) if v else "—"))
        elif v is None:
            rows.append((name, "—"))
        elif isinstance(v, float):
            rows.append((name, f"{v:.6g}"))
        else:
            rows.append((name, str(v)))
    return rows


def _table(rows: list[tuple[str, str]], head: tuple[str, str] | None = None) -> str:
    esc = html.escape
    h = f"<tr><th>{esc(head[0])}</th><th>{esc(head[1])}</th></tr>" if head else ""
    return "<table>" + h + "".join(f"<tr><td>{esc(a)}</td><td>{esc(b)}</td></tr>" for a, b in rows) + "</table>"


def _ranking_html(r: dict) -> str:
    """Does the OT reward rank the training episodes' outcomes? (:func:`tavi.reward.ranking.reward_ranking`)"""
    from ..reward.ranking import RANKING_TARGET

    rows = [("success against every failure", r.get("auroc_all"), r.get("failures"))]
    if "auroc_broken" in r:
        rows += [("against the episodes that broke the object", r["auroc_broken"], r.get("broken")),
                 ("against the other failures", r["auroc_other"], r.get("failures", 0) - r.get("broken", 0))]
    cells = [(what, "—" if a is None else f"{a:.3f}", str(n)) for what, a, n in rows]
    low = [what for what, a, _ in rows if a is not None and a < RANKING_TARGET]
    esc = html.escape
    warn = (f"<p><strong>The reward ranks outcomes poorly ({esc('; '.join(low))} below {RANKING_TARGET}): the "
            "learner is rewarded for the wrong thing here, whatever it learns. Look at the final frames of the "
            "failures the reward scores high.</strong></p>") if low else ""
    body = "".join(f"<tr><td>{esc(a)}</td><td>{esc(b)}</td><td>{esc(c)}</td></tr>" for a, b, c in cells)
    return (f"<h2>Does the reward rank outcomes?</h2><p>AUROC of the training episodes' OT returns: the chance "
            f"that a successful episode's return exceeds a failed one's (1: always, 0.5: chance; "
            f"{r.get('successes', 0)} successes of {r.get('episodes', 0)} episodes).</p>{warn}"
            f"<table><tr><th>comparison</th><th>AUROC</th><th>failures</th></tr>{body}</table>")


def write_report(run_dir: str | os.PathLike, results: dict, history: list[dict], examples: dict[str, dict],
                 video: str | None = None, final_frames: dict[str, list[np.ndarray]] | None = None,
                 expert_final: np.ndarray | None = None) -> Path:
    """Write ``report.html`` (and its PNGs) into ``run_dir``; returns its path.

    Args:
        results: the run's results: ``task``; ``table`` ({policy: {successes, episodes}}); ``per_episode``
            ({policy: [{placement: [x, y, yaw], success}]}); ``nominal`` (the demonstration's placement); settings
            under ``train_config``; other scalar fields are shown as the run's summary.
        history: training episodes (``episode``, ``reward``, ``success``).
        examples: ``{"success"|"failure": {cost, episode, reward}}`` — the OT cost of one episode of each.
        video: a rollout video (a path inside ``run_dir``).
        final_frames: each policy's final frame per evaluation rollout, (H, W, 3) uint8, in evaluation order.
        expert_final: the expert demonstration's final frame.
    """
    run_dir = Path(run_dir)
    esc = html.escape
    per_episode = results.get("per_episode") or {}
    outcomes = {k: [bool(r["success"]) for r in v] for k, v in per_episode.items()}
    table = results.get("table", {})
    parts = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'><title>TAVI run report</title>",
        "<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto}td,th{padding:2px 10px;"
        "text-align:left}table{border-collapse:collapse}tr:nth-child(even){background:#f3f3f3}"
        "img{max-width:100%}</style></head><body>",
        f"<h1>TAVI — {esc(str(results.get('task', '')))}</h1>",
        "<h2>Success at the evaluation conditions</h2>",
        _table([(name, f"{v['successes']}/{v['episodes']}") for name, v in table.items()], ("policy", "successes")),
    ]
    if per_episode:
        m = _plot_condition_map(per_episode, results.get("nominal"), run_dir / "conditions.png")
        parts.append("<h2>Which conditions failed</h2><p>Evaluation placements relative to the demonstration's "
                     f"(+), numbered in evaluation order.</p><img src='{m.name}' alt='map of evaluation conditions'>")
    if final_frames:
        f = _plot_final_frames(final_frames, outcomes, expert_final, run_dir / "final_frames.png")
        parts.append("<h2>Final frames</h2><p>What the OT reward compares: the expert's final frame, then each "
                     f"evaluation rollout's (green: success, red: failure).</p>"
                     f"<img src='{f.name}' alt='final frames of the evaluation rollouts'>")
    if history:
        c = _plot_curves(history, run_dir / "curves.png")
        parts.append(f"<h2>Training</h2><img src='{c.name}' alt='reward and success curves'>")
    if isinstance(results.get("reward_ranking"), dict):
        parts.append(_ranking_html(results["reward_ranking"]))
    if examples:
        r = _plot_reward_examples(examples, run_dir / "reward_examples.png")
        parts.append(f"<h2>Reward of a successful and a failed training episode</h2>"
                     f"<img src='{r.name}' alt='OT cost of a success and a failure'>")
    if video:
        rel = os.path.relpath(video, run_dir)
        parts.append(f"<h2>Rollout</h2><video src='{esc(rel)}' controls width='384'></video>")
    summary = {k: v for k, v in results.items()
               if k not in ("table", "per_episode", "train_config", "nominal") and not isinstance(v, (dict, list))}
    parts.append("<h2>Run</h2>" + _table(flatten_settings(summary)))
    if isinstance(results.get("train_config"), dict):
        parts.append("<h2>Settings</h2>" + _table(flatten_settings(results["train_config"]), ("setting", "value")))
    parts.append("</body></html>")
    out = run_dir / "report.html"
    with atomic_file(out) as tmp:
        tmp.write_text("\n".join(parts))
    return out
