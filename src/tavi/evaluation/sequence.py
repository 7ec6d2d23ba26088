"""``tavi sequence``: policies trained separately on the sequence's tasks, run one after another on one table,
zero-shot (paper §IV-G), at the tasks' evaluation conditions.

Condition ``i`` of a sequence is evaluation condition ``i`` of every stage's task (placement and hidden physics, in
the stage's variation regime); each stage counts as a success by its task's own success test at its last step, and
the sequence when every stage succeeded (all in a row). The scene: :class:`tavi.envs.sequence.SequenceEnv`.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..envs.rollout import OpenLoopPolicy, Policy
from ..envs.sequence import DEFAULT_SEQUENCE, SequenceEnv
from ..io import InputError
from ..tasks import TASK_NAMES

log = logging.getLogger(__name__)

#: Stand-ins for a trained run, per stage: the open-loop replay of the task's nominal demonstration, or the scripted
#: expert told the stage's hidden physics (privileged: an upper bound).
STAND_INS = ("openloop", "expert")
RESULTS = "results.json"
REPORT = "report.md"
VIDEO = "sequence_00.mp4"


@dataclass
class StagePolicy:
    """A stage's policy: what was asked for (``spec``), the policy, and the variation regime of its conditions."""

    spec: str
    policy: Policy | None  # None for the privileged expert until the env exists
    variation: str
    image_size: int | None = None  # a trained run's camera size


class StageView:
    """What :class:`tavi.tasks.touch.PrivilegedExpertPolicy` reads of an env (``task``, ``condition``), for one
    stage of a :class:`SequenceEnv`."""

    def __init__(self, env: SequenceEnv, k: int):
        self.env, self.task = env, env.stations[k].task

    @property
    def condition(self):
        return self.env.condition


def _run_dir(spec: str) -> Path:
    """A training run directory, or a ``tavi run`` output directory (its ``train/``)."""
    p = Path(spec)
    if not p.is_dir():
        raise InputError(f"--policies {spec}: not {' or '.join(STAND_INS)} and not a directory (a training run, or "
                         "a tavi run output directory)")
    if not (p / "policy.pt").is_file() and (p / "train" / "policy.pt").is_file():
        return p / "train"
    return p


def load_stage_policies(specs: list[str], tasks: list[str], variation: str | None = None,
                        demo_seed: int = 0) -> list[StagePolicy]:
    """One policy per stage: ``openloop``, ``expert`` or a run directory trained on that stage's task. Refuses
    (:class:`InputError`, one line) a wrong count, an unknown task, a missing run, a run of another task and runs
    with different camera sizes; checked before any episode runs. ``variation``: every stage's regime (default:
    a trained run's own, ``full`` for the stand-ins)."""
    from ..learner.policy import load_policy
    from ..pipeline import demo_actions

    if len(specs) != len(tasks):
        raise InputError(f"--policies: {len(specs)} given for {len(tasks)} tasks ({', '.join(tasks)}): give one per "
                         "task, in order")
    for t in tasks:
        if t not in TASK_NAMES:
            raise InputError(f"--tasks {t}: unknown task (one of {', '.join(TASK_NAMES)})")
        if tasks.count(t) > 1:
            raise InputError(f"--tasks: {t} appears {tasks.count(t)} times (one station per task)")
    out = []
    for k, (spec, task) in enumerate(zip(specs, tasks)):
        if spec == "openloop":
            out.append(StagePolicy(spec, OpenLoopPolicy(demo_actions(task, seed=demo_seed)), variation or "full"))
        elif spec == "expert":
            out.append(StagePolicy(spec, None, variation or "full"))
        else:
            run = _run_dir(spec)
            pol = load_policy(run)
            if pol.task != task:
                raise InputError(f"--policies {spec}: trained on {pol.task!r}, but stage {k + 1} is {task!r}")
            out.append(StagePolicy(spec, pol, variation or pol.variation, pol.image_size))
    sizes = {p.image_size for p in out if p.image_size is not None}
    if len(sizes) > 1:
        raise InputError(f"--policies: the runs' camera sizes differ ({', '.join(map(str, sorted(sizes)))} px); "
                         "one sequence renders one size")
    return out


def run_sequence(env: SequenceEnv, policies: list[Policy], conditions, seed: int = 0,
                 video: bool = False) -> dict:
    """One sequence: reset at ``conditions`` (one per stage, task frames), then each stage's policy for its task's
    episode length. Returns per-stage rows (task, placement, physics, success at the stage's end, broken, still a
    success at the sequence's end), ``all_in_a_row`` and, with ``video``, the rendered ``frames``."""
    env.reset(seed=seed, options={"conditions": list(conditions)})
    frames, stages = [], []
    for k, (station, policy) in enumerate(zip(env.stations, policies)):
        obs, info = env.begin_stage(k)
        policy.reset(info["placement"])
        if video:
            frames.append(env.render())
        for step in range(station.config.episode_length):
            obs, _, _, _, info = env.step(policy.act(obs, step))
            if video:
                frames.append(env.render())
        c = env.condition
        f = c.physics
        stages.append({
            "task": station.task.name,
            "policy": getattr(policy, "name", type(policy).__name__),
            "placement": [c.placement.x, c.placement.y, c.placement.yaw],
            "physics": None if f is None else {"mass": f.mass, "friction": f.friction,
                                               "break_force": f.break_force if np.isfinite(f.break_force) else None},
            "success": bool(info["success"]),
            "broken": bool(info["broken"]),
        })
        log.info("sequence stage %d (%s): %s", k + 1, station.task.name, "success" if info["success"] else "failure")
    for row, station in zip(stages, env.stations):  # did a later stage undo an earlier one?
        row["success_at_end"] = bool(row["success"] and not row["broken"] and station.success(env.data))
    out = {"stages": stages, "all_in_a_row": all(r["success"] for r in stages)}
    if video:
        out["frames"] = frames
    return out


