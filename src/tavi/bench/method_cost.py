"""The cost of one run per Table I method on one task: demo / encoder / training / evaluation, and what a grid costs.

    python -m tavi.bench.method_cost --task peg_insertion --out DIR [--quick] [--methods tavi,bet] [--seed 0]
        [--json]

Each method is run as ``tavi experiment table1`` runs it (:func:`tavi.experiments.grid.run_spec`: the table's
learner and regime, ``tdex``/``bet`` offline) but standalone, training its own image encoder (a grid trains one per
task and seed and shares it), one after another in this process, each into
``DIR/METHOD``; a method whose ``results.json`` is already there is read, not run again (so a killed benchmark
resumes). From each run's ``results.json``: ``demo_s`` (recording the demos), ``encoder_s`` (the image encoder),
``train_s`` (online training; ``fit_s`` for the offline baselines), ``eval_s`` (the evaluation at the 10
conditions, and for the online methods also the open-loop base's), ``wall_s``; and the run's CPU seconds (all
threads of this process, ``DIR/METHOD/cost.json``), a figure that depends much less on other jobs sharing the cores
than the wall times do. It writes ``DIR/method_cost.json``
and ``DIR/method_cost.md`` (the table) and prints the table, the machine's load average before and after, and
the sum over the methods: one seed of Table I on one task run one after another.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from tavi.io import atomic_file

STAGES = ("demo_s", "encoder_s", "train_s", "eval_s")
#: Beside each run's results.json: the CPU seconds of the run (all threads of this process) and the load after it.
COST = "cost.json"


def _row(method: str, res: dict, measured: bool) -> dict:
    train = res.get("train_s", res.get("fit_s"))
    row = {"method": method, "wall_s": res.get("wall_s"), "demo_s": res.get("demo_s"),
           "encoder_s": res.get("encoder_s"), "train_s": train, "eval_s": res.get("eval_s"),
           "successes": res.get("successes"), "episodes": res.get("episodes"), "measured_now": measured}
    known = [row[k] for k in STAGES if row[k] is not None]
    row["other_s"] = None if row["wall_s"] is None else round(row["wall_s"] - sum(known), 1)
    return row


def method_cost(task: str, out: str | os.PathLike, quick: bool = False, methods: tuple[str, ...] | None = None,
                seed: int = 0) -> dict:
    """Run (or read) one run per method; returns ``{"rows": [...], "total_s": ..., "load": ..., ...}``."""
    from tavi.experiments.grid import RESULTS, run_spec
    from tavi.experiments.specs import TABLE1_METHODS, RunSpec, grid

    out = Path(out)
    specs = {s.method: s for s in grid("table1", (task,), 1)[0]}
    methods = tuple(methods or TABLE1_METHODS)
    unknown = [m for m in methods if m not in specs]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; Table I's: {', '.join(TABLE1_METHODS)}")
    load0 = os.getloadavg()
    rows = []
    for m in methods:
        spec: RunSpec = specs[m]
        spec = RunSpec(spec.experiment, spec.task, spec.method, spec.variant, seed, spec.options)
        run_dir = out / m
        measured = not (run_dir / RESULTS).is_file()
        if measured:
            if run_dir.exists():  # a run cut off mid-way: again from scratch
                import shutil

                if any(run_dir.iterdir()) and not (run_dir / "encoders").is_dir():
                    raise ValueError(f"{run_dir}: not a run of this benchmark (no encoders/); remove it or choose "
                                     "another --out")
                shutil.rmtree(run_dir)
            run_dir.mkdir(parents=True)
            t, cpu = time.perf_counter(), time.process_time()
            run_spec(spec, run_dir, quick)
            cost = {"cpu_s": round(time.process_time() - cpu, 1), "load_after": round(os.getloadavg()[0], 2)}
            with atomic_file(run_dir / COST) as tmp:
                tmp.write_text(json.dumps(cost) + "\n")
            print(f"{m}: {time.perf_counter() - t:.0f} s, {cost['cpu_s']:.0f} CPU s (load {cost['load_after']})",
                  file=sys.stderr)
        row = _row(m, json.loads((run_dir / RESULTS).read_text()), measured)
        cost_file = run_dir / COST
        row.update(json.loads(cost_file.read_text()) if cost_file.is_file() else {"cpu_s": None, "load_after": None})
        rows.append(row)
    total = round(sum(r["wall_s"] for r in rows), 1)
    res = {"task": task, "quick": quick, "seed": seed, "rows": rows, "total_s": total,
           "load_before": [round(v, 2) for v in load0], "load_after": [round(v, 2) for v in os.getloadavg()],
           "cpus": os.cpu_count(), "machine": f"{platform.processor() or platform.machine()}, {platform.system()}",
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    out.mkdir(parents=True, exist_ok=True)
    with atomic_file(out / "method_cost.json") as tmp:
        tmp.write_text(json.dumps(res, indent=2) + "\n")
    with atomic_file(out / "method_cost.md") as tmp:
        tmp.write_text(table(res) + "\n")
    return res


def table(res: dict) -> str:
    """The markdown table of a :func:`method_cost` result."""
    def f(v):
        return "—" if v is None else f"{v:.0f}"
    lines = [f"| method ({res['task']}{', --quick' if res['quick'] else ''}) | total (s) | demos (s) | encoder (s) | "
             "training / fit (s) | evaluation (s) | other (s) | CPU (s) | load after | successes |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        load = "—" if r.get("load_after") is None else f"{r['load_after']:.1f}"
        lines.append(f"| {r['method']} | {f(r['wall_s'])} | {f(r['demo_s'])} | {f(r['encoder_s'])} | "
                     f"{f(r['train_s'])} | {f(r['eval_s'])} | {f(r['other_s'])} | {f(r.get('cpu_s'))} | {load} | "
                     f"{r['successes']}/{r['episodes']} |")
    cpu = [r.get("cpu_s") for r in res["rows"]]
    total_cpu = f(sum(cpu)) if all(c is not None for c in cpu) else "—"
    lines.append(f"| **all {len(res['rows'])}, one after another** | **{f(res['total_s'])}** | | | | | | "
                 f"**{total_cpu}** | | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tavi.bench.method_cost", description=__doc__.splitlines()[0])
    p.add_argument("--task", default="peg_insertion")
    p.add_argument("--out", required=True, help="directory of the runs and the table")
    p.add_argument("--quick", action="store_true", help="every run at its --quick size")
    p.add_argument("--methods", help="comma-separated (default: Table I's six)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    methods = tuple(m for m in args.methods.split(",") if m) if args.methods else None
    try:
        res = method_cost(args.task, args.out, args.quick, methods, args.seed)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(res) if args.json else table(res))
    print(f"load average before {res['load_before']}, after {res['load_after']}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
