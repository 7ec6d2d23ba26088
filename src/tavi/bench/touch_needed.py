"""Does a task need touch? The checks of issue 13 §1, measured by running the policies.

For each variation regime (``physics``: hidden physics + small placement jitter; ``full``: hidden physics + the
task's full placement ranges), on the regime's 10 fixed evaluation conditions:

* open-loop replay of the demonstration (recorded at the nominal placement and physics);
* the privileged expert (knows the hidden physics; ``tavi.tasks.touch.PrivilegedExpertPolicy``);
* a scripted tactile feedback law (reads ``obs["tactile"]`` only): the task's own ``tactile_law`` (peg insertion:
  ``TactilePinchLaw``, sponge flipping: ``TactileLoadSqueeze``; fitted on training conditions drawn with seed 1000,
  never on the evaluation conditions), else ``TactileGripReflex``; and a proprioceptive load law (``ThumbLoadLaw``;
  reads ``obs["hand_joints"]``; its mass fit is made on 24 training conditions of seed 1000);
* on 20 random conditions (seed 100): open-loop replay, the privileged expert and the tactile law;
* (physics regime) the best constant residual on the paper's finger dims: a grid of offsets, no feedback;
* whether the first image tells the conditions apart (pixel-identical at the same placement, whatever the physics);
* proprioceptive leaks: how far ``hand_joints`` / ``arm_pose`` differ between the lightest and the heaviest
  evaluation object under the same actions, before and after the first touch.

Usage (results go to docs/touch.md):

    MUJOCO_GL=egl PYTHONPATH=src nice -n 10 python -m tavi.bench.touch_needed --task peg_insertion --out touch.json

``--reward`` instead checks whether the OT reward ranks the outcomes of these rollouts (AUROC of success against
each failure mode, under a given or a random image encoder); ``--calibrate`` prints a task's squeeze calibration;
``--calibrate-law`` calibrates a task's tactile pinch law on training conditions; ``--search N`` looks for the best
constant residual by a continuous search.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import sys
import time

import numpy as np

log = logging.getLogger("touch_needed")


def _counts(res) -> dict:
    return {"successes": res.successes, "episodes": res.episodes,
            "broken": sum(r["broken"] for r in res.per_episode),
            "outcomes": "".join("S" if r["success"] else ("B" if r["broken"] else "-") for r in res.per_episode)}


def _demo(env):
    from tavi.evaluation import ExpertPolicy, run_episode

    ep = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
    if not ep.success:
        raise RuntimeError(f"{env.config.name}: the demonstration at the nominal condition failed")
    return np.asarray(ep.actions)


def constant_grid(env, base: np.ndarray, levels: tuple[float, ...], squeeze_levels: tuple[float, ...]) -> dict:
    """Best constant residual: every combination of ``levels`` (fractions of the hand offset scale) on the
    task's residual finger dims, and the squeeze direction at ``squeeze_levels`` (rad)."""
    from tavi.evaluation import evaluate
    from tavi.tasks.touch import ConstantResidualPolicy, grip_direction

    cfg = env.config
    dims = [d for d in cfg.residual_dims if d < 16]
    rows = []
    for combo in itertools.product(levels, repeat=len(dims)):
        off = np.zeros(23)
        off[dims] = np.asarray(combo) * cfg.hand_offset_scale
        res, _ = evaluate(env, ConstantResidualPolicy(base, off), placements="eval")
        rows.append({"offset_rad": {int(d): float(v) for d, v in zip(dims, off[dims])}, **_counts(res)})
    direction = grip_direction(env.task)
    for s in squeeze_levels if direction is not None else ():
        off = np.zeros(23)
        off[:16] = s * direction
        res, _ = evaluate(env, ConstantResidualPolicy(base, off), placements="eval")
        rows.append({"squeeze_rad": float(s), **_counts(res)})
    best = max(rows, key=lambda r: r["successes"])
    return {"tried": len(rows), "best": best, "rows": rows}


