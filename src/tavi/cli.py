"""Command-line interface: ``tavi <command>``. Every command is a thin wrapper over an importable function."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

from .tasks import DEFAULT_TASK, ORIGINAL_OBJECT, TASK_NAMES


def _add_task(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", default=DEFAULT_TASK, choices=TASK_NAMES, help="task name (default: %(default)s)")


def _add_object(p: argparse.ArgumentParser, text: str) -> None:
    p.add_argument("--object", default=None,
                   help=f"one of the task's objects (paper §IV-F; peg insertion: square, thick, heavy; bowl "
                        f"unstacking: wide, deep, glazed); {text}")


def _task_object(args, default: str = ORIGINAL_OBJECT) -> str:
    """``--object`` (``default`` when not given), checked against ``--task``: an unknown one is refused in one line
    listing the task's objects."""
    from .tasks import check_object

    return check_object(args.task, args.object or default)


def cmd_demo(args) -> int:
    from .data.record import record_task_demos

    summary = record_task_demos(args.task, args.out, extra=args.extra, seed=args.seed, image_size=args.image_size,
                                video=args.video, overwrite=args.overwrite, progress=not args.no_progress,
                                object=_task_object(args))
    if not args.extra:
        summary.pop("demos")
    print(json.dumps(summary, indent=None if args.json else 2))
    return 0


def cmd_eval(args) -> int:
    from .envs import make_env
    from .evaluation import OpenLoopPolicy, evaluate
    from .io import InputError, check_output_dir, check_output_file
    from .pipeline import demo_actions, write_json
    from .tasks import make_task

    # every input and output is checked before the evaluation runs
    policy_dir = None
    if args.policy not in ("expert", "openloop"):
        from .learner.policy import load_policy

        if not Path(args.policy).is_dir():
            raise InputError(f"--policy {args.policy}: not 'expert', 'openloop' or a training run directory")
        policy_dir = load_policy(args.policy)
        if policy_dir.task != args.task:
            raise InputError(f"{args.policy}: trained on {policy_dir.task!r}, not on --task {args.task!r}")
    obj = _task_object(args, policy_dir.object if policy_dir is not None else ORIGINAL_OBJECT)
    if args.out:
        check_output_file(args.out, overwrite=args.overwrite)
    n_video = args.videos if args.video_dir else 0
    if args.video_dir:
        video_dir = check_output_dir(args.video_dir, existing_ok=args.overwrite)
        for i in range(n_video):
            check_output_file(video_dir / f"episode_{i:02d}.mp4", overwrite=args.overwrite)
    if args.demo and args.policy != "openloop":
        raise InputError(f"--demo {args.demo}: only used with --policy openloop, not {args.policy!r}")
    variation = args.variation or "full"
    robot = {"robot": args.robot, "reset": args.reset, "success": args.success, "timeout": args.robot_timeout,
             "camera_shift": args.camera_shift or "none", "camera_seed": args.seed}
    if args.policy == "expert":  # the scripted expert, told each episode's hidden physics (an upper bound)
        from .tasks.touch import PrivilegedExpertPolicy

        env = make_env(make_task(args.task, variation=variation, object=obj), render_image=False, **robot)
        policy = PrivilegedExpertPolicy(env)
    elif args.policy == "openloop":
        if args.demo:  # any demonstration source; its first demonstration's 10 Hz commands
            from .data.training import DemoRequirements, base_actions, load_training_demos

            req = DemoRequirements.of_task(make_task(args.task), image_size=None)  # the replay sees no image
            actions = base_actions(load_training_demos(args.demo, req)[0])
        else:  # the nominal demonstration, recorded on the ORIGINAL object whatever --object is
            actions = demo_actions(args.task, seed=args.seed)
        env = make_env(make_task(args.task, variation=variation, object=obj), render_image=False, **robot)
        policy = OpenLoopPolicy(actions)
    else:
        policy = policy_dir
        robot["camera_shift"] = args.camera_shift or policy.camera_shift
        env = make_env(make_task(args.task, variation=args.variation or policy.variation, object=obj),
                       image_size=policy.image_size, **robot)
    res, episodes = evaluate(env, policy, placements=args.placements, seed=args.seed, episodes=args.episodes,
                             video_episodes=n_video, progress=not args.no_progress)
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
        print(f"{res.task} ({obj}) {res.policy} on {res.placements} placements: {res.successes}/{res.episodes} "
              f"successes")
    return 0


