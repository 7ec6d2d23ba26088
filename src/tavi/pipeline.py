"""The main job (``tavi run`` / ``make run``): the whole method on one simulated task."""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import tyro

from .io import InputError, atomic_file, check_output_dir
from .learner.config import OFFLINE_METHODS, TrainConfig

log = logging.getLogger(__name__)


def write_json(obj, path: str | os.PathLike) -> Path:
    """Write JSON atomically."""
    path = Path(path)
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2) + "\n")
    return path


@dataclass
class RunConfig:
    """``tavi run``: demonstration -> image encoder -> online training -> evaluation -> report, in ``out``.

    Attributes:
        train: the training settings. ``train.image_encoder`` (``--image-encoder FILE``): an image encoder to use
            instead of training one (e.g. one trained on the same demonstrations by another run: a grid of
            ``tavi experiment`` shares one per task and seed); without it ``tavi run`` trains its own.
            ``train.demo`` (``--demo PATH``): the demonstration(s) everything is learnt from
            (:mod:`tavi.data.training`); without it the scripted expert's are recorded into ``out/demos`` (as
            ``tavi demo --extra N`` records them) and used exactly like given ones.
        out: output directory.
        quick: tiny sizes (encoder and RL steps), to check that everything runs in about a minute; they are the
            defaults of the settings, so explicit settings still apply.
        overwrite: replace an existing output directory.
        progress: progress bars.
        image_loss: the image encoder's objective (paper Table II): ``tavi`` (the paper's), ``contrastive``,
            ``joint``, ``byol``, ``bc``, or ``pretrained`` (an ImageNet ResNet-18, from ``pretrained_weights``).
        pretrained_weights: a ResNet-18 state_dict file, for ``image_loss pretrained``.
    """

    train: Annotated[TrainConfig, tyro.conf.arg(name="")] = field(default_factory=TrainConfig)
    out: str = "runs/default"
    quick: bool = False
    overwrite: bool = False
    progress: bool = True
    image_loss: Literal["tavi", "contrastive", "joint", "byol", "bc", "pretrained"] = "tavi"
    pretrained_weights: str | None = None


#: What ``quick`` changes (the defaults of these settings): RL steps, DrQ-v2's warm-up and batch, no videos.
QUICK_STEPS = 300
QUICK_ENCODER = {"demos": 4, "steps": 30}
#: Scripted demonstrations besides the expert's that ``tavi run`` records for the image encoder (without --demo).
EXTRA_DEMOS = 19
#: Where ``tavi run`` records its demonstrations (without --demo), inside ``out``.
DEMO_DIR = "demos"


def quick_train_config(base: TrainConfig | None = None) -> TrainConfig:
    """The quick sizes on top of ``base`` (default: the defaults)."""
    base = base or TrainConfig()
    return replace(base, steps=QUICK_STEPS, video_every=0,
                   drqv2=replace(base.drqv2, seed_steps=100, ou_steps=100, batch_size=64))