class HeldConstantPolicy:
    """Open-loop replay of ``base_actions`` (T, 23) plus ``offset`` (23,) on the steps where ``window`` (T,) is 1:
    what the touch-offset learner executes with one offset for every object (no feedback)."""

    name = "held_constant"

    def __init__(self, base_actions: np.ndarray, offset: np.ndarray, window: np.ndarray):
        self.base = np.asarray(base_actions, dtype=np.float64)
        self.offset = np.asarray(offset, dtype=np.float64).reshape(23)
        self.window = np.asarray(window, dtype=np.float64)

    def reset(self, placement) -> None:
        pass

    def act(self, obs: dict, step: int) -> np.ndarray:
        w = self.window[min(step, len(self.window) - 1)]
        return self.base[min(step, len(self.base) - 1)] + w * self.offset


def constant_search(task: str, variation: str = "physics", n_random: int = 150, n_local: int = 100,
                    seed: int = 0) -> dict:
    """Best constant residual by a continuous search, not a grid: ``n_random`` offsets drawn uniformly from the
    residual box (± the hand offset scale on each of the task's residual finger dims), then ``n_local`` Gaussian
    perturbations (σ = a sixth of the box) of the best so far, each held in the touch-offset learner's hold
    window (:func:`tavi.learner.touch_offset.hold_window` on the demonstration's pads, its default settings) and
    evaluated on the regime's 10 evaluation conditions. Returns the best and every row."""
    from tavi.envs import TaviEnv
    from tavi.evaluation import ExpertPolicy, evaluate, run_episode
    from tavi.learner.touch_offset import TouchOffsetConfig, hold_window
    from tavi.learner.trainer import demo_touch

    env = TaviEnv(task, render_image=False, variation=variation)
    try:
        cfg = env.config
        ep = run_episode(env, ExpertPolicy(env.task), placement=cfg.nominal, seed=0, record=True)
        base = np.asarray(ep.actions)
        tc = TouchOffsetConfig()
        _, window = hold_window(demo_touch(ep.observations[:len(base)]), tc.touch_threshold, tc.read_delay)
        dims = [d for d in cfg.residual_dims if d < 16]
        box = float(cfg.hand_offset_scale)
        rng = np.random.default_rng(seed)
        rows: list[dict] = []

        def trial(x):
            x = np.clip(x, -box, box)
            off = np.zeros(23)
            off[dims] = x
            rows.append({"offset_rad": {int(d): round(float(v), 4) for d, v in zip(dims, x)},
                         **_counts(evaluate(env, HeldConstantPolicy(base, off, window), placements="eval")[0])})
            return rows[-1]["successes"]

        best_x, best = np.zeros(len(dims)), trial(np.zeros(len(dims)))
        for i in range(n_random + n_local):
            x = rng.uniform(-box, box, len(dims)) if i < n_random else best_x + rng.normal(0, box / 6, len(dims))
            k = trial(x)
            if k > best:
                best_x, best = np.clip(x, -box, box), k
        top = max(rows, key=lambda r: r["successes"])
        return {"task": task, "variation": variation, "tried": len(rows), "window_steps": int(window.sum()),
                "dims": dims, "box_rad": box, "best": top, "rows": rows}
    finally:
        env.close()


def first_image_check(task: str, variation: str) -> dict:
    """Render the first frame of every evaluation condition and of the same placement at nominal physics."""
    from tavi.envs import TaviEnv
    from tavi.tasks import Condition

    env = TaviEnv(task, variation=variation)
    try:
        same = []
        for c in env.task.eval_conditions():
            a = env.reset(seed=0, options={"condition": c})[0]["image"]
            b = env.reset(seed=0, options={"condition": Condition(c.placement, env.task.nominal_physics)})[0]["image"]
            same.append(bool(np.array_equal(a, b)))
        return {"identical": sum(same), "of": len(same)}
    finally:
        env.close()


def fit_thumb_load(env, base: np.ndarray, read: int = 36, joint: int = 14, n: int = 24, seed: int = 1000):
    """Least-squares fit mass = a + b · (thumb servo error at step ``read``) under open-loop replay, on ``n``
    training conditions of the env's regime (seed ``seed``)."""
    from tavi.tasks.touch import fit_replay_law

    def servo_error(obs):
        return [1.0, float(base[read - 1][joint] - obs["hand_joints"][joint])]

    coef, rms = fit_replay_law(env, base, read, servo_error, lambda physics: physics.mass, n, seed)
    return (float(coef[0]), float(coef[1])), rms


