"""Does the OT reward rank outcomes? AUROC of the per-episode OT return, success against each failure mode.

Of the training episodes of a run (online):

    python -m tavi.bench.reward_auroc RUN_DIR [RUN_DIR ...] [--json]

RUN_DIR: a ``tavi run`` output (its ``train/``) or a ``tavi train`` run directory. From the run's training history
(``checkpoint.pt``): the AUROC that a successful episode's return exceeds a failed one's (ties count half), for all
failures, for the failures where the object broke and for the others (dropped, missed). 1.0: the reward ranks every
success above every failure of that kind; 0.5: chance. Issue target: ≥ 0.95 per failure mode.

The same episodes re-scored under other image encoders (:func:`rescore_run`; no RL, no simulation): the run's saved
training episodes (``train/episodes/*.h5``) and its demonstration, the OT reward of the run's settings, the AUROC
of each encoder's per-episode return — ``run`` (the run's own encoder: its recorded ranking again, up to
the rewards of the first episodes, scored before the run fixed its reward scale), ``untrained``
(the same network, freshly initialised), ``pixels`` (the raw image) or an encoder file:

    python -m tavi.bench.reward_auroc RUN_DIR --rescore run untrained pixels other.pt [--json]

Offline, reproducible, no RL (:func:`offline_ranking`):

    python -m tavi.bench.reward_auroc --offline --task peg_insertion --seed 0 [--seed 1 ...] [--loss tavi]
        [--encoder-arg augment=true] [--cache runs/reward_auroc] [--json] [--out FILE.json]

records the demonstrations and trains the image encoder exactly as ``tavi run --task T --seed S`` does, rolls out a
fixed, varied set of episodes (privileged expert, open-loop replay, too hard / too light constant squeezes, arm
offsets; on the regime's 10 evaluation conditions and 6 random conditions of the full regime) and reports the AUROC
of the per-episode OT return (the trainer's reward, before its positive scale) for success against each failure
mode: broken, dropped (lifted, then lost), missed (never lifted) — over all rollouts, over the regime's evaluation
conditions alone and over the full regime's random conditions alone. Rollouts, demonstrations and encoders are
cached.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tavi.reward.ranking import auroc, reward_ranking

log = logging.getLogger(__name__)

#: Where the offline benchmark caches rollouts, demonstrations and encoders.
DEFAULT_CACHE = Path("runs/reward_auroc")


def _train_dir(run_dir: str | Path, marker: str) -> Path:
    """The training run directory of ``run_dir``: its ``train/`` (a ``tavi run`` output) where that holds
    ``marker``, else ``run_dir`` itself."""
    d = Path(run_dir)
    return d / "train" if (d / "train" / marker).is_file() else d


def run_history(run_dir: str | Path) -> tuple[str, list[dict]]:
    """(task, training history) of a run directory (``tavi run`` output or its ``train/``)."""
    import torch

    ckpt = _train_dir(run_dir, "checkpoint.pt") / "checkpoint.pt"
    if not ckpt.is_file():
        from tavi.io import InputError

        raise InputError(f"{run_dir}: no checkpoint.pt (not a training run)")
    state = torch.load(ckpt, map_location="cpu", weights_only=False)
    return state["config"]["task"], state["history"]


# ---------------------------------------------------------------------------------------------------- rescore
#: The reference encoders of :func:`rescore_run`, besides encoder files.
RESCORE_REFERENCES = ("run", "untrained", "pixels")


def rescore_run(run_dir: str | Path, encoders: list[str], seed: int = 0) -> list[dict]:
    """AUROC of a run's saved training episodes' OT returns under each of ``encoders`` (``run``, ``untrained``,
    ``pixels`` or an image encoder file, :data:`RESCORE_REFERENCES`): the reward as the run computed it (its
    episode and expert frames and regularisation) against the run's expert demonstration, with another encoder's
    features. ``untrained`` is the run encoder's network with fresh weights (torch seed ``seed``). One dict per
    encoder: ``encoder`` and :func:`tavi.reward.ranking.reward_ranking`'s counts and AUROCs. Raises
    :class:`tavi.io.InputError` naming what is missing."""
    import torch

    from tavi.data import load_demo
    from tavi.data.training import load_demos
    from tavi.encoders.encoder import Encoder, load_encoder
    from tavi.encoders.reward_quality import PixelEncoder
    from tavi.io import InputError
    from tavi.reward import RewardConfig
    from tavi.reward.ot import ot_rewards

    train = _train_dir(run_dir, "config.json")
    cfg_path = train / "config.json"
    if not cfg_path.is_file():
        raise InputError(f"{run_dir}: no config.json (not a training run)")
    cfg = json.loads(cfg_path.read_text())
    if cfg.get("reward_features", "image") != "image":
        raise InputError(f"{cfg_path}: reward_features is {cfg.get('reward_features')!r}; re-scoring covers the "
                         "image reward only")
    if not cfg.get("demo") or not cfg.get("image_encoder"):
        raise InputError(f"{cfg_path}: needs the run's demo and image_encoder paths")
    episodes = sorted((train / "episodes").glob("*.h5"))
    if not episodes:
        raise InputError(f"{train / 'episodes'}: no saved training episodes (the run had save_episodes off)")
    for e in encoders:
        if e not in RESCORE_REFERENCES and not Path(e).is_file():
            raise InputError(f"--rescore {e}: not one of {', '.join(RESCORE_REFERENCES)} and no such encoder file")
    expert_images = load_demos((train / cfg["demo"]).resolve())[0].image
    frames, history = [], []
    for p in episodes:
        d = load_demo(p)
        frames.append(np.asarray(d.streams["image"].data)[1:])  # the observation after each step, as the trainer
        history.append({"success": bool(d.metadata.get("success")), "broken": bool(d.metadata.get("broken"))})
    run_encoder = load_encoder((train / cfg["image_encoder"]).resolve(), "cpu")
    rc = RewardConfig(cfg.get("episode_frames", 10), cfg.get("expert_frames", 1), cfg.get("reward_reg", 0.05))
    rows = []
    for name in encoders:
        if name == "run":
            enc = run_encoder
        elif name == "untrained":
            torch.manual_seed(seed)
            enc = Encoder({k: v for k, v in run_encoder.config.items()
                           if k in ("modality", "backbone", "image_size", "out_dim")}).eval()
        elif name == "pixels":
            enc = PixelEncoder()
        else:
            enc = load_encoder(name, "cpu")
        goal = np.asarray(enc.encode(expert_images), np.float64)
        scored = [dict(h, reward=float(ot_rewards(np.asarray(enc.encode(f), np.float64), goal, rc)[0].sum()))
                  for f, h in zip(frames, history)]
        rows.append({"task": cfg.get("task"), "encoder": name, **reward_ranking(scored)})
    return rows


# ------------------------------------------------------------------------------------------------------ offline
#: Outcomes of a rollout, in the order of the report: the task's test passed; the object broke (crushed); it was
#: lifted (2 cm or more above where it started) but the test failed (dropped, or put down wrong); never lifted.
OUTCOMES = ("success", "broken", "dropped", "missed")
LIFTED = 0.02
#: The version of the rollout set (policies, outcome classes, what is stored): part of the rollout cache's key, so
#: bump it with any change of :func:`rollout_policies`, :func:`outcome_of` or :func:`collect_rollouts`.
ROLLOUT_SET_VERSION = 1


@dataclass(frozen=True)
class OfflineConfig:
    """Settings of the offline reward-ranking benchmark (:func:`offline_ranking`).

    Attributes:
        task: the task name.
        seed: the seed of ``tavi run`` whose demonstrations and image encoder are reproduced (demo ``i`` is
            recorded with seed ``seed + i``; the encoder trains with ``seed``).
        variation: the regime of the rollouts' evaluation conditions (``physics`` or ``full``).
        eval_conditions: how many of the regime's 10 evaluation conditions (the first ones).
        random_conditions: more conditions, drawn from the ``full`` regime's training distribution with
            ``rollout_seed`` (placement spread and hidden physics) — the same set for every encoder seed.
        rollout_seed: seed of those conditions.
        loss: the image encoder's loss (``tavi run --image-loss``; Table II baselines for comparison).
        encoder_kwargs: more settings of :func:`tavi.encoders.cli.train_command` (defaults: ``tavi run``'s).
        demos: scripted demonstrations besides the expert's (``tavi run`` records 19).
        episode_frames: the OT reward's episode frames (``tavi run``'s default: the last 10).
    """

    task: str
    seed: int = 0
    variation: str = "physics"
    eval_conditions: int = 10
    random_conditions: int = 6
    rollout_seed: int = 500
    loss: str = "tavi"
    encoder_kwargs: tuple[tuple[str, object], ...] = ()
    demos: int = 19
    episode_frames: int = 10


class _TrackLift:
    """Wraps a policy; records the object's highest centre height (m) above its height at reset."""

    def __init__(self, env, policy):
        self.env, self.policy, self.z0, self.lift = env, policy, None, 0.0

    def reset(self, placement) -> None:
        self.policy.reset(placement)
        self.z0, self.lift = None, 0.0

    def act(self, obs: dict, step: int) -> np.ndarray:
        z = float(self.env.data.xpos[self.env.task.object_body_id(self.env.model)][2])
        self.z0 = z if self.z0 is None else self.z0
        self.lift = max(self.lift, z - self.z0)
        return self.policy.act(obs, step)