def evaluate_sequence(
    policies: list[str],
    tasks: list[str] | None = None,
    conditions: int = 10,
    seed: int = 0,
    out: str | os.PathLike | None = None,
    overwrite: bool = False,
    variation: str | None = None,
    video: bool = False,
    isolate_views: bool = True,
    progress: bool = False,
) -> dict:
    """Run the stage ``policies`` (specs: ``openloop``, ``expert`` or run directories) one after another on the
    sequence of ``tasks`` (default :data:`~tavi.envs.sequence.DEFAULT_SEQUENCE`) at the first ``conditions`` (1-10)
    evaluation conditions. With ``out``, writes ``results.json``, ``report.md`` and
    (``video``) ``sequence_00.mp4`` of the first condition there, atomically. Returns the results (JSON-able).

    Every condition runs with episode seed ``seed``, as :func:`tavi.evaluation.evaluate` runs the evaluation
    conditions: each stage then starts from the same jittered placement as that task's own evaluation, and a
    stage's result differs from it only by what the sequence changes (where the hand comes from, the other
    stations)."""
    from .._progress import progress_bar
    from ..io import atomic_dir, check_output_dir
    from ..tasks.touch import PrivilegedExpertPolicy

    tasks = list(tasks or DEFAULT_SEQUENCE)
    if not isinstance(conditions, int) or not 1 <= conditions <= 10:
        raise InputError(f"--conditions {conditions}: expected 1 to 10 (the tasks' evaluation conditions)")
    if out is not None:
        check_output_dir(out, overwrite=overwrite)
    t0 = time.perf_counter()
    stage = load_stage_policies(list(policies), tasks, variation)
    size = next((p.image_size for p in stage if p.image_size is not None), 84)
    trained = any(p.image_size is not None for p in stage)  # the stand-ins see no image
    env = SequenceEnv(tasks, variation=tuple(p.variation for p in stage), image_size=size, render_image=trained,
                      render_mode="rgb_array" if video else None, isolate_views=isolate_views)
    try:
        pols = [p.policy if p.policy is not None else PrivilegedExpertPolicy(StageView(env, k))
                for k, p in enumerate(stage)]
        evals = [s.task.eval_conditions() for s in env.stations]
        rows, frames = [], None
        for i in progress_bar(list(range(conditions)), progress, desc="sequence", unit="condition"):
            r = run_sequence(env, pols, [e[i] for e in evals], seed=seed, video=video and i == 0)
            frames = r.pop("frames", frames)
            rows.append({"condition": i, **r})
    finally:
        env.close()
    n = len(rows)
    per_stage = [sum(r["stages"][k]["success"] for r in rows) for k in range(len(tasks))]
    all3 = sum(r["all_in_a_row"] for r in rows)
    res = {
        "tasks": tasks,
        "policies": [p.spec for p in stage],
        "variations": [p.variation for p in stage],
        "offsets": [s.offset.tolist() for s in env.stations],
        "isolate_views": isolate_views,
        "seed": seed,
        "conditions": n,
        "stage_successes": per_stage,
        "all_in_a_row": all3,
        "all_in_a_row_rate": all3 / n,
        "per_condition": rows,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    if out is not None:
        from ..data import write_video
        from ..pipeline import write_json

        with atomic_dir(out, overwrite=overwrite) as tmp:
            write_json(res, tmp / RESULTS)
            (tmp / REPORT).write_text(report_markdown(res))
            if video and frames:
                write_video(frames, tmp / VIDEO)
    return res


def report_markdown(res: dict) -> str:
    """A short report: the settings, per-stage successes and one row per condition."""
    tasks = res["tasks"]
    lines = [
        "# Long-horizon sequence",
        "",
        f"Tasks in order: {', '.join(tasks)}; policies: {', '.join(res['policies'])}; variations: "
        f"{', '.join(res['variations'])}; seed {res['seed']}.",
        "",
        f"**All {len(tasks)} in a row: {res['all_in_a_row']}/{res['conditions']}.** Per stage: "
        + ", ".join(f"{t} {n}/{res['conditions']}" for t, n in zip(tasks, res["stage_successes"])) + ".",
        "",
        "| condition | " + " | ".join(tasks) + " | all in a row |",
        "|---|" + "---|" * len(tasks) + "---|",
    ]
    for r in res["per_condition"]:
        cells = ["S" if s["success"] else ("B" if s["broken"] else "–") for s in r["stages"]]
        lines.append(f"| {r['condition']} | " + " | ".join(cells) + f" | {'yes' if r['all_in_a_row'] else 'no'} |")
    lines += ["", "S success, B broken, – failure (the task's own success test at the stage's last step).", ""]
    return "\n".join(lines)