def leak_check(env, base: np.ndarray) -> dict:
    """Same placement, seed and actions (open-loop replay), lightest vs heaviest evaluation object: the largest
    proprioceptive difference before any pad is touched, and after (under the privileged expert, carrying)."""
    from tavi.tasks import Condition
    from tavi.tasks.touch import PrivilegedExpertPolicy

    conds = sorted(env.task.eval_conditions(), key=lambda c: c.physics.mass)
    p = env.config.nominal
    lo, hi = Condition(p, conds[0].physics), Condition(p, conds[-1].physics)

    def rollout(cond, policy):
        obs, info = env.reset(seed=0, options={"condition": cond})
        policy.reset(info["placement"])
        out = []
        for t in range(env.config.episode_length):
            obs, *_ = env.step(policy.act(obs, t))
            out.append((obs["hand_joints"].astype(float), obs["arm_pose"].astype(float),
                        float(np.abs(obs["tactile"]).sum())))
        return out

    class Replay:
        def reset(self, placement):
            pass

        def act(self, obs, t):
            return base[min(t, len(base) - 1)]

    a, b = rollout(lo, Replay()), rollout(hi, Replay())
    first_touch = next(t for t in range(len(a)) if a[t][2] > 0 or b[t][2] > 0)
    pre_joint = max(float(np.abs(a[t][0] - b[t][0]).max()) for t in range(first_touch))
    pre_arm = max(float(np.abs(a[t][1] - b[t][1]).max()) for t in range(first_touch))
    pa, pb = rollout(lo, PrivilegedExpertPolicy(env)), rollout(hi, PrivilegedExpertPolicy(env))
    held = getattr(env.task, "carry_steps", range(55, 62))  # carrying, before the release
    sag = max(float(abs(pa[t][1][2] - pb[t][1][2])) for t in held)
    arm_xyz = max(float(np.abs(pa[t][1][:3] - pb[t][1][:3]).max()) for t in held)
    return {"masses_kg": [conds[0].physics.mass, conds[-1].physics.mass], "first_touch_step": first_touch,
            "before_touch_max_joint_diff_rad": pre_joint, "before_touch_max_arm_diff": pre_arm,
            "carrying_wrist_z_diff_m": sag, "carrying_wrist_xyz_diff_m": arm_xyz}


def reward_ranking(task: str, variation: str, encoder: str | None = None, crush: float = 0.1,
                   frames: int = 10) -> dict:
    """Does the OT reward rank the outcomes? On the regime's 10 evaluation conditions, rollouts of open-loop replay,
    the privileged expert, the task's tactile law (if any) and a too-hard constant squeeze (``crush`` rad along the
    grip direction, which crushes the light objects); each rollout's OT cost is the mean cosine distance of its last
    ``frames`` frames to the demonstration's last frame (the paper's reward is minus a scale times this) under an
    image encoder (a file, or a randomly initialised small CNN when None). AUROC of success against each failure
    mode (broken / other), ranked by minus the cost (``tavi.bench.reward_auroc.auroc``)."""
    import torch

    from tavi.reward.ranking import auroc
    from tavi.encoders.encoder import Encoder, load_encoder
    from tavi.envs import TaviEnv
    from tavi.evaluation import ExpertPolicy, OpenLoopPolicy, run_episode
    from tavi.reward.ot import cosine_cost
    from tavi.tasks.touch import ConstantResidualPolicy, PrivilegedExpertPolicy, grip_direction

    torch.manual_seed(0)
    env = TaviEnv(task, variation=variation)
    try:
        enc = load_encoder(encoder) if encoder else Encoder(
            {"modality": "image", "backbone": "small_cnn", "image_size": env.image_size, "out_dim": 128})
        demo = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
        base = np.asarray(demo.actions)
        goal = enc.encode(demo.observations[-1]["image"][None])
        policies = {"openloop": OpenLoopPolicy(base), "privileged_expert": PrivilegedExpertPolicy(env)}
        task_law = getattr(env.task, "tactile_law", None)
        if task_law is not None:
            policies["tactile_law"] = task_law(env, base)
        direction = grip_direction(env.task)
        if direction is not None:
            off = np.zeros(23)
            off[:16] = crush * direction
            policies["crush"] = ConstantResidualPolicy(base, off)
        rows = []
        for name, pol in policies.items():
            for k, c in enumerate(env.task.eval_conditions()):
                ep = run_episode(env, pol, seed=0, condition=c, record=True)
                imgs = np.stack([o["image"] for o in ep.observations[-frames:]])
                cost = float(cosine_cost(enc.encode(imgs), goal).mean())
                rows.append({"policy": name, "condition": k, "success": bool(ep.success), "broken": bool(ep.broken),
                             "cost": cost})
    finally:
        env.close()
    score = np.array([-r["cost"] for r in rows])
    ok = np.array([r["success"] for r in rows])
    broken = np.array([r["broken"] for r in rows])
    return {"task": task, "variation": variation, "encoder": encoder or "random small_cnn",
            "episodes": len(rows), "successes": int(ok.sum()), "broken": int((~ok & broken).sum()),
            "other_failures": int((~ok & ~broken).sum()),
            "auroc_all": auroc(score[ok], score[~ok]), "auroc_broken": auroc(score[ok], score[~ok & broken]),
            "auroc_other": auroc(score[ok], score[~ok & ~broken]), "rows": rows}