def in_view(camera, xyz) -> bool:
    """Whether the world point ``xyz`` (m) projects inside the image of ``camera``
    (:class:`tavi.tasks.camera.CameraConfig`) and lies in front of it."""
    uv = camera.project(xyz)
    return uv is not None and all(0.0 <= c <= 1.0 for c in uv)


def outcome_of(success: bool, broken: bool, lift: float) -> str:
    """One of :data:`OUTCOMES` from an episode's result and the object's largest lift (m)."""
    if success:
        return "success"
    if broken:
        return "broken"
    return "dropped" if lift >= LIFTED else "missed"


def rollout_policies(env, base: np.ndarray) -> dict:
    """The fixed, varied policy set of the benchmark on ``env``'s task, by name: the privileged expert (knows the
    hidden physics), open-loop replay of ``base`` (T, 23), open-loop replay with a constant squeeze along the
    task's grip direction (+0.1 rad: crushes the light objects; +0.05 rad; −0.03 rad: drops the heavy ones), and
    with a constant arm offset (half the task's arm offset scale, along x, then y: misses or knocks the object).
    Tasks without a grip direction get the arm offsets only."""
    from tavi.evaluation import OpenLoopPolicy
    from tavi.tasks.touch import ConstantResidualPolicy, PrivilegedExpertPolicy, grip_direction

    pols = {"privileged_expert": PrivilegedExpertPolicy(env), "openloop": OpenLoopPolicy(base)}
    direction = grip_direction(env.task)
    if direction is not None:
        for name, s in (("squeeze_hard", 0.1), ("squeeze_mid", 0.05), ("squeeze_light", -0.03)):
            off = np.zeros(23)
            off[:16] = s * direction
            pols[name] = ConstantResidualPolicy(base, off)
    a = 0.5 * env.config.arm_offset_scale
    for name, d in (("arm_x", 16), ("arm_y", 17)):
        off = np.zeros(23)
        off[d] = a
        pols[name] = ConstantResidualPolicy(base, off)
    return pols