def cmd_sequence(args) -> int:
    from .evaluation.sequence import evaluate_sequence

    res = evaluate_sequence(args.policies, tasks=args.tasks, conditions=args.conditions, seed=args.seed,
                            out=args.out, overwrite=args.overwrite, variation=args.variation, video=args.video,
                            progress=not args.no_progress)
    if args.json:
        print(json.dumps({k: v for k, v in res.items() if k != "per_condition"}))
    else:
        stages = ", ".join(f"{t} {n}/{res['conditions']}" for t, n in zip(res["tasks"], res["stage_successes"]))
        print(f"all {len(res['tasks'])} in a row: {res['all_in_a_row']}/{res['conditions']} ({stages})")
    return 0


def _add_robot_options(p: argparse.ArgumentParser) -> None:
    """``--robot``, ``--reset``, ``--success``, ``--robot-timeout`` (the same settings as ``tavi train``'s)."""
    from . import argtypes as at

    p.add_argument("--robot", help="tcp://HOST:PORT of a robot server (tavi robot serve --sim, or a rig's own); "
                                   "default: the simulation in this process")
    p.add_argument("--reset", choices=("auto", "human"), default="auto",
                   help="who resets the scene between episodes (default: %(default)s: the simulation)")
    p.add_argument("--success", choices=("auto", "human"), default="auto",
                   help="who labels each episode's success (default: %(default)s: the task's test)")
    p.add_argument("--robot-timeout", type=at.positive, default=10.0,
                   help="seconds a robot server has to answer each request (default: %(default)s)")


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
        from .learner.config import RUN_ONLY

        given = {k for k, v in cmd.train.to_dict().items() if v != TrainConfig().to_dict()[k]} - set(RUN_ONLY)
        if given:
            raise InputError(f"--resume continues the run with its own settings; got {', '.join(sorted(given))} "
                             f"(only {', '.join('--' + k.replace('_', '-') for k in RUN_ONLY)} may be given)")
        if cmd.overwrite:
            raise InputError("--resume and --overwrite exclude each other")

        def named(key: str) -> bool:  # given on the command line (a default value given explicitly counts)
            flags = {f"--{key.replace('_', '-')}", f"--no-{key.replace('_', '-')}"}
            return any(a in flags or a.split("=", 1)[0] in flags for a in argv)

        steps = cmd.train.steps if named("steps") else None
        options = {k: getattr(cmd.train, k) for k in RUN_ONLY[1:] if named(k)}
        trainer = train_tavi(None, cmd.out, resume=True, progress=cmd.progress, steps=steps, run_options=options)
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

        res = bench_sim(task=args.task, episodes=args.episodes, image_size=args.image_size, object=_task_object(args))
    elif args.what == "preprocess":
        from .bench.preprocess import bench_preprocess

        res = bench_preprocess(duration_s=args.duration, image_size=args.image_size)
    elif args.what == "learner":
        import gymnasium as gym
        import torch

        from .io import InputError
        from .learner.gym_train import train_gym

        try:
            gym.spec(args.env)
        except gym.error.Error as e:
            raise InputError(f"--env {args.env}: not a registered Gymnasium environment ({e})") from None

        torch.set_num_threads(1)
        res = train_gym(env_id=args.env, steps=args.steps, seed=args.seed)
        if args.json:
            res.pop("returns")
    else:  # argparse restricts the choices
        raise SystemExit(f"error: unknown benchmark {args.what!r}")
    print(json.dumps(res) if args.json else json.dumps(res, indent=2))
    return 0


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line, ``error: tavi demo: argument --seed: ...`` (exit 2)."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def _add_verbose_everywhere(parser: argparse.ArgumentParser) -> None:
    """``-v/--verbose`` after any subcommand as well as before it (``default=SUPPRESS``: a subcommand without the
    flag leaves the top-level value alone)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                if not any("--verbose" in a.option_strings for a in child._actions):
                    child.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS,
                                       help="log progress at INFO level (also accepted before the command)")
                _add_verbose_everywhere(child)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    from . import argtypes as at

    p = _Parser(prog="tavi", description="TAVI: tactile dexterity from visual incentives")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress at INFO level")
    p.add_argument("--version", action="version", version=f"tavi {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="record the expert demonstration of a task in simulation")
    _add_task(d)
    _add_object(d, "the expert adapted to it records the demo (default: the original; tavi run always records on "
                   "the original)")
    d.add_argument("--out", required=True, help="output directory (writes demo.h5 and demo.mp4 into it)")
    d.add_argument("--overwrite", action="store_true", help="replace demo.h5/demo.mp4 in a non-empty --out")
    d.add_argument("--seed", type=at.seed, default=0, help="episode seed (default: %(default)s)")
    d.add_argument("--image-size", type=at.camera_pixels, default=84,
                   help="camera image side, px (default: %(default)s)")
    d.add_argument("--extra", type=at.count0, default=0,
                   help="also record N demonstrations at training placements, extra_01.h5 ... (frames for the image "
                        "encoder; tavi run records 19, 4 with --quick; default: %(default)s)")
    d.add_argument("--video", action=argparse.BooleanOptionalAction, default=True, help="also write demo.mp4")
    d.add_argument("--no-progress", action="store_true", help="no progress bar")
    d.add_argument("--json", action="store_true", help="print the summary on one line")
    d.set_defaults(func=cmd_demo)

    e = sub.add_parser("eval", help="evaluate a policy at the evaluation or random placements")
    _add_task(e)
    e.add_argument("--policy", required=True, help="openloop | expert | a training run directory")
    _add_object(e, "the object evaluated on (default: a trained run's own, else the original; openloop replays the "
                   "original object's demo)")
    e.add_argument("--demo", help="openloop: the demonstration to replay (a tavi-demo file or directory, a "
                                  "tavi-aligned file, a LeRobot export: its first; default: record the nominal "
                                  "expert demo)")
    e.add_argument("--placements", choices=("eval", "random"), default="eval",
                   help="the 10 fixed evaluation conditions, or --episodes random ones drawn with --seed")
    e.add_argument("--variation", choices=("full", "physics"),
                   help="variation regime: full (hidden physics + the task's placement ranges) or physics (hidden "
                        "physics, small placement jitter); default: a trained run's own, else full")
    e.add_argument("--camera-shift", type=at.camera_shift,
                   help="the camera moved (paper Table IV): none, 2cm, 2-10cm (per episode), 12cm+rotation or "
                        "RIGHT,UP,FORWARD[,YAW] (m, deg); default: a trained run's own, else none")
    e.add_argument("--seed", type=at.seed, default=0, help="episode seed (default: %(default)s)")
    e.add_argument("--episodes", type=at.count, default=10,
                   help="number of random placements (default: %(default)s)")
    e.add_argument("--video-dir", help="write mp4s of the first episodes here (default: no videos)")
    e.add_argument("--videos", type=at.count0, default=2, help="how many episodes get a video (default: %(default)s)")
    _add_robot_options(e)
    e.add_argument("--out", help="also write the JSON result to this file (default: print only)")
    e.add_argument("--overwrite", action="store_true", help="replace an existing --out file or --video-dir videos")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=cmd_eval)

    q = sub.add_parser("sequence", help="run policies of several tasks one after another on one table (paper "
                                        "§IV-G, long-horizon)")
    q.add_argument("--policies", nargs="+", required=True, metavar="RUN",
                   help="one per task, in order: a training run directory (or a tavi run output directory), "
                        "openloop or expert")
    q.add_argument("--tasks", nargs="+", choices=TASK_NAMES, metavar="TASK",
                   help="the tasks in order (default: sponge_flipping plier_picking mint_opening)")
    q.add_argument("--conditions", type=at.count, default=10,
                   help="how many of the tasks' 10 evaluation conditions to run (default: %(default)s)")
    q.add_argument("--variation", choices=("full", "physics"),
                   help="every stage's variation regime (default: a trained run's own, else full)")
    q.add_argument("--seed", type=at.seed, default=0, help="episode seed (default: %(default)s)")
    q.add_argument("--out", help="write results.json and report.md (and the video) into this directory (default: print only)")
    q.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    q.add_argument("--video", action="store_true", help="also write sequence_00.mp4 of the first condition")
    q.add_argument("--no-progress", action="store_true", help="no progress bar")
    q.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    q.set_defaults(func=cmd_sequence)

    # train and run: typed settings (tavi.learner.config.TrainConfig, tavi.pipeline.RunConfig) parsed by tyro;
    # `tavi train --help` lists them all (dotted names for the learners' sections: --drqv2.nstep 10)
    for name, func, text in (("train", cmd_train, "online TAVI training in simulation (tavi train --help)"),
                             ("run", cmd_run, "the main job: demo, encoder, training, evaluation (tavi run --help)")):
        t = sub.add_parser(name, help=text, add_help=False)
        t.__class__ = _PassThrough  # every argument after the command goes to tyro
        t.set_defaults(func=func)

    b = sub.add_parser("bench", help="benchmarks (no progress bars: they would perturb the timings)")
    b.add_argument("what", choices=("sim", "preprocess", "learner"))
    _add_task(b)
    _add_object(b, "sim: the object in the scene (default: the original)")
    b.add_argument("--episodes", type=at.count, default=3, help="sim: expert episodes (default: %(default)s)")
    b.add_argument("--image-size", type=at.camera_pixels, default=84,
                   help="camera image side, px (default: %(default)s)")
    b.add_argument("--duration", type=at.positive, default=120.0,
                   help="preprocess: recording length, s (default: %(default)s)")
    b.add_argument("--env", default="Pendulum-v1", help="learner: a Gymnasium env with Box spaces")
    b.add_argument("--steps", type=at.count, default=20_000, help="learner: env steps (default: %(default)s)")
    b.add_argument("--seed", type=at.seed, default=0, help="learner: seed (default: %(default)s)")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=cmd_bench)

    from .data.cli import add_data_commands

    add_data_commands(sub)

    from .encoders.cli import add_encoder_commands

    add_encoder_commands(sub)

    from .envs.robot_cli import add_robot_commands

    add_robot_commands(sub)

    from .experiments.cli import add_experiment_commands

    add_experiment_commands(sub)
    _add_verbose_everywhere(p)
    return p


def _one_line(e: BaseException) -> str:
    """The message of ``e`` on one line: the first of several problems (with their count), or the first line."""
    problems = getattr(e, "problems", None)
    if problems and len(problems) > 1:
        return f"{problems[0]} (and {len(problems) - 1} more problems: `tavi data validate` lists them all)"
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def main(argv: list[str] | None = None) -> int:
    """``tavi ARGV``; returns the exit code: 0, 2 for bad input (``ValueError`` such as
    :class:`tavi.io.InputError`, and argparse's errors), 1 for a failure of the work, 130 for Ctrl-C. Each error is
    one line on stderr; ``-v`` adds the traceback of a failure of the work."""
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:  # Ctrl-C while the parser imports the task registry
        print("interrupted", file=sys.stderr)
        return 130
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return args.func(args)
    except ValueError as e:  # bad input (InputError and the checks' ValueErrors): a clear message, not a traceback
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return 2
    except FileNotFoundError as e:  # a named input that is not there
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a failure of the work: one line, the traceback only with -v
        if args.verbose:
            raise
        print(f"error: {type(e).__name__}: {_one_line(e)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