def run(task: str, variations, levels, squeeze_levels) -> dict:
    from tavi.envs import TaviEnv
    from tavi.evaluation import OpenLoopPolicy, evaluate
    from tavi.tasks.touch import PrivilegedExpertPolicy, TactileGripReflex, ThumbLoadLaw, grip_direction

    out: dict = {"task": task, "date": time.strftime("%Y-%m-%d"), "regimes": {}}
    for variation in variations:
        t0 = time.time()
        env = TaviEnv(task, render_image=False, variation=variation)
        base = _demo(env)
        r: dict = {"conditions": [
            {"placement": [c.placement.x, c.placement.y, c.placement.yaw], "mass_kg": c.physics.mass,
             "friction": c.physics.friction, "grip_N": c.physics.grip, "break_N": c.physics.break_force}
            for c in env.task.eval_conditions()]}
        r["openloop"] = _counts(evaluate(env, OpenLoopPolicy(base), placements="eval")[0])
        r["privileged_expert"] = _counts(evaluate(env, PrivilegedExpertPolicy(env), placements="eval")[0])
        direction = grip_direction(env.task)
        task_law = getattr(env.task, "tactile_law", None)  # a task's own scripted tactile law, if it has one
        if task_law is not None:
            law = task_law(env, base)
            r["tactile_law"] = _counts(evaluate(env, law, placements="eval")[0])
            r["tactile_law_random20"] = _counts(evaluate(env, law, placements="random", episodes=20, seed=100)[0])
            r["privileged_expert_random20"] = _counts(evaluate(env, PrivilegedExpertPolicy(env), placements="random",
                                                               episodes=20, seed=100)[0])
            r["openloop_random20"] = _counts(evaluate(env, OpenLoopPolicy(base), placements="random", episodes=20,
                                                      seed=100)[0])
        elif direction is not None:
            r["tactile_law"] = _counts(evaluate(env, TactileGripReflex(base, direction), placements="eval")[0])
        if hasattr(env.task, "grip_offsets"):
            read, joint = getattr(env.task, "load_joint", (36, 14))  # (step, joint) whose servo error carries the load
            fit, rms = fit_thumb_load(env, base, read=read, joint=joint)
            law = ThumbLoadLaw(base, env.task, fit, read=read, joint=joint)
            r["thumb_load_law"] = {"fit_mass_kg": {"a": fit[0], "b_per_rad": fit[1], "rms": rms},
                                   **_counts(evaluate(env, law, placements="eval")[0])}
        if variation == "physics":
            r["constant_residual"] = constant_grid(env, base, levels,
                                                   getattr(env.task, "squeeze_levels", squeeze_levels))
            r["leaks"] = leak_check(env, base)
        r["first_image"] = first_image_check(task, variation)
        r["seconds"] = round(time.time() - t0, 1)
        out["regimes"][variation] = r
        log.info("%s %s: %s", task, variation, {k: v for k, v in r.items() if k not in ("conditions",)})
    return out