def _rollout_key(cfg: OfflineConfig) -> str:
    import hashlib

    from tavi.tasks import make_task

    h = hashlib.sha256()
    for v in ("physics", "full"):
        h.update(make_task(cfg.task, variation=v).fingerprint().encode())
    h.update(repr((ROLLOUT_SET_VERSION, cfg.variation, cfg.eval_conditions, cfg.random_conditions, cfg.rollout_seed,
                   cfg.episode_frames)).encode())
    return h.hexdigest()[:12]


def collect_rollouts(cfg: OfflineConfig, cache: Path | None = None, progress: bool = False) -> dict:
    """Roll the policy set (:func:`rollout_policies`) out on the regime's 10 evaluation conditions and on
    ``cfg.random_conditions`` conditions of the full regime. Returns ``frames`` (N, F, H, W, 3) uint8 (the last
    ``cfg.episode_frames`` observations' images, what the OT reward matches), ``outcome`` (N,) str, ``policy``
    (N,) str, ``condition`` (N,) int and ``in_view`` (N,) bool (the object's final centre inside the image).
    Cached in ``cache`` (an .npz keyed on the task's fingerprint, :data:`ROLLOUT_SET_VERSION` and these settings);
    the expert demonstration the open-loop policies replay is the scripted expert's at the nominal
    condition, as ``tavi run`` records it."""
    from tavi.envs import TaviEnv
    from tavi.evaluation import ExpertPolicy, run_episode
    from tavi.io import atomic_file
    from tavi.tasks import make_task

    path = None if cache is None else Path(cache) / cfg.task / f"rollouts_{_rollout_key(cfg)}.npz"
    if path is not None and path.is_file():
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    conds = list(make_task(cfg.task, variation=cfg.variation).eval_conditions())[:cfg.eval_conditions]
    rng = np.random.default_rng(cfg.rollout_seed)
    full = make_task(cfg.task, variation="full")
    conds += [full.sample_condition(rng) for _ in range(cfg.random_conditions)]
    env = TaviEnv(cfg.task, variation=cfg.variation)
    rows: dict[str, list] = {"frames": [], "outcome": [], "policy": [], "condition": [], "in_view": []}
    try:
        demo = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
        base = np.asarray(demo.actions)
        pols = rollout_policies(env, base)
        t0 = time.perf_counter()
        for name, pol in pols.items():
            tracked = _TrackLift(env, pol)
            for k, c in enumerate(conds):
                ep = run_episode(env, tracked, seed=k, condition=c, record=True)
                rows["frames"].append(np.stack([o["image"] for o in ep.observations[-cfg.episode_frames:]]))
                rows["outcome"].append(outcome_of(ep.success, ep.broken, tracked.lift))
                rows["in_view"].append(in_view(env.camera, env.data.xpos[env.task.object_body_id(env.model)]))
                rows["policy"].append(name)
                rows["condition"].append(k)
            log.info("%s: %s on %d conditions: %s (%.0f s)", cfg.task, name, len(conds),
                     " ".join(rows["outcome"][-len(conds):]), time.perf_counter() - t0)
    finally:
        env.close()
    out = {"frames": np.stack(rows["frames"]).astype(np.uint8), "outcome": np.array(rows["outcome"]),
           "policy": np.array(rows["policy"]), "condition": np.array(rows["condition"]),
           "in_view": np.array(rows["in_view"], bool)}
    if path is not None:
        with atomic_file(path, suffix=".npz") as tmp:
            np.savez_compressed(tmp, **out)
    return out


