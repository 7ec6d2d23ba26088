"""Command-line interface: ``tavi <command>``. Every command is a thin wrapper over an importable function."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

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
        raise SystemExit(f"error: unknown policy {args.policy!r}; use 'expert' or 'openloop'")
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


def cmd_run(args) -> int:
    from .pipeline import run_main

    summary = run_main(task=args.task, out=args.out, seed=args.seed)
    print(json.dumps(summary, indent=2))
    return 0


def cmd_bench(args) -> int:
    if args.what == "sim":
        from .bench.sim import bench_sim

        res = bench_sim(task=args.task, episodes=args.episodes, image_size=args.image_size)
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
    e.add_argument("--policy", required=True, help="openloop | expert")
    e.add_argument("--demo", help="demo.h5 to replay (openloop; default: record the nominal expert demo)")
    e.add_argument("--placements", choices=("eval", "random"), default="eval")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--episodes", type=int, default=10, help="number of random placements")
    e.add_argument("--video-dir", help="write mp4s of the first episodes here")
    e.add_argument("--videos", type=int, default=2, help="how many episodes get a video")
    e.add_argument("--out", help="also write the JSON result to this file")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=cmd_eval)

    r = sub.add_parser("run", help="the main job: demo, replay, evaluation, summary")
    _add_task(r)
    r.add_argument("--out", default="runs/default")
    r.add_argument("--seed", type=int, default=0)
    r.set_defaults(func=cmd_run)

    b = sub.add_parser("bench", help="benchmarks")
    b.add_argument("what", choices=("sim",))
    _add_task(b)
    b.add_argument("--episodes", type=int, default=3)
    b.add_argument("--image-size", type=int, default=84)
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return args.func(args)
    except ValueError as e:  # bad input: a clear message, not a traceback
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