def calibrate(task: str, masses=(0.03, 0.1, 0.2, 0.4), frictions=(0.7, 0.85, 1.0),
              squeezes=tuple(np.round(np.arange(-0.1, 0.36, 0.05), 3)), carry_from: int = 48) -> list[dict]:
    """The grid behind a task's squeeze fit (e.g. tavi.tasks.peg_insertion._SQUEEZE_FIT): the expert's plan with a
    given squeeze at the nominal placement, unbreakable objects; success, the largest sustained grip (N) before
    step ``carry_from`` (the closing) and from it on (carrying). A task may give its own grid as
    ``calibration_grid`` = (masses, frictions, squeezes)."""
    from tavi.envs import TaviEnv
    from tavi.envs.scene import CONTROL_HZ
    from tavi.tasks import Condition, Physics

    env = TaviEnv(task, render_image=False, variation="physics")
    masses, frictions, squeezes = getattr(env.task, "calibration_grid", (masses, frictions, squeezes))
    rows = []
    for m, mu in itertools.product(masses, frictions):
        for sq in squeezes:
            obs, info = env.reset(seed=0, options={"condition": Condition(env.config.nominal, Physics(m, mu))})
            plan = env.task._plan(info["placement"], float(sq))
            grip = np.zeros(env.config.episode_length)
            for t in range(env.config.episode_length):
                obs, _, _, _, info = env.step(plan.action((t + 1) / CONTROL_HZ))
                grip[t] = env.grip_force
            rows.append({"mass": m, "friction": mu, "squeeze": float(sq), "success": bool(info["success"]),
                         "max_grip_N": round(float(grip.max()), 2),
                         "closing_grip_N": round(float(grip[:carry_from].max()), 2),
                         "carrying_grip_N": round(float(grip[carry_from:].max()), 2)})
        row = [r for r in rows if r["mass"] == m and r["friction"] == mu]
        print(f"m {m:.2f} kg, mu {mu:.2f}, m g/mu {m * 9.81 / mu:4.2f} N: "
              + " ".join(f"{'S' if r['success'] else '-'}{r['closing_grip_N']:4.1f}/{r['carrying_grip_N']:4.1f}"
                         for r in row), flush=True)
    return rows


def calibrate_law(task: str, deltas=tuple(np.round(np.arange(-0.3, 0.101, 0.04), 2)), n: int = 40,
                  seed: int = 1000, variation: str = "physics") -> dict:
    """The calibration of a task's tactile pinch law (:class:`tavi.tasks.touch.TactilePinchLaw`; the task's
    ``law_pinch``, ``law_direction``, ``law_window``: peg insertion). On ``n`` training conditions of ``variation``
    drawn with ``seed`` (never the evaluation ones): the pads at the law's reading step under open-loop replay
    (:func:`tavi.tasks.touch.pad_load`), and the replay plus ``law_pinch + d · law_direction`` over the window for
    each ``d`` in ``deltas`` (rad): success / broken / dropped. The law's weights are the least-squares map from the
    pads to the centre of each condition's window (its longest run of successes; conditions without one are left
    out). Returns the rows and the weights, with how many training conditions the fitted law's d lands in."""
    from tavi.envs import TaviEnv
    from tavi.evaluation import run_episode
    from tavi.tasks.base import GRAVITY
    from tavi.tasks.touch import pad_load

    env = TaviEnv(task, render_image=False, variation=variation)
    try:
        t = env.task
        base = _demo(env)
        read, stop = t.law_window
        window = np.zeros(env.config.episode_length)
        window[read:stop] = 1.0
        rng = np.random.default_rng(seed)
        rows = []
        for i in range(n):
            c = t.sample_condition(rng)
            obs, _ = env.reset(seed=seed + i, options={"condition": c})
            for k in range(read):
                obs, *_ = env.step(base[k])
            feature = pad_load(obs["tactile"])
            out = []
            for d in deltas:
                pol = HeldConstantPolicy(base, t.law_pinch + d * t.law_direction, window)
                ep = run_episode(env, pol, seed=seed + i, condition=c)
                out.append("S" if ep.success else ("B" if ep.broken else "-"))
            x = c.physics.mass * GRAVITY / c.physics.friction
            rows.append({"mass": c.physics.mass, "friction": c.physics.friction, "mg_over_mu": x,
                         "pad_load": feature.tolist(), "outcomes": "".join(out)})
            log.info("m %.3f kg, mu %.2f, m g/mu %.2f N: %s", c.physics.mass, c.physics.friction, x, "".join(out))
    finally:
        env.close()
    from tavi.learner.touch_offset import longest_run

    d = np.asarray(deltas, dtype=np.float64)
    xs, ys = [], []
    for r in rows:
        run = longest_run([o == "S" for o in r["outcomes"]])
        if run is not None:
            xs.append(r["pad_load"])
            ys.append(0.5 * (d[run[0]] + d[run[1] - 1]))
    w, *_ = np.linalg.lstsq(np.asarray(xs), np.asarray(ys), rcond=None)
    inside = 0
    for r in rows:
        v = float(w @ np.asarray(r["pad_load"]))
        inside += r["outcomes"][int(np.argmin(np.abs(d - v)))] == "S"
    return {"task": task, "variation": variation, "deltas": d.tolist(), "rows": rows,
            "weights": [float(v) for v in w], "with_a_window": len(ys), "inside": inside, "of": len(rows)}