def offline_encoder(cfg: OfflineConfig, cache: Path, progress: bool = False) -> tuple[Path, Path]:
    """(encoder file, demonstration directory) as ``tavi run --task T --seed S`` makes them: the scripted
    expert's demonstration and ``cfg.demos`` more recorded with ``record_task_demos`` (seed ``cfg.seed``), the
    image encoder trained on them by ``train_command`` with ``tavi run``'s settings plus ``cfg.encoder_kwargs``.
    Both cached under ``cache/TASK`` (keyed on the task's fingerprint and the settings)."""
    import hashlib
    import inspect

    from tavi.data.record import record_task_demos
    from tavi.data.training import DemoRequirements, load_training_demos
    from tavi.encoders.cli import train_command
    from tavi.io import atomic_dir
    from tavi.tasks import make_task

    task = make_task(cfg.task)
    demo_dir = Path(cache) / cfg.task / f"demos_s{cfg.seed}_n{cfg.demos}_{task.fingerprint()}"
    if not (demo_dir / "demo.h5").is_file():
        with atomic_dir(demo_dir, overwrite=True) as tmp:
            record_task_demos(cfg.task, tmp, extra=cfg.demos, seed=cfg.seed, video=False, overwrite=True)
    kw = dict(cfg.encoder_kwargs)
    defaults = {k: v.default for k, v in inspect.signature(train_command).parameters.items()}
    tag = hashlib.sha256(repr((cfg.loss, sorted({**defaults, **kw}.items()), demo_dir.name)).encode()).hexdigest()[:10]
    enc = Path(cache) / cfg.task / f"image_{cfg.loss}_s{cfg.seed}_{tag}.pt"
    if not enc.is_file():
        demos = load_training_demos(demo_dir, DemoRequirements.of_task(task, 84))
        tmp = enc.with_name(f".{enc.name}.tmp.pt")
        tmp.unlink(missing_ok=True)
        train_command(cfg.task, "image", cfg.loss, out=tmp, seed=cfg.seed, root=Path(cache) / cfg.task,
                      logdir=Path(cache) / cfg.task / "tb" / enc.stem, progress=progress, demo=demos, **kw)
        tmp.replace(enc)
    return enc, demo_dir


