"""``tavi encoder train`` and ``tavi encoder eval``: thin wrappers over :mod:`tavi.encoders`."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

from .. import argtypes as at

log = logging.getLogger(__name__)

DEFAULT_ROOT = Path("runs/encoders")
#: Sizes of ``--quick`` runs (smoke tests of the commands, not meaningful encoders).
QUICK = {"demos": 3, "steps": 30, "play_episodes": 4, "rollouts": 8}
#: Image encoder losses (same as ``tavi.encoders.train.IMAGE_LOSSES``; repeated so that building the parser does
#: not import torch).
LOSSES = ("tavi", "contrastive", "joint", "byol", "bc")


def _task_names():
    from ..tasks import DEFAULT_TASK, TASK_NAMES

    return DEFAULT_TASK, TASK_NAMES


def demo_cache_path(task: str, n_extra: int, seed: int, cache_dir: Path) -> Path:
    """``cache_dir/demos_<task>_n<N>_s<seed>_<hash>.npz``; the hash is the task's fingerprint (its code, the
    scene and hand code, its settings), so a changed task or expert never reuses stale demos."""
    from ..tasks import make_task

    digest = make_task(task).fingerprint()
    return Path(cache_dir) / f"demos_{task}_n{n_extra}_s{seed}_{digest}.npz"


def load_or_collect_demos(task: str, n_extra: int, seed: int, cache_dir: Path, progress: bool = True):
    """Task demos (expert + ``n_extra``), cached as :func:`demo_cache_path`."""
    from ..data.preprocess import AlignedDemo
    from ..io import atomic_file
    from .data import collect_task_demos

    keys = ("images", "hand_joints", "arm_pose", "actions", "tactile")  # the cache's arrays
    attrs = ("image", "hand_joints", "arm_pose", "action", "tactile")  # AlignedDemo's
    path = demo_cache_path(task, n_extra, seed, cache_dir)
    if path.is_file():
        try:
            with np.load(path) as z:
                lengths = z["lengths"]
                cuts = np.cumsum(lengths)[:-1]
                parts = {k: np.split(z[k], cuts) for k in keys}
                return [AlignedDemo.from_arrays(*(parts[k][i] for k in keys), success=bool(z["success"][i]),
                                                name=f"demo_{i:02d}", task=task) for i in range(len(lengths))]
        except (OSError, ValueError, KeyError, EOFError) as e:
            log.warning("%s: unreadable demo cache (%s), collecting the demos again", path, type(e).__name__)
    demos = collect_task_demos(task, n_extra=n_extra, seed=seed, progress=progress)
    with atomic_file(path) as tmp, open(tmp, "wb") as fh:  # a killed run leaves no half-written cache
        np.savez(fh, lengths=np.array([len(d) for d in demos]), success=np.array([d.success for d in demos]),
                 **{k: np.concatenate([getattr(d, a) for d in demos]) for k, a in zip(keys, attrs)})
    return demos


def train_command(task: str, kind: str, loss: str, out: Path | None = None, demos: int = 19, steps: int = 1500,
                  batch_size: int = 64, lr: float = 3e-4, temperature: float = 0.1, joint_weight: float = 20.0,
                  phase_window: float = 0.0, drop_still: bool = True,
                  k: int = 5, val_fraction: float = 0.1, seed: int = 0, threads: int | None = 1,
                  max_minutes: float | None = None, logdir: Path | None = None, tactile_repr: str = "image",
                  play_episodes: int = 40, play_steps: int = 42, weights: str | None = None,
                  augment: bool = True, root: Path = DEFAULT_ROOT, progress: bool = True,
                  overwrite: bool = False, demo=None) -> dict:
    """Train (or, for ``pretrained``, wrap) one encoder and save it; returns a summary dict.

    ``demo``: where an image encoder's frames come from: a demonstration source (a path,
    :func:`tavi.data.training.load_demos`) or a list of :class:`tavi.data.AlignedDemo` (its first stays in the
    training split); None: the task's scripted demonstrations (the expert's and ``demos`` more), recorded once
    and cached under ``root``.

    The outputs are checked first: an existing encoder file ``out`` needs ``overwrite``; ``logdir`` and the
    demo cache under ``root`` may exist (TensorBoard adds an event file; the cache is reused)."""
    from ..io import check_output_dir, check_output_file
    from .encoder import pretrained_resnet18_encoder, save_encoder
    from .train import TrainConfig, train_image_encoder, train_tactile_encoder

    name = f"{kind}_{loss}" if kind == "image" else f"tactile_byol_{tactile_repr}"
    if logdir is None:  # beside the encoder file: the outputs go where --out says
        logdir = Path(out).parent / "tb" / Path(out).stem if out else root / task / "tb" / name
    out = check_output_file(Path(out) if out else root / task / f"{name}.pt", overwrite)
    logdir = check_output_dir(Path(logdir), existing_ok=True)
    check_output_dir(root, existing_ok=True)
    cfg = TrainConfig(loss=loss, steps=steps, batch_size=batch_size, lr=lr, temperature=temperature,
                      phase_window=phase_window,
                      joint_weight=joint_weight, k=k, seed=seed, threads=threads, max_minutes=max_minutes,
                      augment=augment)
    if kind == "image":
        if loss == "pretrained":
            if not weights:
                raise ValueError("--loss pretrained needs --weights FILE (an ImageNet resnet18 state_dict)")
            enc = pretrained_resnet18_encoder(weights, task)
        else:
            from .data import split_by_demo

            if demo is not None:
                from .data import encoder_demos

                all_demos = encoder_demos(demo)
            else:
                all_demos = load_or_collect_demos(task, demos, seed, root / task / "cache", progress)
            if drop_still:  # the paper's preprocessing (10 Hz, still transitions removed)
                from .data import drop_still_frames

                all_demos = [drop_still_frames(d) for d in all_demos]
            train, val = split_by_demo(all_demos, val_fraction, seed)
            enc, _ = train_image_encoder(train, cfg, val, task=task, logdir=logdir, progress=progress)
    elif kind == "tactile":
        if loss != "byol":
            raise ValueError(f"tactile encoders are trained with BYOL (--loss byol), got --loss {loss}")
        from .tactile import collect_play_data

        play = collect_play_data(task, episodes=play_episodes, steps_per_episode=play_steps, seed=seed,
                                 progress=progress)
        enc, _ = train_tactile_encoder(play, cfg, repr_kind=tactile_repr, task=task, val_fraction=val_fraction,
                                       logdir=logdir, progress=progress)
    else:
        raise ValueError(f"--kind must be image or tactile, got {kind!r}")
    path = save_encoder(enc, out)
    keys = ("modality", "backbone", "loss", "task", "out_dim", "train_seconds", "steps_done", "best_val",
            "train_demos", "val_demos", "train_frames", "tactile_repr", "play_frames", "contact_fraction")
    return {"path": str(path), "logdir": str(logdir), **{k: enc.config[k] for k in keys if k in enc.config}}


def eval_command(task: str, encoders: list[str] | None = None, resnet_weights: str | None = None,
                 rollouts: int = 100, seed: int = 1000, out: Path | None = None, train_missing: bool = False,
                 train_kwargs: dict | None = None, references: bool = False, root: Path = DEFAULT_ROOT,
                 progress: bool = True, overwrite: bool = False) -> list[dict]:
    """Reward-quality rows for each encoder (see :mod:`tavi.encoders.reward_quality`); also writes
    ``out/report.json`` and ``out/report.png``. ``references`` adds two reference rows: raw pixels and an
    untrained (randomly initialised) small CNN.

    Checked before any work: ``out`` (it may exist and holds the rollout and feature caches; an existing report
    needs ``overwrite``) and every encoder file."""
    from ..io import atomic_file, check_output_dir, check_output_file
    from .encoder import load_encoder, pretrained_resnet18_encoder
    from .reward_quality import Rollouts, collect_rollouts, file_digest, plot_report, reward_quality
    from .train import IMAGE_LOSSES

    out = check_output_dir(Path(out) if out else root / task / "eval", existing_ok=True)
    for name in ("report.json", "report.png"):
        check_output_file(out / name, overwrite)
    check_output_dir(root, existing_ok=True)
    paths = [Path(p) for p in encoders] if encoders else []
    loaded = {}
    for p in paths:  # unreadable or wrong encoder files fail before the rollouts are collected
        loaded[p] = load_encoder(p)
        if loaded[p].modality != "image":
            raise ValueError(f"{p}: reward quality needs an image encoder, this is a {loaded[p].modality} encoder")
    if not paths:
        for loss in IMAGE_LOSSES:
            p = root / task / f"image_{loss}.pt"
            if not p.is_file() and train_missing:
                train_command(task, "image", loss, out=p, root=root, progress=progress, **(train_kwargs or {}))
            if p.is_file():
                paths.append(p)
        if (root / task / "image_pretrained.pt").is_file():  # made by `train --loss pretrained --weights FILE`
            paths.append(root / task / "image_pretrained.pt")
    if not paths and not resnet_weights:
        raise ValueError(f"no encoders to evaluate: none under {root / task}; pass --encoders, --train-missing or "
                         "--resnet-weights")
    pretrained = pretrained_resnet18_encoder(resnet_weights, task) if resnet_weights else None  # fail early
    rpath = out / f"rollouts_n{rollouts}_s{seed}.npz"
    ro = None
    if rpath.is_file():
        try:
            ro = Rollouts.load(rpath)
        except ValueError as e:
            log.warning("%s; collecting the rollouts again", e)
    if ro is None:
        ro = collect_rollouts(task, rollouts, seed=seed, progress=progress)
        ro.save(rpath)
    rows = []
    for p in paths:
        enc = loaded[p] if p in loaded else load_encoder(p)
        if enc.modality != "image":
            raise ValueError(f"{p}: reward quality needs an image encoder, this is a {enc.modality} encoder")
        m = reward_quality(enc, ro, key=file_digest(p), cache_dir=out / "features")
        name = p.stem[len("image_"):] if p.stem.startswith("image_") else p.stem
        rows.append({"encoder": name, "loss": enc.config.get("loss"), "path": str(p), **m})
    if pretrained is not None:
        m = reward_quality(pretrained, ro, key="resnet18_" + file_digest(resnet_weights), cache_dir=out / "features")
        rows.append({"encoder": "pretrained", "path": str(resnet_weights), **m})
    if references:
        import torch

        from .encoder import Encoder
        from .reward_quality import PixelEncoder

        rows.append({"encoder": "pixels", "path": None, **reward_quality(PixelEncoder(), ro)})
        torch.manual_seed(0)
        rnd = Encoder({"modality": "image", "backbone": "small_cnn", "loss": "random_init", "image_size": 84})
        rows.append({"encoder": "random_init", "path": None, **reward_quality(rnd, ro)})
    for r in rows:
        r["task"] = task
    with atomic_file(out / "report.json") as tmp:
        tmp.write_text(json.dumps(rows, indent=2))
    plot = plot_report(rows, out / "report.png", title=f"{task}: reward quality")
    if plot:
        for r in rows:
            r["plot"] = str(plot)
    return rows


def _sized(args, name: str, default: int) -> int:
    """An explicit ``--NAME`` wins; else the ``--quick`` size, else the default (``--quick`` never overrides)."""
    value = getattr(args, name)
    if value is not None:
        return value
    return QUICK[name] if args.quick and name in QUICK else default


def _cmd_train(args) -> int:
    res = train_command(
        task=args.task, kind=args.kind, loss=args.loss, out=args.out,
        demos=_sized(args, "demos", 19), steps=_sized(args, "steps", 1500),
        batch_size=args.batch_size, lr=args.lr, temperature=args.temperature, joint_weight=args.joint_weight,
        phase_window=args.phase_window, drop_still=not args.keep_still,
        k=args.k, val_fraction=args.val_fraction, seed=args.seed, threads=args.threads or None,
        max_minutes=args.max_minutes, logdir=args.logdir, tactile_repr=args.tactile_repr,
        play_episodes=_sized(args, "play_episodes", 40), play_steps=args.play_steps,
        weights=args.weights, augment=args.augment, root=Path(args.root), progress=not args.no_progress,
        overwrite=args.overwrite)
    print(json.dumps(res) if args.json else json.dumps(res, indent=2))
    return 0


def tactile_eval_command(task: str, encoders: list[str] | None = None, episodes: int = 20, seed: int = 7,
                         root: Path = DEFAULT_ROOT, progress: bool = True) -> list[dict]:
    """Contact probe (:func:`tavi.encoders.tactile.contact_probe`) of tactile encoders on fresh play data (another
    seed than training), with the raw 720-d vector as a reference row."""
    from .encoder import load_encoder
    from .tactile import collect_play_data, contact_probe

    paths = [Path(p) for p in encoders] if encoders else sorted((root / task).glob("tactile_*.pt"))
    if not paths:
        raise ValueError(f"no tactile encoders to evaluate under {root / task}; pass --encoders")
    loaded = {p: load_encoder(p) for p in paths}  # bad encoder files fail before the play data is collected
    for p, enc in loaded.items():
        if enc.modality != "tactile":
            raise ValueError(f"{p}: not a tactile encoder (a {enc.modality} encoder)")
    play = collect_play_data(task, episodes=episodes, seed=seed, progress=progress)
    rows = []
    for p in paths:
        enc = loaded[p]
        rows.append({"task": task, "encoder": p.stem, **contact_probe(enc.encode(play.tactile), play)})
    rows.append({"task": task, "encoder": "raw_720", **contact_probe(play.tactile.reshape(len(play.tactile), -1)
                                                                     + 1e-6, play)})
    return rows


def _cmd_eval(args) -> int:
    q = args.quick
    if args.kind == "tactile":
        if args.out or args.resnet_weights or args.train_missing or args.references:
            raise ValueError("--out, --resnet-weights, --train-missing and --references are for --kind image; "
                             "--kind tactile prints its rows")
        rows = tactile_eval_command(args.task, args.encoders, episodes=5 if q else 20, root=Path(args.root),
                                    progress=not args.no_progress)
        print(json.dumps(rows) if args.json else "\n".join(
            f"{r['task']:16s} {r['encoder']:22s} contact-set acc {r['contact_set_acc']:.3f}  pad acc "
            f"{r['pad_acc']:.3f}  (no-contact baseline {r['majority_set_acc']:.3f})" for r in rows))
        return 0
    train_kwargs = {"demos": _sized(args, "demos", 19), "steps": _sized(args, "steps", 1500),
                    "seed": args.train_seed, "threads": args.threads or None}
    rows = eval_command(task=args.task, encoders=args.encoders, resnet_weights=args.resnet_weights,
                        rollouts=_sized(args, "rollouts", 100), seed=args.seed, out=args.out,
                        train_missing=args.train_missing, train_kwargs=train_kwargs, references=args.references,
                        root=Path(args.root), progress=not args.no_progress, overwrite=args.overwrite)
    if args.json:
        print(json.dumps(rows))
    else:
        for r in rows:
            print(f"{r['task']:16s} {r['encoder']:12s} spearman {r['spearman']:+.3f}  "
                  f"spearman_final {r['spearman_final']:+.3f}  auroc {r['auroc']:.3f}  "
                  f"({r['successes']}/{r['rollouts']} successes)")
    return 0


def _cmd_bench(args) -> int:
    from ..bench.encoders import bench_encode, bench_train

    res = {"encode": bench_encode(args.image_size, args.repeats)}
    if args.train:
        res["train"] = bench_train(args.task, steps=args.steps)
    print(json.dumps(res) if args.json else json.dumps(res, indent=2))
    return 0


def add_encoder_commands(subparsers) -> None:
    """Register ``tavi encoder {train,eval}`` on the top-level CLI's subparsers."""
    default_task, task_names = _task_names()
    enc = subparsers.add_parser("encoder", help="train and evaluate image / tactile encoders")
    sub = enc.add_subparsers(dest="encoder_command", required=True)

    def common(p):
        p.add_argument("--task", default=default_task, choices=task_names)
        p.add_argument("--root", default=str(DEFAULT_ROOT), help="encoders live in ROOT/TASK/ (default %(default)s)")
        p.add_argument("--threads", type=at.count0, default=1, help="torch CPU threads (0: torch default; "
                                                                    "default %(default)s)")
        p.add_argument("--quick", action="store_true",
                       help=f"tiny sizes, to check the command runs ({QUICK}; explicit options win)")
        p.add_argument("--no-progress", action="store_true", help="no progress bars")
        p.add_argument("--json", action="store_true", help="print JSON on one line")
        p.add_argument("--demos", type=at.count0, help="scripted demos besides the expert demo (default 19)")
        p.add_argument("--steps", type=at.count, help="optimiser steps (default 1500)")
        p.add_argument("--overwrite", action="store_true", help="replace an existing encoder file or report")

    t = sub.add_parser("train", help="train one encoder on a task's data and save it")
    common(t)
    t.add_argument("--kind", choices=("image", "tactile"), default="image")
    t.add_argument("--loss", choices=LOSSES + ("pretrained",), default="tavi",
                   help="image: tavi|contrastive|joint|byol|bc|pretrained (needs --weights); tactile: byol")
    t.add_argument("--out", type=Path, help="encoder file (default ROOT/TASK/KIND_LOSS.pt)")
    t.add_argument("--demo", help="image: train on these demonstrations' frames (a tavi-demo file or directory, a "
                                  "tavi-aligned file, a LeRobot export; default: the task's scripted demos)")
    t.add_argument("--logdir", type=Path, help="TensorBoard directory, may exist (default: tb/NAME beside --out, else "
                                                 "ROOT/TASK/tb/NAME)")
    t.add_argument("--batch-size", type=at.int_at_least(2), default=64, help="default %(default)s")
    t.add_argument("--lr", type=at.positive, default=3e-4, help="learning rate (default %(default)s)")
    t.add_argument("--temperature", type=at.positive, default=0.1, help="InfoNCE temperature (default %(default)s)")
    t.add_argument("--keep-still", action="store_true",
                   help="train on every 10 Hz frame (default: drop still transitions, as the paper preprocesses)")
    t.add_argument("--phase-window", type=at.float_in(0.0, 1.0), default=0.0,
                   help="InfoNCE: keys within this fraction of the episode of the anchor's moment are not negatives")
    t.add_argument("--joint-weight", type=at.nonnegative, default=20.0,
                   help="λ of the joint-change loss (tavi; default %(default)s)")
    t.add_argument("--k", type=at.count, default=5, help="time-contrastive offset in subsampled steps "
                                                        "(default %(default)s)")
    t.add_argument("--val-fraction", type=at.float_in(0.0, 1.0, high_open=True), default=0.1,
                   help="fraction of demos held out (default %(default)s)")
    t.add_argument("--seed", type=at.seed, default=0, help="default %(default)s")
    t.add_argument("--max-minutes", type=at.positive, help="stop training after this wall time (default: none)")
    t.add_argument("--tactile-repr", choices=("image", "stack", "raw"), default="image")
    t.add_argument("--play-episodes", type=at.count, help="tactile play episodes to collect (default 40)")
    t.add_argument("--play-steps", type=at.count, default=42, help="steps per play episode (default %(default)s)")
    t.add_argument("--augment", action=argparse.BooleanOptionalAction, default=True,
                   help="random ±4 px image shifts of the training images (default on; not for byol)")
    t.add_argument("--weights", help="ImageNet resnet18 state_dict file (--loss pretrained)")
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("eval", help="offline reward-quality report of image encoders")
    common(e)
    e.add_argument("--encoders", nargs="*", help="encoder files (default: ROOT/TASK/image_<loss>.pt that exist)")
    e.add_argument("--kind", choices=("image", "tactile"), default="image",
                   help="image: reward-quality report; tactile: contact probe on fresh play data")
    e.add_argument("--resnet-weights", help="also evaluate the ImageNet ResNet-18 from this state_dict file")
    e.add_argument("--train-missing", action="store_true", help="first train the default encoders that are missing")
    e.add_argument("--train-seed", type=at.seed, default=0, help="seed of --train-missing training")
    e.add_argument("--references", action="store_true", help="add reference rows: raw pixels, untrained CNN")
    e.add_argument("--rollouts", type=at.count, help="perturbed expert rollouts (default 100)")
    e.add_argument("--seed", type=at.seed, default=1000, help="seed of the rollouts (default %(default)s)")
    e.add_argument("--out", type=Path, help="report directory, also holding the rollout and feature caches "
                                            "(default ROOT/TASK/eval)")
    e.set_defaults(func=_cmd_eval)

    b = sub.add_parser("bench", help="encode latency on one core (and, with --train, TAVI training time)")
    b.add_argument("--task", default=default_task, choices=task_names)
    b.add_argument("--image-size", type=at.pixels, default=84, help="default %(default)s")
    b.add_argument("--repeats", type=at.count, default=200, help="default %(default)s")
    b.add_argument("--train", action="store_true", help="also time training the TAVI encoder (minutes)")
    b.add_argument("--steps", type=at.count, default=1500, help="--train: optimiser steps (default %(default)s)")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=_cmd_bench)