def markdown(res: dict) -> str:
    def n(r, key):
        return f"{r[key]['successes']}/{r[key]['episodes']}" if key in r else "-"

    lines = [f"### {res['task']} ({res['date']})", "",
             "| regime | open-loop | privileged expert | best constant residual | tactile law | proprioceptive "
             "(servo-error) law | first image identical | open-loop / privileged / tactile law, 20 random |",
             "|---|---|---|---|---|---|---|---|"]
    for v, r in res["regimes"].items():
        const = r.get("constant_residual", {}).get("best")
        lines.append(f"| {v} | {n(r, 'openloop')} | {n(r, 'privileged_expert')} | "
                     f"{'-' if const is None else str(const['successes']) + '/10'} | {n(r, 'tactile_law')} | "
                     f"{n(r, 'thumb_load_law')} | {r['first_image']['identical']}/{r['first_image']['of']} | "
                     f"{n(r, 'openloop_random20')} / {n(r, 'privileged_expert_random20')} / "
                     f"{n(r, 'tactile_law_random20')} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="peg_insertion")
    p.add_argument("--variations", nargs="+", default=["physics", "full"], choices=["physics", "full"])
    p.add_argument("--levels", nargs="+", type=float, default=[-1 / 3, 0.0, 1 / 3],
                   help="constant residual grid levels, fractions of the hand offset scale")
    p.add_argument("--squeeze-levels", nargs="+", type=float,
                   default=[-0.1, -0.05, -0.025, 0.0, 0.025, 0.05, 0.1, 0.15, 0.2, 0.25])
    p.add_argument("--out", default=None, help="JSON file for the full results")
    p.add_argument("--calibrate", action="store_true",
                   help="only print the squeeze calibration grid (success, max sustained grip) and exit")
    p.add_argument("--calibrate-law", action="store_true",
                   help="only the tactile pinch law's calibration on training conditions (peg insertion) and exit")
    p.add_argument("--reward", action="store_true",
                   help="only the OT reward's ranking of outcomes (AUROC of success vs each failure mode) and exit")
    p.add_argument("--search", type=int, default=0, metavar="N",
                   help="only the best constant residual by a continuous search (N random offsets + N/2 local "
                        "ones, held in the touch-offset learner's window; physics regime) and exit")
    p.add_argument("--encoder", default=None, help="image encoder file for --reward (default: a random small CNN)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("tavi").setLevel(logging.WARNING)  # one line per episode otherwise
    if args.calibrate:
        calibrate(args.task)
        return 0
    if args.calibrate_law or args.search:
        res = (calibrate_law(args.task) if args.calibrate_law else
               constant_search(args.task, "physics", n_random=args.search, n_local=args.search // 2))
        if args.out:
            with open(args.out, "w") as f:
                json.dump(res, f, indent=1)
        print({k: v for k, v in res.items() if k != "rows"})
        return 0
    if args.reward:
        res = [reward_ranking(args.task, v, args.encoder) for v in args.variations]
        if args.out:
            with open(args.out, "w") as f:
                json.dump(res, f, indent=1)
        for r in res:
            print({k: v for k, v in r.items() if k != "rows"})
        return 0
    res = run(args.task, args.variations, tuple(args.levels), tuple(args.squeeze_levels))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
