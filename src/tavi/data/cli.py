"""The ``tavi data`` command group: preprocess, import, export, inspect, validate.

Registered by :func:`add_data_commands` from :mod:`tavi.cli`. Bad input raises ``ValueError``
(:class:`~tavi.data.demo.DemoFormatError`), which ``tavi``'s ``main`` prints as ``error: ...`` with exit code 2;
``validate`` prints every problem and exits 1 when there are any.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .. import argtypes as at


def _add_preprocess_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("preprocessing (paper §IV-A; see tavi.data.preprocess)")
    g.add_argument("--rate", type=at.positive, default=10.0, help="grid rate, Hz (default: %(default)s)")
    g.add_argument("--hand-threshold", type=at.nonnegative, default=0.01,
                   help="fingertip movement to keep a step, m (default: %(default)s)")
    g.add_argument("--arm-threshold", type=at.nonnegative, default=0.01,
                   help="palm movement to keep a step, m (default: %(default)s)")
    g.add_argument("--accumulate", choices=("path", "displacement"), default="path",
                   help="path: cumulative path length (paper); displacement: from the last kept step (reference)")
    g.add_argument("--no-drop", action="store_true", help="keep every grid step (no still-step dropping)")
    g.add_argument("--no-keep-last", action="store_true", help="do not force-keep the last grid step")


def _config(args):
    from .preprocess import PreprocessConfig

    return PreprocessConfig(rate_hz=args.rate, hand_threshold_m=args.hand_threshold,
                            arm_threshold_m=args.arm_threshold, accumulate=args.accumulate,
                            drop_still=not args.no_drop, keep_last=not args.no_keep_last)


def _print(obj: dict, as_json: bool) -> None:
    print(json.dumps(obj) if as_json else json.dumps(obj, indent=2))


def cmd_preprocess(args) -> int:
    from .preprocess import preprocess

    _print(preprocess(args.path, args.out, _config(args), overwrite=args.overwrite, progress=not args.no_progress),
           args.json)
    return 0


def cmd_import(args) -> int:
    if args.format != "holodex":  # argparse restricts the choices
        raise SystemExit(f"error: unknown import format {args.format!r}")
    from .holodex import import_holodex

    summary = import_holodex(args.path, args.out, task=args.task, camera=args.camera, image_size=args.image_size,
                             swap_rb=args.swap_rb, control_hz=args.control_hz, overwrite=args.overwrite,
                             progress=not args.no_progress)
    _print(summary, args.json)
    return 0


def cmd_export(args) -> int:
    if args.format != "lerobot":
        raise SystemExit(f"error: unknown export format {args.format!r}")
    from .lerobot import export_lerobot

    summary = export_lerobot(args.path, args.out, config=_config(args), task=args.task, overwrite=args.overwrite,
                             progress=not args.no_progress)
    _print(summary, args.json)
    return 0


def cmd_inspect(args) -> int:
    from .._progress import progress_bar
    from ..io import check_output_dir, check_output_file
    from .demo import iter_demo_paths
    from .inspection import format_summary, inspect_demo, plot_demo

    paths = list(iter_demo_paths(args.path))
    figures = {}
    if not args.no_figure:  # every figure target is checked before the first demo is read
        fig_dir = check_output_dir(args.figure_dir, existing_ok=True)
        for path in paths:
            figures[path] = check_output_file(fig_dir / f"{Path(path).stem}_inspect.png", args.overwrite)
    results = []
    for path in progress_bar(paths, not args.no_progress and len(paths) > 1, desc="inspect", unit="demo"):
        summary = inspect_demo(path)
        if path in figures:
            summary["figure"] = str(plot_demo(path, figures[path], frames=args.frames))
        results.append(summary)
    if args.json:
        print(json.dumps(results[0] if len(results) == 1 else {"demos": results}))
    else:
        for s in results:
            print(format_summary(s))
            if "figure" in s:
                print(f"  figure: {s['figure']}")
    return 0


def cmd_validate(args) -> int:
    from .validate import validate_path

    kind, problems = validate_path(args.path, camera=args.camera)
    if args.json:
        print(json.dumps({"path": str(args.path), "kind": kind, "ok": not problems, "problems": problems}))
    elif problems:
        print(f"{args.path} ({kind}): {len(problems)} problem{'s' if len(problems) != 1 else ''}")
        for p in problems:
            print(f"  {p}")
    else:
        print(f"{args.path} ({kind}): ok")
    return 1 if problems else 0


def add_data_commands(subparsers) -> None:
    """Add ``data`` with its subcommands to ``tavi``'s subparsers."""
    data = subparsers.add_parser("data", help="demonstration data: preprocess, import, export, inspect, validate")
    sub = data.add_subparsers(dest="data_command", required=True)

    p = sub.add_parser("preprocess", help="align streams, subsample to 10 Hz, drop still steps (paper §IV-A)")
    p.add_argument("path", help="a demonstration file (tavi-demo .h5) or a directory of them")
    p.add_argument("--out", required=True, help="output file (tavi-aligned .h5); never one of the inputs")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON object (with kept_per_demo)")
    _add_preprocess_options(p)
    p.set_defaults(func=cmd_preprocess)

    i = sub.add_parser("import", help="import real-robot recordings into tavi-demo files")
    i.add_argument("path", help="a Holo-Dex demonstration folder or a folder of demonstration_<N>/ folders")
    i.add_argument("--format", required=True, choices=("holodex",))
    i.add_argument("--out", required=True, help="output directory (one .h5 per demonstration); not the recordings'")
    i.add_argument("--task", help="task name (default: the folder holding the demonstrations)")
    i.add_argument("--camera", type=at.count0, help="camera id to import (default: the lowest)")
    i.add_argument("--image-size", type=at.pixels, help="centre-crop to a square and resize to this side, px "
                                                         "(default: keep the recorded size)")
    i.add_argument("--swap-rb", action="store_true", help="swap red and blue (recordings with swapped channels)")
    i.add_argument("--control-hz", type=at.positive, default=10.0,
                   help="rate of the derived actions, Hz (default: %(default)s)")
    i.add_argument("--overwrite", action="store_true", help="replace a non-empty output directory")
    i.add_argument("--no-progress", action="store_true", help="no progress bar")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_import)

    e = sub.add_parser("export", help="export to the LeRobot dataset v3.0 layout")
    e.add_argument("path", help="a tavi-aligned file, or demonstration file(s) to preprocess first")
    e.add_argument("--format", required=True, choices=("lerobot",))
    e.add_argument("--out", required=True, help="output dataset directory; not the input's")
    e.add_argument("--task", help="task text for every episode (default: each demo's task)")
    e.add_argument("--overwrite", action="store_true", help="replace a non-empty output directory")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.add_argument("--json", action="store_true")
    _add_preprocess_options(e)
    e.set_defaults(func=cmd_export)

    n = sub.add_parser("inspect", help="summarise streams, rates, gaps and draw a figure")
    n.add_argument("path", help="a demonstration file or a directory of them")
    n.add_argument("--figure-dir", default=".",
                   help="where to write <demo>_inspect.png (default: the current directory)")
    n.add_argument("--overwrite", action="store_true", help="replace existing <demo>_inspect.png figures")
    n.add_argument("--no-figure", action="store_true")
    n.add_argument("--frames", type=at.count, default=8,
                   help="camera frames in the figure's strip (default: %(default)s)")
    n.add_argument("--no-progress", action="store_true", help="no progress bar (shown for two or more demos)")
    n.add_argument("--json", action="store_true")
    n.set_defaults(func=cmd_inspect)

    v = sub.add_parser("validate", help="check a data path; exits 1 listing every problem")
    v.add_argument("path", help="demo file or directory, tavi-aligned file, Holo-Dex folder or LeRobot dataset")
    v.add_argument("--camera", type=at.count0, help="Holo-Dex camera id (default: the lowest)")
    v.add_argument("--json", action="store_true")
    v.set_defaults(func=cmd_validate)