def ot_returns(encoder, frames: np.ndarray, goal_image: np.ndarray, episode_frames: int = 10) -> np.ndarray:
    """(N,) unscaled per-episode OT returns: the sum of :func:`tavi.reward.ot.ot_rewards` (the trainer's default
    :class:`~tavi.reward.RewardConfig`: last ``episode_frames`` frames vs the expert's last frame) of each
    rollout's frames (N, F, H, W, 3) under ``encoder`` against the expert demonstration's last image (H, W, 3).
    The trainer multiplies them by one positive scale, which no ranking sees."""
    from tavi.reward import RewardConfig
    from tavi.reward.ot import ot_rewards

    goal = np.asarray(encoder.encode(np.asarray(goal_image)[None]), dtype=np.float64)
    n, f = frames.shape[:2]
    feats = np.asarray(encoder.encode(frames.reshape(n * f, *frames.shape[2:])), dtype=np.float64).reshape(n, f, -1)
    rc = RewardConfig(episode_frames=episode_frames)
    return np.array([ot_rewards(x, goal, rc)[0].sum() for x in feats])


def ranking_of(returns: np.ndarray, outcomes: np.ndarray) -> dict:
    """Counts per outcome and the AUROC of success against all failures and against each failure mode."""
    returns, outcomes = np.asarray(returns, float), np.asarray(outcomes)
    ok = outcomes == "success"
    out = {"counts": {o: int((outcomes == o).sum()) for o in OUTCOMES},
           "auroc_all": auroc(returns[ok], returns[~ok])}
    for o in OUTCOMES[1:]:
        out[f"auroc_{o}"] = auroc(returns[ok], returns[outcomes == o])
    out["mean_return"] = {o: float(returns[outcomes == o].mean()) for o in OUTCOMES if (outcomes == o).any()}
    return out


def offline_ranking(cfg: OfflineConfig, cache: str | Path = DEFAULT_CACHE, progress: bool = False) -> dict:
    """The offline reward-ranking benchmark of one task and seed: demonstrations and image encoder as ``tavi run``
    makes them (:func:`offline_encoder`), the fixed rollout set (:func:`collect_rollouts`), the per-episode OT
    return of every rollout (:func:`ot_returns`) and its AUROCs (:func:`ranking_of`)."""
    from tavi.data.training import load_demos
    from tavi.encoders.encoder import load_encoder

    cache = Path(cache)
    t0 = time.perf_counter()
    ro = collect_rollouts(cfg, cache, progress)
    t_ro = time.perf_counter() - t0
    enc_path, demo_dir = offline_encoder(cfg, cache, progress)
    t_enc = time.perf_counter() - t0 - t_ro
    expert = load_demos(demo_dir)[0]
    ret = ot_returns(load_encoder(enc_path), ro["frames"], expert.image[-1], cfg.episode_frames)
    regime = ro["condition"] < cfg.eval_conditions
    res = {"task": cfg.task, "seed": cfg.seed, "variation": cfg.variation, "loss": cfg.loss,
           "encoder_kwargs": dict(cfg.encoder_kwargs), "rollouts": int(len(ret)), **ranking_of(ret, ro["outcome"]),
           # the regime's evaluation conditions alone, and the random conditions of the full regime alone
           "eval": ranking_of(ret[regime], ro["outcome"][regime]),
           "random": ranking_of(ret[~regime], ro["outcome"][~regime]) if (~regime).any() else None,
           "in_view": {o: float(ro["in_view"][ro["outcome"] == o].mean()) for o in OUTCOMES
                       if (ro["outcome"] == o).any()},
           "by_policy": {p: "".join(o[0].upper() for o in ro["outcome"][ro["policy"] == p])
                         for p in dict.fromkeys(ro["policy"].tolist())},
           "rollout_s": round(t_ro, 1), "encoder_s": round(t_enc, 1), "encoder": str(enc_path)}
    return res


def _parse_value(v: str):
    low = v.lower()
    if low in ("true", "false"):
        return low == "true"
    for t in (int, float):
        try:
            return t(v)
        except ValueError:
            pass
    return v


def _fmt(x) -> str:
    return "—" if x is None else f"{x:.3f}"


