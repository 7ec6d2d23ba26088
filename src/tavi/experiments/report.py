"""An experiment's outputs, rebuilt from its runs' ``results.json``: ``results.csv`` (one row per run),
``table.md`` (mean ± std over seeds per row and task, the paper's number beside), ``plot.png`` (success per row
per task) and ``report.html``."""

from __future__ import annotations

import csv
import html
import io
import json
from pathlib import Path

import numpy as np

from ..io import atomic_file
from .specs import EXPERIMENTS, PAPER, RunSpec

COLUMNS = ("experiment", "task", "method", "variant", "seed", "status", "success_rate", "successes", "episodes",
           "base_success_rate", "reward_auroc", "reward_auroc_broken", "env_steps", "wall_s", "run_dir")


def collect_rows(out: Path, specs: list[RunSpec], failed: dict[str, str] | None = None) -> list[dict]:
    """One row per spec: its results where the run finished, else its status (``failed`` or ``pending``)."""
    rows = []
    for s in specs:
        row = {"experiment": s.experiment, "task": s.task, "method": s.method, "variant": s.variant, "seed": s.seed,
               "run_dir": s.run_id}
        path = out / s.run_id / "results.json"
        if path.is_file():
            try:
                r = json.loads(path.read_text())
            except json.JSONDecodeError:
                r = None
            if isinstance(r, dict) and "success_rate" in r:
                row.update(status="done", success_rate=r["success_rate"], successes=r.get("successes"),
                           episodes=r.get("episodes"), base_success_rate=r.get("base_success_rate"),
                           env_steps=r.get("env_steps"), wall_s=r.get("wall_s"))
                ranking = r.get("reward_ranking") or {}  # offline methods have no reward
                row.update(reward_auroc=ranking.get("auroc_all"), reward_auroc_broken=ranking.get("auroc_broken"))
            else:
                row["status"] = f"unreadable {path.name}"
        else:
            row["status"] = "failed" if failed and s.run_id in failed else "pending"
        rows.append(row)
    return rows


def summarise(rows: list[dict]) -> tuple[list[str], list[str], dict[tuple[str, str], list[float]]]:
    """Rows and tasks in grid order, and the successes out of 10 of every finished run per (variant, task)."""
    variants, tasks, cells = [], [], {}
    for r in rows:
        if r["variant"] not in variants:
            variants.append(r["variant"])
        if r["task"] not in tasks:
            tasks.append(r["task"])
        if r["status"] == "done":
            cells.setdefault((r["variant"], r["task"]), []).append(10.0 * float(r["success_rate"]))
    return variants, tasks, cells


def sample_std(values) -> float:
    """The sample standard deviation (n − 1 in the denominator) of ``values``; 0 for fewer than two."""
    return float(np.std(values, ddof=1)) if len(values) > 1 else 0.0


def _cell(values: list[float] | None) -> str:
    if not values:
        return "—"
    return f"{np.mean(values):.1f} ± {sample_std(values):.1f} ({len(values)})"


def markdown_table(name: str, rows: list[dict]) -> str:
    variants, tasks, cells = summarise(rows)
    paper = PAPER.get(name, {})
    head = "| | " + " | ".join(tasks) + " | average | paper average |"
    lines = [head, "|" + "---|" * (len(tasks) + 3)]
    for v in variants:
        means = [np.mean(cells[(v, t)]) for t in tasks if (v, t) in cells]
        ours = f"{np.mean(means):.2f}" if len(means) == len(tasks) else "—"
        p = [paper.get(v, {}).get(t) for t in tasks]
        p_avg = f"{np.mean(p):.2f}" if p and all(x is not None for x in p) else "—"
        row = [f"{_cell(cells.get((v, t)))} · paper {pv if pv is not None else '—'}" for t, pv in zip(tasks, p)]
        lines.append(f"| {v} | " + " | ".join(row) + f" | {ours} | {p_avg} |")
    return "\n".join(lines)