def run_main(config: RunConfig) -> dict:
    """The whole method on one task: demonstration -> image encoder -> online training -> evaluation -> report.

    Every stage reads the demonstrations from files: ``config.train.demo``, or, without it, the scripted expert's
    recorded into ``out/demos/`` first (``demo.h5``, ``demo.mp4``, ``extra_NN.h5``), always on the task's ORIGINAL
    object: with ``config.train.object`` a new object (paper §IV-F), the encoder and the reward still come from the
    original object's demonstrations, and training and evaluation run on the new one. Writes into ``config.out``:
    ``encoders/``, ``train/`` (the training run), ``eval/`` videos, ``results.json`` and ``report.html``. Every
    setting, and every given demonstration (:func:`tavi.data.training.check_demo_fits`), is checked before
    anything is written.
    """
    from .data import write_video
    from .data.training import DemoRequirements, base_actions, load_training_demos
    from .envs import make_env
    from .evaluation import OpenLoopPolicy, evaluate
    from .evaluation.report import write_report
    from .io import check_not_input
    from .learner.policy import load_policy
    from .learner.trainer import check_settings, train_tavi
    from .reward.ranking import reward_ranking

    t0 = time.perf_counter()
    cfg, out = config.train, Path(config.out)
    if cfg.method in OFFLINE_METHODS:
        return _run_offline(config)
    if config.image_loss == "pretrained" and not (config.pretrained_weights
                                                  and Path(config.pretrained_weights).is_file()):
        raise InputError("image_loss pretrained needs --pretrained-weights FILE (an ImageNet ResNet-18 state_dict)")
    given_encoder = None
    if cfg.image_encoder:
        given_encoder = _check_image_encoder(cfg.image_encoder, config.image_loss, cfg.image_size)
    if cfg.tactile_encoder and not Path(cfg.tactile_encoder).is_file():
        raise InputError(f"tactile_encoder: encoder file not found: {cfg.tactile_encoder}")
    task_obj = check_settings(cfg)
    req = DemoRequirements.of_task(task_obj, cfg.image_size)
    demos = None
    if cfg.demo:  # a given demonstration: read and checked before anything is written
        check_not_input(out, [cfg.demo], "output directory")
        demos = load_training_demos(cfg.demo, req)
    check_output_dir(out, overwrite=config.overwrite)
    if config.overwrite and out.is_dir() and any(out.iterdir()):
        if not (out / "results.json").exists() and not (out / "train").exists():
            raise InputError(f"{out}: not a tavi run output directory; --overwrite replaces only one")
        import shutil

        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    task, seed = cfg.task, cfg.seed

    # 1. the demonstrations: given, or the scripted expert's recorded into files, which are then the only source
    demo_path = Path(cfg.demo) if cfg.demo else out / DEMO_DIR
    if demos is None:
        demos = record_demos(task, demo_path, seed, config.quick, cfg.image_size, req)
    t_demo = time.perf_counter() - t0

    # 2. the image encoder (TAVI loss) on the demonstrations' frames, unless one is given
    if given_encoder is None:
        enc = train_image_encoder(task, demos, out / "encoders", seed, config.quick, config.image_loss,
                                  config.pretrained_weights, config.progress)
    else:
        enc = {"path": given_encoder}
        log.info("image encoder given: %s (not trained here)", given_encoder)
    t_enc = time.perf_counter() - t0

    # 3. online residual RL with the OT reward against the first demonstration
    cfg = replace(cfg, image_encoder=str(enc["path"]), demo=str(demo_path))
    trainer = train_tavi(cfg, out / "train", progress=config.progress)
    t_train = time.perf_counter() - t0 - t_enc
    t_eval = time.perf_counter()

    # 4. evaluation at the 10 evaluation conditions: the trained policy against its open-loop base policy
    policy = load_policy(out / "train")
    robot = {"robot": cfg.robot, "reset": cfg.reset, "success": cfg.success, "timeout": cfg.robot_timeout,
             "camera_shift": cfg.camera_shift, "camera_seed": seed}
    eval_env = make_env(trainer.task, image_size=cfg.image_size, **robot)
    tavi_res, eps = evaluate(eval_env, policy, placements="eval", seed=seed, video_episodes=2, final_frames=True)
    videos = [str(write_video(ep.frames, out / "eval" / f"tavi_{i:02d}.mp4")) for i, ep in enumerate(eps[:2])]
    fast = make_env(trainer.task, render_image=False, **robot)  # the base needs no image input
    base = base_actions(demos[0])
    base_res, base_eps = evaluate(fast, OpenLoopPolicy(base), placements="eval", seed=seed, final_frames=True)
    final_frames = {"TAVI": [ep.frames[-1] for ep in eps], "open-loop base policy": [ep.frames[-1] for ep in base_eps]}
    for e in (eval_env, fast):
        e.close()

    wall, t_eval = time.perf_counter() - t0, time.perf_counter() - t_eval
    results = {
        "task": task, "object": cfg.object, "method": cfg.method, "learner": cfg.learner, "variation": cfg.variation,
        "camera_shift": cfg.camera_shift,
        "policy_inputs": list(cfg.inputs), "reward_features": cfg.reward, "seed": seed, "quick": config.quick,
        "success_rate": tavi_res.success_rate, "base_success_rate": base_res.success_rate,
        "successes": tavi_res.successes, "base_successes": base_res.successes, "episodes": tavi_res.episodes,
        "env_steps": trainer.global_step, "train_episodes": trainer.episode,
        "train_success_last20": float(np.mean([h["success"] for h in trainer.history[-20:]])),
        "reward_ranking": reward_ranking(trainer.history),
        "demo": os.path.relpath(demo_path, out) if demo_path.resolve().is_relative_to(out.resolve())
        else str(demo_path.resolve()),
        "demos": len(demos), "demo_steps": len(base),
        "encoder": os.path.relpath(enc["path"], out) if given_encoder is None else str(given_encoder),
        "encoder_given": given_encoder is not None, "wall_s": round(wall, 1), "demo_s": round(t_demo, 1),
        "encoder_s": round(t_enc - t_demo, 1), "train_s": round(t_train, 1), "eval_s": round(t_eval, 1),
        "train_config": trainer.config.to_dict(),
        "per_episode": {"tavi": tavi_res.per_episode, "openloop": base_res.per_episode},
        "image_loss": config.image_loss,
    }
    write_json(results, out / "results.json")
    table = {"TAVI": {"successes": tavi_res.successes, "episodes": tavi_res.episodes},
             "open-loop base policy": {"successes": base_res.successes, "episodes": base_res.episodes}}
    nominal = trainer.task.config.nominal
    report = {**results, "table": table, "nominal": [nominal.x, nominal.y, nominal.yaw],
              "per_episode": {"TAVI": tavi_res.per_episode, "open-loop base policy": base_res.per_episode}}
    write_report(out, report, trainer.history, trainer.examples, video=videos[0] if videos else None,
                 final_frames=final_frames, expert_final=np.asarray(demos[0].image[-1]))
    return results