def offline_main(args) -> list[dict]:
    from tavi.io import InputError, atomic_file, check_output_file

    if not args.task:
        raise InputError("--offline needs --task T")
    kw = []
    for a in args.encoder_arg:
        if "=" not in a:
            raise InputError(f"--encoder-arg: expected KEY=VALUE, got {a!r}")
        k, v = a.split("=", 1)
        kw.append((k.replace("-", "_"), _parse_value(v)))
    if args.out:
        check_output_file(args.out, args.overwrite)
    rows = []
    for task in args.task:
        for seed in args.seed or [0]:
            cfg = OfflineConfig(task=task, seed=seed, variation=args.variation, loss=args.loss,
                                encoder_kwargs=tuple(kw), demos=args.demos, random_conditions=args.random_conditions,
                                eval_conditions=args.eval_conditions)
            rows.append(offline_ranking(cfg, args.cache, progress=False))
            r = rows[-1]
            log.info("%s seed %d: AUROC all %s broken %s dropped %s missed %s", task, seed, _fmt(r["auroc_all"]),
                     _fmt(r["auroc_broken"]), _fmt(r["auroc_dropped"]), _fmt(r["auroc_missed"]))
    if args.out:
        with atomic_file(args.out) as tmp:
            tmp.write_text(json.dumps(rows, indent=1))
    return rows


def main(argv: list[str] | None = None) -> int:
    import sys

    from tavi.io import InputError

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="*", help="training runs (without --offline)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--rescore", nargs="+", default=None, metavar="ENCODER",
                   help="re-score each run's saved training episodes under these image encoders: run, untrained, "
                        "pixels or encoder files")
    p.add_argument("--offline", action="store_true", help="the offline benchmark (no RL): see the module docstring")
    p.add_argument("--task", action="append", default=[], help="task (repeatable; --offline)")
    p.add_argument("--seed", action="append", type=int, default=[], help="tavi run seed (repeatable; default 0)")
    p.add_argument("--variation", default="physics", choices=("physics", "full"))
    p.add_argument("--loss", default="tavi", help="image encoder loss (tavi, contrastive, joint, byol, bc)")
    p.add_argument("--encoder-arg", action="append", default=[], metavar="KEY=VALUE",
                   help="a train_command setting (e.g. augment=true, joint_weight=5, steps=3000)")
    p.add_argument("--demos", type=int, default=19, help="demonstrations besides the expert's (tavi run: 19)")
    p.add_argument("--eval-conditions", type=int, default=10, help="how many of the regime's evaluation conditions")
    p.add_argument("--random-conditions", type=int, default=6, help="random conditions of the full regime")
    p.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    p.add_argument("--out", default=None, help="write the offline results as JSON here")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    log.setLevel(logging.INFO)
    try:
        if args.offline:
            rows = offline_main(args)
            if args.json:
                print(json.dumps(rows))
            else:
                print(f"{'task':16s} {'seed':>4s} {'loss':12s} {'conditions':10s} {'S/B/D/M':>12s} {'all':>6s} "
                      f"{'broken':>6s} {'dropped':>7s} {'missed':>6s}")
                for r in rows:
                    for part, x in (("all", r), (args.variation, r["eval"]), ("random", r["random"])):
                        if x is None:
                            continue
                        c = x["counts"]
                        n = f"{c['success']}/{c['broken']}/{c['dropped']}/{c['missed']}"
                        print(f"{r['task']:16s} {r['seed']:4d} {r['loss']:12s} {part:10s} {n:>12s} "
                              f"{_fmt(x['auroc_all']):>6s} {_fmt(x['auroc_broken']):>6s} "
                              f"{_fmt(x['auroc_dropped']):>7s} {_fmt(x['auroc_missed']):>6s}")
            return 0
        if not args.runs:
            raise InputError("give training run directories, or --offline --task T")
        rows = []
        for r in args.runs:
            if args.rescore:
                rows += [{"run": r, **row} for row in rescore_run(r, args.rescore)]
            else:
                task, hist = run_history(r)
                rows.append({"run": r, "task": task, **reward_ranking(hist)})
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(rows))
        return 0
    enc = f"{'encoder':24s} " if args.rescore else ""
    print(f"{'run':40s} {'task':16s} {enc}{'eps':>4s} {'succ':>4s} {'AUROC all':>9s} {'broken':>6s} "
          f"{'AUROC broken':>12s} {'AUROC other':>11s}")
    for r in rows:
        enc = f"{Path(r['encoder']).name[-24:]:24s} " if args.rescore else ""
        print(f"{r['run'][-40:]:40s} {r['task']:16s} {enc}{r['episodes']:4d} {r['successes']:4d} "
              f"{_fmt(r['auroc_all']):>9s} {r.get('broken', '—')!s:>6s} {_fmt(r.get('auroc_broken')):>12s} "
              f"{_fmt(r.get('auroc_other')):>11s}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
