"""New objects (paper §IV-F, issue 14 §3): on each object of a task, the open-loop replay of the ORIGINAL object's
expert demonstration (what TAVI starts from on a new object) and the privileged expert adapted to the object, on
the regime's 10 evaluation conditions; and the object's own expert demonstration at the nominal condition.

    MUJOCO_GL=egl PYTHONPATH=src nice -n 10 python -m tavi.bench.object_bars --task peg_insertion
    MUJOCO_GL=egl PYTHONPATH=src nice -n 10 python -m tavi.bench.object_bars --task bowl_unstacking --objects wide

Outcome strings: ``S`` success, ``B`` broken, ``-`` any other failure.
"""

from __future__ import annotations

import argparse
import json
import logging
import time

import numpy as np

from .task_bars import _outcomes


def object_bars(task: str, obj: str, variation: str = "full", demo_seed: int = 0) -> dict:
    """On object ``obj`` of ``task`` in the ``variation`` regime: the replay of the original object's nominal
    demonstration (recorded at seed ``demo_seed``) and the privileged expert on the 10 evaluation conditions
    (seed 0), and the object's own demonstration (the scripted expert at the nominal placement and the object's
    nominal physics)."""
    from ..envs import TaviEnv
    from ..evaluation import ExpertPolicy, OpenLoopPolicy, evaluate, run_episode
    from ..tasks import make_task
    from ..tasks.touch import PrivilegedExpertPolicy

    t0 = time.perf_counter()
    original = TaviEnv(make_task(task, variation=variation), render_image=False)
    try:
        demo = run_episode(original, ExpertPolicy(original.task), placement=original.config.nominal, seed=demo_seed,
                           record=True)
    finally:
        original.close()
    env = TaviEnv(make_task(task, variation=variation, object=obj), render_image=False)
    try:
        own = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=demo_seed)
        e, _ = evaluate(env, PrivilegedExpertPolicy(env), placements="eval", seed=0)
        r, _ = evaluate(env, OpenLoopPolicy(np.asarray(demo.actions)), placements="eval", seed=0)
    finally:
        env.close()
    return {"task": task, "object": obj, "variation": variation, "original_demo_success": bool(demo.success),
            "own_demo_success": bool(own.success), "expert": e.successes, "expert_outcomes": _outcomes(e),
            "replay": r.successes, "replay_outcomes": _outcomes(r), "wall_s": round(time.perf_counter() - t0, 1)}


def main(argv: list[str] | None = None) -> int:
    from ..tasks import object_names

    p = argparse.ArgumentParser(prog="python -m tavi.bench.object_bars", description=__doc__.split("\n\n")[0])
    p.add_argument("--task", required=True, choices=("peg_insertion", "bowl_unstacking"))
    p.add_argument("--objects", help="comma-separated objects (default: all of the task's)")
    p.add_argument("--variation", choices=("full", "physics"), default="full")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    objs = args.objects.split(",") if args.objects else list(object_names(args.task))
    for o in objs:
        print(json.dumps(object_bars(args.task, o, args.variation)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