def _plot(path: Path, name: str, rows: list[dict]) -> bool:
    variants, tasks, cells = summarise(rows)
    if not cells:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(1.2 + 1.3 * len(tasks) * max(1, len(variants)) / 3, 3.2))
    width = 0.8 / max(1, len(variants))
    x = np.arange(len(tasks))
    for i, v in enumerate(variants):
        means = [np.mean(cells[(v, t)]) if (v, t) in cells else 0.0 for t in tasks]
        stds = [sample_std(cells[(v, t)]) if (v, t) in cells else 0.0 for t in tasks]
        ax.bar(x + (i - (len(variants) - 1) / 2) * width, means, width, yerr=stds, label=v, capsize=2)
    ax.set_xticks(x, [t.replace("_", " ") for t in tasks])
    ax.set_ylim(0, 10)
    ax.set_ylabel("successes of 10 (mean ± std over seeds)")
    ax.set_title(EXPERIMENTS[name].title if name in EXPERIMENTS else name)
    ax.legend(fontsize=7, ncol=min(3, len(variants)))
    fig.tight_layout()
    with atomic_file(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return True


def _html(name: str, rows: list[dict], notes: list[str], has_plot: bool, failed: dict[str, str]) -> str:
    variants, tasks, cells = summarise(rows)
    paper = PAPER.get(name, {})
    esc = html.escape
    head = "".join(f"<th>{esc(t)}</th>" for t in tasks)
    body = []
    for v in variants:
        tds = "".join(f"<td>{esc(_cell(cells.get((v, t))))}<br><small>paper {esc(str(paper.get(v, {}).get(t, '—')))}"
                      "</small></td>" for t in tasks)
        body.append(f"<tr><th>{esc(v)}</th>{tds}</tr>")
    def run_row(r: dict) -> str:
        rate = "" if r.get("success_rate") is None else f"{r['success_rate']:.2f}"
        wall = "" if r.get("wall_s") is None else str(r["wall_s"])
        link = f'<a href="{esc(r["run_dir"])}/report.html">report</a>' if r["status"] == "done" else ""
        ranks = "" if r.get("reward_auroc") is None else f"{r['reward_auroc']:.2f}" + (
            "" if r.get("reward_auroc_broken") is None else f" ({r['reward_auroc_broken']:.2f})")
        return (f"<tr><td>{esc(r['run_dir'])}</td><td>{esc(r['status'])}</td><td>{esc(rate)}</td>"
                f"<td>{esc(ranks)}</td><td>{esc(wall)}</td><td>{link}</td></tr>")

    run_rows = "".join(run_row(r) for r in rows)
    title = EXPERIMENTS[name].title if name in EXPERIMENTS else name
    notes_html = "".join(f"<li>{esc(n)}</li>" for n in notes)
    failed_html = "".join(f"<li>{esc(k)}: {esc(v)}</li>" for k, v in failed.items())
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{esc(title)}</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:70em}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:4px 8px;text-align:center}}small{{color:#666}}</style></head>
<body><h1>{esc(title)}</h1>
<p>Successes of 10 at the task's 10 evaluation conditions, mean ± sample std over seeds (number of seeds), the paper's
result below each.</p>
<table><tr><th></th>{head}</tr>{''.join(body)}</table>
{'<p><img src="plot.png" alt="success per method and task"></p>' if has_plot else ''}
{f'<h2>Notes</h2><ul>{notes_html}</ul>' if notes else ''}
{f'<h2>Failed runs</h2><ul>{failed_html}</ul>' if failed else ''}
<h2>Runs</h2><table><tr><th>run</th><th>status</th><th>success rate</th><th>reward AUROC (vs broken)</th><th>wall (s)</th><th></th></tr>{run_rows}</table>
</body></html>
"""


def write_experiment_outputs(out: Path, name: str, specs: list[RunSpec], notes: list[str],
                             failed: dict[str, str] | None = None) -> list[dict]:
    """Rewrite ``results.csv``, ``table.md``, ``plot.png`` and ``report.html`` in ``out`` from the runs so far."""
    failed = failed or {}
    rows = collect_rows(out, specs, failed)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    with atomic_file(out / "results.csv") as tmp:
        tmp.write_text(buf.getvalue())
    title = EXPERIMENTS[name].title if name in EXPERIMENTS else name
    md = f"# {title}\n\nSuccesses of 10, mean ± sample std over seeds (seeds), the paper's beside.\n\n" \
         + markdown_table(name, rows) + "\n" + "".join(f"\n* {n}" for n in notes) + ("\n" if notes else "")
    with atomic_file(out / "table.md") as tmp:
        tmp.write_text(md)
    has_plot = _plot(out / "plot.png", name, rows)
    with atomic_file(out / "report.html") as tmp:
        tmp.write_text(_html(name, rows, notes, has_plot, failed))
    return rows
