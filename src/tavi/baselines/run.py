"""One offline-baseline run: the task's demos → the TAVI image encoder → T-Dex or BC-BeT → evaluation.

:func:`run_baseline` is the entry point that ``tavi run --method tdex|bet`` wraps. ``python -m tavi.baselines.run``
is a thin command line over it (for measurements; prints the results as JSON).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from dataclasses import asdict, fields
from pathlib import Path

from ..io import InputError, atomic_file, check_output_dir

log = logging.getLogger(__name__)

METHODS = ("tdex", "bet")
#: scripted demos besides the expert demo, as ``tavi encoder train`` / ``tavi run`` make them
N_EXTRA_DEMOS = 19
#: ``quick=True`` sizes: the encoder as ``tavi run --quick`` trains it (4 extra demos, 30 steps), few BeT steps
QUICK = {"demos": 4, "encoder_steps": 30, "bet_steps": 40, "play_episodes": 4}
TACTILE_CHOICES = ("sums", "byol")


def _config(cls, given, method: str, **overrides):
    """A TDexConfig/BeTConfig from None, a dict of its fields, or an instance; unknown fields are an InputError."""
    if given is None:
        given = {}
    if isinstance(given, cls):
        given = asdict(given)
    if not isinstance(given, dict):
        raise InputError(f"{method} settings must be a dict of {cls.__name__} fields, got {type(given).__name__}")
    allowed = {f.name for f in fields(cls)}
    bad = sorted(set(given) - allowed)
    if bad:
        raise InputError(f"unknown {method} settings {bad}; allowed: {sorted(allowed)}")
    merged = {**overrides, **given}
    if "modalities" in merged:
        merged["modalities"] = tuple(merged["modalities"])
    try:
        return cls(**merged)
    except TypeError as e:
        raise InputError(f"bad {method} settings: {e}") from None


def _check_demos(demos) -> list:
    from ..data.preprocess import AlignedDemo

    demos = list(demos)
    if not demos:
        raise InputError("demos: an empty list was given, expected AlignedDemo demonstrations")
    for i, d in enumerate(demos):
        if not isinstance(d, AlignedDemo):
            raise InputError(f"demos[{i}]: expected a tavi.data.AlignedDemo, got {type(d).__name__}")
    sizes = {d.image.shape[1:3] for d in demos}
    if len(sizes) != 1 or next(iter(sizes))[0] != next(iter(sizes))[1]:
        raise InputError(f"demos: all images must be square and of one size, got sizes {sorted(sizes)}")
    return demos


def _load_encoder_file(path, modality: str):
    from ..encoders.encoder import EncoderFileError, load_encoder

    try:
        enc = load_encoder(path)
    except EncoderFileError as e:
        raise InputError(str(e)) from None
    if enc.modality != modality:
        raise InputError(f"{path}: expected a {modality} encoder, this is a {enc.modality} encoder")
    return enc


def _train_image_encoder_on(demos, path: Path, seed: int, quick: bool, task: str, progress: bool):
    """The TAVI image encoder trained on given demos with ``tavi encoder train``'s defaults (still frames dropped,
    10 % of demos held out)."""
    from ..encoders.data import drop_still_frames, split_by_demo
    from ..encoders.encoder import save_encoder
    from ..encoders.train import TrainConfig, train_image_encoder

    cfg = TrainConfig(loss="tavi", seed=seed, image_size=int(demos[0].image.shape[1]),
                      **({"steps": QUICK["encoder_steps"]} if quick else {}))
    train, val = split_by_demo([drop_still_frames(d) for d in demos], 0.1, seed)
    enc, _ = train_image_encoder(train, cfg, val, task=task, progress=progress)
    save_encoder(enc, path)
    return enc


def run_baseline(method: str, task: str, out: str | os.PathLike, seed: int = 0, quick: bool = False,
                 demos: list | None = None, *, image_encoder: str | os.PathLike | None = None,
                 tactile: str = "sums", settings: dict | None = None, n_demos: int = N_EXTRA_DEMOS,
                 overwrite: bool = False, torch_threads: int = 1, progress: bool = True,
                 camera_shift: str = "none", variation: str = "full") -> dict:
    """Fit an offline baseline on a task's demonstrations and evaluate it at the task's 10 evaluation placements.

    Args:
        method: ``"tdex"`` (nearest-neighbour imitation) or ``"bet"`` (BC-BeT).
        task: task name.
        out: run directory (created; a finished run, i.e. an existing ``results.json``, needs ``overwrite``).
        seed: seeds the demos, the encoders, the baseline's training and sampling and the evaluation.
        quick: tiny sizes (5 demos, 30 encoder steps, 40 BeT steps): checks that everything runs (< 1 min).
        demos: :class:`tavi.data.AlignedDemo` s to use instead of the task's scripted ones (the expert demo
            and ``n_demos`` more at training placements, made as the encoder training makes them).
        image_encoder: an image encoder file to use instead of training the TAVI encoder (e.g. the one of a
            ``tavi run`` or of the other baseline on the same task and seed).
        tactile: ``"sums"`` (per-pad force sums, ``tavi run``'s default tactile input), ``"byol"`` (train the BYOL
            tactile encoder on the task's play data) or a tactile encoder file.
        settings: :class:`~tavi.baselines.tdex.TDexConfig` / :class:`~tavi.baselines.bet.BeTConfig` fields.
        n_demos: scripted demos besides the expert demo (when ``demos`` is None).
        camera_shift: the camera moved for the evaluation, not for the demos (paper Table IV;
            :func:`tavi.tasks.camera.parse_camera_shift`).
        variation: the evaluation's regime, ``"full"`` or ``"physics"`` (:data:`tavi.tasks.VARIATIONS`); the
            demos are the expert's at nominal physics either way.
        torch_threads: torch CPU threads for the whole run (0: leave torch's setting); one by default, as for
            ``tavi run`` (small networks on a busy CPU are many times slower with two threads).

    Writes into ``out``: ``encoders/`` (the encoders trained, the demo cache), ``policy/`` (the fitted baseline,
    loadable with ``TDexPolicy.load`` / ``BeTPolicy.load``) and ``results.json`` (task, method, seed,
    success_rate, successes, episodes, per_episode, wall_s, and the settings and timings: demo_s, encoder_s, fit_s,
        eval_s).

    Returns:
        the contents of ``results.json``.
    """
    from ..tasks import TASK_NAMES, VARIATIONS
    from .bet import BeTConfig
    from .tdex import TDexConfig

    t0 = time.perf_counter()
    # ---- every setting is checked before any work
    if method not in METHODS:
        raise InputError(f"unknown baseline method {method!r}; expected one of {', '.join(METHODS)}")
    if task not in TASK_NAMES:
        raise InputError(f"unknown task {task!r}; known tasks: {', '.join(TASK_NAMES)}")
    from ..tasks.camera import parse_camera_shift

    try:
        parse_camera_shift(camera_shift)
    except ValueError as e:
        raise InputError(str(e)) from None
    if variation not in VARIATIONS:
        raise InputError(f"variation must be one of {', '.join(VARIATIONS)}, got {variation!r}")
    if not isinstance(n_demos, int) or n_demos < 0:
        raise InputError(f"n_demos must be an integer ≥ 0, got {n_demos!r}")
    if method == "tdex":
        cfg = _config(TDexConfig, settings, method)
    else:
        cfg = _config(BeTConfig, settings, method, seed=seed, **({"steps": QUICK["bet_steps"]} if quick else {}))
    out = check_output_dir(out, existing_ok=True)
    if (out / "results.json").exists() and not overwrite:
        raise InputError(f"{out / 'results.json'}: the run is finished (overwrite=True, --overwrite, runs it again)")
    if tactile not in TACTILE_CHOICES and not Path(tactile).is_file():
        raise InputError(f"tactile must be one of {TACTILE_CHOICES} or a tactile encoder file; {tactile} is neither")
    given_demos = demos is not None
    if given_demos:
        demos = _check_demos(demos)
    img_enc = None
    if image_encoder is not None and "image" in cfg.modalities:
        img_enc = _load_encoder_file(image_encoder, "image")
    tac_enc = None
    if tactile not in TACTILE_CHOICES and "tactile" in cfg.modalities:
        tac_enc = _load_encoder_file(tactile, "tactile")
    out.mkdir(parents=True, exist_ok=True)
    root = out / "encoders"
    if torch_threads:
        import torch

        torch.set_num_threads(torch_threads)
    n_extra = QUICK["demos"] if quick else n_demos

    # ---- 1. the demonstrations
    t_demo = time.perf_counter()
    if demos is None:
        from ..encoders.cli import load_or_collect_demos

        demos = load_or_collect_demos(task, n_extra, seed, root / task / "cache", progress)
    t_demo = time.perf_counter() - t_demo
    image_size = int(demos[0].image.shape[1])

    # ---- 2. the encoders (the image encoder as `tavi run` trains it)
    t_enc = time.perf_counter()
    if "image" in cfg.modalities and img_enc is None:
        path = root / "image_tavi.pt"
        if given_demos:  # trained on the given demos, with the same settings as train_command
            _train_image_encoder_on(demos, path, seed, quick, task, progress)
        else:
            from ..encoders.cli import train_command

            enc_kwargs = {"demos": QUICK["demos"], "steps": QUICK["encoder_steps"]} if quick else {"demos": n_extra}
            train_command(task, "image", "tavi", out=path, seed=seed, root=root, progress=progress, **enc_kwargs)
        img_enc = _load_encoder_file(path, "image")
        image_encoder = path
    if img_enc is not None and int(img_enc.config["image_size"]) != image_size:
        raise InputError(f"{image_encoder}: the image encoder takes {img_enc.config['image_size']}² images, the "
                         f"demos have {image_size}²")
    if tactile == "byol" and "tactile" in cfg.modalities:
        from ..encoders.cli import train_command

        path = root / "tactile_byol_image.pt"
        tk = {"play_episodes": QUICK["play_episodes"], "steps": QUICK["encoder_steps"]} if quick else {}
        train_command(task, "tactile", "byol", out=path, seed=seed, root=root, progress=progress, **tk)
        tac_enc = _load_encoder_file(path, "tactile")
    t_enc = time.perf_counter() - t_enc

    # ---- 3. the baseline
    t_fit = time.perf_counter()
    history = None
    if method == "tdex":
        from .tdex import fit_tdex

        policy = fit_tdex(demos, img_enc, tac_enc, cfg)
    else:
        from .bet import fit_bet

        policy, history = fit_bet(demos, img_enc, tac_enc, cfg, progress=progress)
    t_fit = time.perf_counter() - t_fit
    policy.save(out / "policy", overwrite=True)

    # ---- 4. evaluation at the 10 evaluation placements
    from ..envs import TaviEnv
    from ..evaluation import evaluate

    t_eval = time.perf_counter()
    env = TaviEnv(task, image_size=image_size, render_image="image" in cfg.modalities, camera_shift=camera_shift,
                  camera_seed=seed, variation=variation)
    try:
        res, _ = evaluate(env, policy, placements="eval", seed=seed)
    finally:
        env.close()
    t_eval = time.perf_counter() - t_eval

    results = {
        "task": task, "method": method, "seed": seed, "quick": quick, "camera_shift": camera_shift,
        "variation": variation,
        "success_rate": res.success_rate, "successes": res.successes, "episodes": res.episodes,
        "per_episode": res.per_episode, "wall_s": round(time.perf_counter() - t0, 1),
        "demo_s": round(t_demo, 1), "encoder_s": round(t_enc, 1), "fit_s": round(t_fit, 1), "eval_s": round(t_eval, 1),
        "demos": len(demos), "demo_frames": int(sum(len(d) for d in demos)),
        "demo_successes": int(sum(bool(d.success) for d in demos)),
        "image_encoder": None if image_encoder is None else str(image_encoder),
        "tactile": "sums" if tac_enc is None else ("byol" if tactile == "byol" else str(tactile)),
        "settings": {**asdict(cfg), "modalities": list(cfg.modalities)},
        "policy": str(out / "policy"),
    }
    if history is not None:
        results["train_loss_last"] = history["loss"][-1]
        results["train_offset_mse_last"] = history["offset_mse"][-1]
        results["train_history"] = {k: history[k] for k in ("step", "loss", "focal", "offset_mse")}
    with atomic_file(out / "results.json") as tmp:
        tmp.write_text(json.dumps(results, indent=2) + "\n")
    log.info("%s on %s, seed %d: %d/%d successes in %.0f s", method, task, seed, res.successes, res.episodes,
             results["wall_s"])
    return results


def main(argv: list[str] | None = None) -> int:
    """``python -m tavi.baselines.run --method tdex|bet --task T --out DIR [--seed N] [--quick]``."""
    from ..tasks import DEFAULT_TASK, TASK_NAMES

    p = argparse.ArgumentParser(prog="python -m tavi.baselines.run", description=__doc__.splitlines()[0])
    p.add_argument("--method", choices=METHODS, required=True)
    p.add_argument("--task", default=DEFAULT_TASK, choices=TASK_NAMES)
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--image-encoder", help="image encoder file to use instead of training one")
    p.add_argument("--tactile", default="sums", help="sums | byol | a tactile encoder file")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a TDexConfig / BeTConfig field (JSON value), e.g. --set k=10 --set steps=5000")
    p.add_argument("--demos", type=int, default=N_EXTRA_DEMOS, help="scripted demos besides the expert demo")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        settings = {}
        for s in args.set:
            name, sep, value = s.partition("=")
            if not sep:
                raise InputError(f"--set {s!r}: expected NAME=VALUE")
            try:
                settings[name] = json.loads(value)
            except json.JSONDecodeError:
                settings[name] = value
        res = run_baseline(args.method, args.task, args.out, seed=args.seed, quick=args.quick,
                           image_encoder=args.image_encoder, tactile=args.tactile, settings=settings,
                           n_demos=args.demos,
                           overwrite=args.overwrite, progress=not args.no_progress)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in res.items() if k != "per_episode"}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