def record_demos(task: str, demo_dir: Path, seed: int, quick: bool = False, image_size: int = 84,
                 requirements=None) -> list:
    """``tavi run``'s demonstrations without ``--demo``: the scripted expert's nominal one and
    :data:`EXTRA_DEMOS` more (:data:`QUICK_ENCODER` ``["demos"]`` with ``quick``) recorded into ``demo_dir``, on the
    task's original object; returns them as read back from the files (checked against ``requirements``, a
    :class:`~tavi.data.training.DemoRequirements`; default: the task's)."""
    from .data.record import record_task_demos
    from .data.training import DemoRequirements, load_training_demos
    from .tasks import make_task

    extra = QUICK_ENCODER["demos"] if quick else EXTRA_DEMOS
    rec = record_task_demos(task, demo_dir, extra=extra, seed=seed, image_size=image_size, video=True)
    log.info("recorded %s demonstrations (original object) into %s: expert %d steps, success=%s", task, demo_dir,
             rec["steps"], rec["success"])
    return load_training_demos(demo_dir, requirements or DemoRequirements.of_task(make_task(task), image_size))


def train_image_encoder(task: str, demos: list, root: Path, seed: int, quick: bool = False, image_loss: str = "tavi",
                        pretrained_weights: str | None = None, progress: bool = False) -> dict:
    """``tavi run``'s image encoder: ``image_loss`` on the frames of ``demos``, saved as
    ``root/image_LOSS.pt`` (its TensorBoard logs below ``root``); returns :func:`~tavi.encoders.cli.train_command`'s
    summary (``path``...)."""
    from .encoders.cli import train_command

    kwargs = {k: v for k, v in QUICK_ENCODER.items() if k != "demos"} if quick else {}
    return train_command(task, "image", image_loss, out=Path(root) / f"image_{image_loss}.pt", seed=seed, root=root,
                         progress=progress, weights=pretrained_weights, demo=demos, **kwargs)


def _check_image_encoder(path: str, image_loss: str, image_size: int) -> Path:
    """The absolute path of a given image encoder file, checked: an image encoder of ``image_loss`` for
    ``image_size``² images (raises InputError naming the file and what it holds otherwise)."""
    from .encoders.encoder import EncoderFileError, load_encoder

    p = Path(path)
    if not p.is_file():
        raise InputError(f"image_encoder: encoder file not found: {path}")
    try:
        enc = load_encoder(p, device="cpu")
    except EncoderFileError as e:
        raise InputError(f"image_encoder: not an encoder file: {e}") from None
    c = enc.config
    if c.get("modality") != "image":
        raise InputError(f"image_encoder: {path}: a {c.get('modality')} encoder, expected an image encoder")
    if c.get("loss", image_loss) != image_loss:
        raise InputError(f"image_encoder: {path}: trained with loss {c.get('loss')}, but image_loss is {image_loss}")
    if int(c.get("image_size", image_size)) != image_size:
        raise InputError(f"image_encoder: {path}: for {c.get('image_size')}² images, the run uses {image_size}²")
    return p.resolve()


def _run_offline(config: RunConfig) -> dict:
    """``tavi run --method tdex|bet``: the offline baseline fitted on the task's demonstrations
    (:func:`tavi.baselines.run.run_baseline`), evaluated at the same conditions."""
    from .baselines.run import run_baseline

    from .tasks import ORIGINAL_OBJECT

    cfg = config.train
    if config.image_loss != "tavi":
        raise InputError(f"method {cfg.method} uses the TAVI image encoder (as in the paper); give no image_loss")
    if cfg.object != ORIGINAL_OBJECT:
        raise InputError(f"--object {cfg.object}: the offline baseline {cfg.method} is evaluated on the original object "
                         f"only; run a new object with an online method")
    demos = None
    if cfg.demo:  # the baseline is fitted on the given demonstrations (all of them)
        from .data.training import DemoRequirements, load_training_demos
        from .tasks import make_task

        demos = load_training_demos(cfg.demo, DemoRequirements.of_task(make_task(cfg.task), cfg.image_size))
    encoder = None
    if cfg.image_encoder:
        encoder = _check_image_encoder(cfg.image_encoder, "tavi", cfg.image_size)
    return run_baseline(cfg.method, cfg.task, config.out, seed=cfg.seed, quick=config.quick, demos=demos,
                        image_encoder=encoder, overwrite=config.overwrite, progress=config.progress,
                        camera_shift=cfg.camera_shift,
                        variation=cfg.variation)


def demo_actions(task: str, seed: int = 0) -> np.ndarray:
    """(T, 23) the base actions of the scripted expert's nominal demonstration, recorded on the fly (no images
    needed) and aligned exactly as a demonstration file is (:func:`tavi.data.training.base_actions`)."""
    from .data import record_demo
    from .data.training import base_actions, demo_from_memory
    from .envs import TaviEnv

    env = TaviEnv(task, render_image=False)
    try:
        demo, _ = record_demo(env, seed=seed)
    finally:
        env.close()
    return base_actions(demo_from_memory(demo))
