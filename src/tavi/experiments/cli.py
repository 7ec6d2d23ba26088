"""``tavi experiment NAME``: a thin wrapper over :func:`tavi.experiments.run_experiment`."""

from __future__ import annotations

import json

from .. import argtypes as at
from .specs import EXPERIMENTS

#: ``tavi.learner.config.LEARNER_NAMES`` and ``tavi.tasks.VARIATIONS``, spelled out so that building the command
#: line imports no simulation (a test checks they agree).
LEARNERS = ("drqv2", "held_offset", "two_level", "touch_offset", "held_touch")
VARIATIONS = ("full", "physics")


def cmd_experiment(args) -> int:
    from .grid import run_experiment

    tasks = tuple(t for t in args.tasks.split(",") if t) if args.tasks else None
    given = {k: getattr(args, k) for k in ("learner", "variation") if getattr(args, k)}
    if args.methods:
        given["methods"] = tuple(m for m in args.methods.split(",") if m)
    res = run_experiment(args.name, args.out or f"runs/experiments/{args.name}", tasks=tasks, seeds=args.seeds,
                         first_seed=args.first_seed, quick=args.quick, address=args.address, workers=args.workers,
                         backend="local" if args.local else "ray", pretrained_weights=args.pretrained_weights,
                         progress=not args.no_progress, **given)
    print(json.dumps(res.to_dict(), indent=None if args.json else 2))
    return 1 if res.failed else 0


def add_experiment_commands(sub) -> None:
    p = sub.add_parser("experiment", help="run one of the paper's experiments as a grid of runs (Ray)",
                       description="Runs every (task, method or variant, seed) of the experiment as one Ray task in "
                                   "OUT/TASK/VARIANT/seed_S; runs with a results.json are skipped, so a killed "
                                   "experiment resumes. Writes OUT/results.csv, table.md, plot.png, report.html.")
    p.add_argument("name", choices=tuple(EXPERIMENTS), help="table1 | encoders | frames | camera | objects")
    p.add_argument("--tasks", help="comma-separated tasks (default: the paper's tasks of the experiment that exist)")
    p.add_argument("--methods", help="table1: comma-separated methods to run (default: all six); the others can run "
                                     "later into the same --out, the finished runs are skipped")
    p.add_argument("--seeds", type=at.int_at_least(1), default=3, help="N seeds per cell (default: %(default)s)")
    p.add_argument("--first-seed", type=at.int_at_least(0), default=0,
                   help="the cells' seeds are FIRST..FIRST+N-1 (default: %(default)s; e.g. seeds not used for tuning)")
    p.add_argument("--out", help="output directory (default: runs/experiments/NAME)")
    p.add_argument("--address", help="a Ray cluster to join (HEAD:6379); default: a local Ray instance")
    p.add_argument("--workers", type=at.int_at_least(1), help="local Ray: CPUs to use (default: all)")
    p.add_argument("--local", action="store_true", help="run in this process, one run after another (no Ray)")
    p.add_argument("--quick", action="store_true", help="every run at its --quick size")
    p.add_argument("--pretrained-weights", help="encoders: ImageNet ResNet-18 state_dict for the 'pretrained' row")
    p.add_argument("--learner", choices=LEARNERS,
                   help="the online methods' learner (table1's default: touch_offset, one whose policy feels; the "
                        "held-offset learner alone ignores the policy inputs, so AVI would equal TAVI; the other "
                        "experiments' default: tavi run's)")
    p.add_argument("--variation", choices=VARIATIONS,
                   help="the hidden-physics regime (table1's default: physics, the paper-like one; the other "
                        "experiments' default: tavi run's, full)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary on one line")
    p.set_defaults(func=cmd_experiment)
