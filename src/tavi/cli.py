"""Command-line interface: ``tavi <command>``. Every command is a thin wrapper over an importable function."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

from .tasks import DEFAULT_TASK, TASK_NAMES


def _add_task(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", default=DEFAULT_TASK, choices=TASK_NAMES, help="task name (default: %(default)s)")


def cmd_demo(args) -> int:
    from .data import record_demo, save_demo, write_video
    from .envs import TaviEnv

    env = TaviEnv(args.task, image_size=args.image_size, render_mode="rgb_array" if args.video else None)
    demo, frames = record_demo(env, seed=args.seed, video=args.video)
    out = Path(args.out)
    path = save_demo(demo, out / "demo.h5")
    summary = {"task": args.task, "path": str(path), "steps": len(demo), "success": demo.metadata["success"],
               "placement": demo.metadata["placement"]}
    if args.video:
        summary["video"] = str(write_video(frames, out / "demo.mp4"))
    env.close()
    print(json.dumps(summary, indent=None if args.json else 2))
    return 0


def cmd_eval(args) -> int:
    from .envs import TaviEnv
    from .evaluation import ExpertPolicy, OpenLoopPolicy, evaluate
    from .pipeline import demo_actions, write_json

    if args.policy == "expert":
        env = TaviEnv(args.task, render_image=False, render_mode="rgb_array" if args.video_dir else None)
        policy = ExpertPolicy(env.task)
    elif args.policy == "openloop":
        if args.demo:
            from .data import load_demo

            demo = load_demo(args.demo)
            if demo.task != args.task:
                raise SystemExit(f"error: {args.demo} is a demonstration of {demo.task!r}, not {args.task!r}")
            actions = demo.actions
        else:
            actions = demo_actions(args.task, seed=args.seed)
        env = TaviEnv(args.task, render_image=False, render_mode="rgb_array" if args.video_dir else None)
        policy = OpenLoopPolicy(actions)
    else:
        from .learner.policy import load_policy

        if not Path(args.policy).is_dir():
            raise SystemExit(f"error: unknown policy {args.policy!r}; use 'expert', 'openloop' or a run directory")
        policy = load_policy(args.policy)
        if policy.task != args.task:
            raise SystemExit(f"error: {args.policy} was trained on {policy.task!r}, not {args.task!r}")
        env = TaviEnv(args.task, image_size=policy.image_size,
                      render_mode="rgb_array" if args.video_dir else None)
    n_video = args.videos if args.video_dir else 0
    res, episodes = evaluate(env, policy, placements=args.placements, seed=args.seed, episodes=args.episodes,
                             video_episodes=n_video)
    out = res.to_dict()
    if args.video_dir:
        from .data import write_video

        out["videos"] = [str(write_video(ep.frames, Path(args.video_dir) / f"episode_{i:02d}.mp4"))
                         for i, ep in enumerate(episodes[:n_video])]
    env.close()
    if args.out:
        write_json(out, args.out)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{res.task} {res.policy} on {res.placements} placements: {res.successes}/{res.episodes} successes")
    return 0


class _PassThrough(argparse.ArgumentParser):
    """A sub-command parser that hands all its arguments on (as ``rest``) to tyro, except ``-v``/``--verbose``."""

    def parse_known_args(self, args=None, namespace=None):
        ns = argparse.Namespace() if namespace is None else namespace
        for k, v in self._defaults.items():
            setattr(ns, k, v)
        args = list(args or [])
        ns.rest = [a for a in args if a not in ("-v", "--verbose")]
        if len(ns.rest) != len(args):
            ns.verbose = True
        return ns, []


def cmd_train(args) -> int:
    from .io import InputError
    from .learner.commands import TrainCommand, check_sections, tyro_parse
    from .learner.config import TrainConfig
    from .learner.trainer import train_tavi

    argv = list(args.rest)
    cmd = tyro_parse(TrainCommand, argv, "tavi train")
    if cmd.resume:
        given = {k for k, v in cmd.train.to_dict().items() if v != TrainConfig().to_dict()[k]} - {"steps"}
        if given:
            raise InputError(f"--resume continues the run with its own settings; got {', '.join(sorted(given))} "
                             "(only --steps may extend it)")
        if cmd.overwrite:
            raise InputError("--resume and --overwrite exclude each other")
        steps = cmd.train.steps if any(a == "--steps" or a.startswith("--steps=") for a in argv) else None
        trainer = train_tavi(None, cmd.out, resume=True, progress=cmd.progress, steps=steps)
    else:
        check_sections(cmd.train)
        trainer = train_tavi(cmd.train, cmd.out, overwrite=cmd.overwrite, progress=cmd.progress)
    last = trainer.history[-10:]
    print(json.dumps({"run_dir": str(cmd.out), "episodes": trainer.episode, "env_steps": trainer.global_step,
                      "last10_success": sum(e["success"] for e in last), "last10_reward": float(np.mean(
                          [e["reward"] for e in last])) if last else None}))
    return 0


def cmd_run(args) -> int:
    from .learner.commands import check_sections, tyro_parse
    from .pipeline import RunConfig, quick_train_config, run_main

    argv = list(args.rest)
    quick = "--quick" in argv
    default = RunConfig(train=quick_train_config(), quick=True) if quick else None
    cfg = tyro_parse(RunConfig, argv, "tavi run", default=default)
    check_sections(cfg.train, default.train if default else None)
    res = run_main(cfg)
    print(json.dumps({k: v for k, v in res.items() if k != "per_episode"}, indent=2))
    return 0


def cmd_bench(args) -> int:
    if args.what == "sim":
        from .bench.sim import bench_sim

        res = bench_sim(task=args.task, episodes=args.episodes, image_size=args.image_size)
    elif args.what == "preprocess":
        from .bench.preprocess import bench_preprocess

        res = bench_preprocess(duration_s=args.duration, image_size=args.image_size)
    elif args.what == "learner":
        import torch

        from .learner.gym_train import train_gym

        torch.set_num_threads(1)
        res = train_gym(env_id=args.env, steps=args.steps, seed=args.seed)
        if args.json:
            res.pop("returns")
    else:  # argparse restricts the choices
        raise SystemExit(f"error: unknown benchmark {args.what!r}")
    print(json.dumps(res) if args.json else json.dumps(res, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tavi", description="TAVI: tactile dexterity from visual incentives")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress at INFO level")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="record the expert demonstration of a task in simulation")
    _add_task(d)
    d.add_argument("--out", required=True, help="output directory (demo.h5, demo.mp4)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--image-size", type=int, default=84)
    d.add_argument("--video", action=argparse.BooleanOptionalAction, default=True, help="also write demo.mp4")
    d.add_argument("--json", action="store_true", help="print the summary on one line")
    d.set_defaults(func=cmd_demo)

    e = sub.add_parser("eval", help="evaluate a policy at the evaluation or random placements")
    _add_task(e)
    e.add_argument("--policy", required=True, help="openloop | expert | a training run directory")
    e.add_argument("--demo", help="demo.h5 to replay (openloop; default: record the nominal expert demo)")
    e.add_argument("--placements", choices=("eval", "random"), default="eval")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--episodes", type=int, default=10, help="number of random placements")
    e.add_argument("--video-dir", help="write mp4s of the first episodes here")
    e.add_argument("--videos", type=int, default=2, help="how many episodes get a video")
    e.add_argument("--out", help="also write the JSON result to this file")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=cmd_eval)

    # train and run: typed settings (tavi.learner.config.TrainConfig, tavi.pipeline.RunConfig) parsed by tyro;
    # `tavi train --help` lists them all (dotted names for the learners' sections: --drqv2.nstep 10)
    for name, func, text in (("train", cmd_train, "online TAVI training in simulation (tavi train --help)"),
                             ("run", cmd_run, "the main job: demo, encoder, training, evaluation (tavi run --help)")):
        t = sub.add_parser(name, help=text, add_help=False)
        t.__class__ = _PassThrough  # every argument after the command goes to tyro
        t.set_defaults(func=func)

    b = sub.add_parser("bench", help="benchmarks")
    b.add_argument("what", choices=("sim", "preprocess", "learner"))
    _add_task(b)
    b.add_argument("--episodes", type=int, default=3)
    b.add_argument("--image-size", type=int, default=84)
    b.add_argument("--duration", type=float, default=120.0, help="preprocess: recording length, s")
    b.add_argument("--env", default="Pendulum-v1", help="learner: a Gymnasium env with Box spaces")
    b.add_argument("--steps", type=int, default=20_000, help="learner: env steps")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=cmd_bench)

    from .data.cli import add_data_commands

    add_data_commands(sub)

    from .encoders.cli import add_encoder_commands

    add_encoder_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return args.func(args)
    except ValueError as e:  # bad input (InputError and the checks' ValueErrors): a clear message, not a traceback
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a failure of the work: one line, the traceback only with -v
        if args.verbose:
            raise
        print(f"error: {type(e).__name__}: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
