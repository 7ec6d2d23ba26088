"""A new user trying to break every command but ``train`` and ``run``: each bad input gives one clear line on
stderr naming the file or setting, exit code 2 (bad input), 1 (failure of the work) or 130 (Ctrl-C), and leaves
no partial output and no lost file behind.

One parametrised test per class of fault (issue 17 §3-§5): output targets, silent overwrites, corrupt inputs,
NaN/inf, settings, Ctrl-C / kill -9, and the CLI conventions.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tavi.bench.preprocess import synthetic_demo
from tavi.cli import build_parser, main
from tavi.data import save_demo
from tavi.data.lerobot import export_lerobot
from tavi.data.preprocess import preprocess

ROOT = Path(__file__).resolve().parents[1]
LEROBOT_DATA = "data/chunk-000/file-000.parquet"
LEROBOT_VIDEO = "videos/observation.images.front/chunk-000/file-000.mp4"


# ----------------------------------------------------------------------------------------------------- helpers
def run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    """``tavi ARGV`` in this process: (exit code, stdout, stderr); argparse's exits count as exit codes."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else 1
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc: int, err: str, expected_rc: int, *names: str) -> None:
    """``error: ...`` on a single stderr line naming every one of ``names``, no traceback."""
    assert "Traceback" not in err, err
    assert rc == expected_rc, (rc, err)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    for name in names:
        assert str(name) in lines[0], (name, err)


def temporaries(*dirs: Path) -> list[Path]:
    """Temporaries (``.NAME.*.tmp``) left in ``dirs``."""
    return [p for d in dirs if d.is_dir() for p in d.iterdir() if p.name.startswith(".") and ".tmp" in p.name]


def _replace(path: Path, key: str, fn) -> None:
    with h5py.File(path, "a") as f:
        data = fn(f[key][()])
        attrs = dict(f[key].attrs)
        del f[key]
        f.create_dataset(key, data=data)
        f[key].attrs.update(attrs)


def _nan_at(v, row, value=np.nan):
    v = v.copy()
    v[row] = value
    return v


# ----------------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A demo file, a directory of two demos, an aligned file, a LeRobot export and a Holo-Dex recording."""
    from test_data_holodex import write_holodex

    root = tmp_path_factory.mktemp("data")
    demo = save_demo(synthetic_demo(duration_s=2.0, image_size=16), root / "demo.h5")
    demos = root / "demos"
    for k in range(2):
        save_demo(synthetic_demo(duration_s=1.5, image_size=16, seed=k), demos / f"demo_{k}.h5")
    aligned = root / "aligned.h5"
    preprocess(demo, aligned)
    lerobot = root / "lerobot"
    export_lerobot(aligned, lerobot)
    holodex = root / "sponge"
    write_holodex(holodex / "demonstration_1")
    return {"demo": demo, "demos": demos, "aligned": aligned, "lerobot": lerobot, "holodex": holodex}


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copyfile(src, dst)
    return dst


# =============================================================================== 1. output targets, checked first
#: command -> (argv with OUT for the output, kind of output, the option's name)
OUTPUT_COMMANDS = {
    "demo --out": (["demo", "--out", "OUT", "--no-video"], "dir", "--out"),
    "eval --out": (["eval", "--policy", "expert", "--placements", "random", "--episodes", "1", "--out", "OUT"],
                   "file", "--out"),
    "eval --video-dir": (["eval", "--policy", "expert", "--placements", "random", "--episodes", "1",
                          "--video-dir", "OUT", "--videos", "1"], "dir", "--video-dir"),
    "data preprocess --out": (["data", "preprocess", "DEMO", "--out", "OUT"], "file", "--out"),
    "data import --out": (["data", "import", "HOLODEX", "--format", "holodex", "--out", "OUT"], "dir", "--out"),
    "data export --out": (["data", "export", "ALIGNED", "--format", "lerobot", "--out", "OUT"], "dir", "--out"),
    "data inspect --figure-dir": (["data", "inspect", "DEMO", "--figure-dir", "OUT"], "figdir", "--figure-dir"),
    "encoder train --out": (["encoder", "train", "--kind", "tactile", "--loss", "byol", "--quick", "--steps", "1",
                             "--play-episodes", "1", "--play-steps", "2", "--no-progress", "--out", "OUT"],
                            "file", "--out"),
    "encoder train --logdir": (["encoder", "train", "--kind", "tactile", "--loss", "byol", "--quick", "--steps",
                                "1", "--play-episodes", "1", "--play-steps", "2", "--no-progress", "--logdir",
                                "OUT"], "logdir", "--logdir"),
    "encoder eval --out": (["encoder", "eval", "--references", "--rollouts", "2", "--no-progress", "--out", "OUT"],
                           "evaldir", "--out"),
}


def _target(kind_of_fault: str, tmp_path: Path, out_kind: str) -> Path:
    """Make the bad output target; returns its path."""
    if kind_of_fault == "existing file":
        p = tmp_path / "target"
        p.write_text("precious")
        return p
    if kind_of_fault == "existing directory":
        p = tmp_path / "target"
        p.mkdir()
        (p / "precious.txt").write_text("precious")
        if out_kind == "figdir":
            (p / "demo_inspect.png").write_text("precious")  # the figure it would write
        if out_kind == "evaldir":
            (p / "report.json").write_text("precious")
        return p
    if kind_of_fault == "child of a file":
        (tmp_path / "afile").write_text("precious")
        return tmp_path / "afile" / "sub" / "target"
    if kind_of_fault == "under /proc":
        return Path("/proc/tavi-no-such-dir/target")
    if kind_of_fault == "read-only directory":
        if os.geteuid() == 0:
            pytest.skip("root ignores permissions; 'under /proc' covers an unwritable place")
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        return ro / "target"
    raise AssertionError(kind_of_fault)


FAULTS = ("existing file", "existing directory", "child of a file", "under /proc", "read-only directory")


def _cases_1():
    for cmd, (_, kind, _) in OUTPUT_COMMANDS.items():
        for fault in FAULTS:
            if fault == "existing file" and kind in ("figdir", "logdir", "evaldir", "dir"):
                yield cmd, fault  # a file where a directory is expected
            elif fault == "existing directory" and kind == "logdir":
                continue  # TensorBoard adds an event file to an existing log directory: allowed
            else:
                yield cmd, fault


@pytest.mark.parametrize("cmd,fault", list(_cases_1()))
def test_bad_output_target_fails_before_the_work(cmd, fault, data, tmp_path, capsys, monkeypatch):
    argv, kind, option = OUTPUT_COMMANDS[cmd]
    target = _target(fault, tmp_path, kind)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    # the work must not start: make every piece of work fail loudly if it does
    import importlib

    def no_work(*a, **k):
        raise AssertionError("the work started before the output was checked")

    for mod, name in (("tavi.data.preprocess", "align_file"), ("tavi.data.lerobot", "_gather"),
                      ("tavi.encoders.tactile", "collect_play_data"), ("tavi.evaluation", "evaluate"),
                      ("tavi.data", "record_demo"), ("tavi.data.holodex", "_write_demo"),
                      ("tavi.data.inspection", "inspect_demo"), ("tavi.encoders.reward_quality", "collect_rollouts")):
        monkeypatch.setattr(importlib.import_module(mod), name, no_work)
    subs = {"OUT": str(target), "DEMO": str(data["demo"]), "HOLODEX": str(data["holodex"]),
            "ALIGNED": str(data["aligned"])}
    rc, out, err = run_cli([subs.get(a, a) for a in argv] + ["--root", str(tmp_path / "root")]
                           if argv[0] == "encoder" else [subs.get(a, a) for a in argv], capsys)
    assert_one_line_error(rc, err, 2, target if fault != "child of a file" else tmp_path / "afile")
    after = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before, "files were changed, added or removed"


def test_every_output_option_documents_its_default_or_is_required():
    """``--out``-like options say in --help where their output goes."""
    p = build_parser()

    def walk(parser, prog):
        for a in parser._actions:
            if a.option_strings and any(s in ("--out", "--video-dir", "--figure-dir", "--logdir", "--root")
                                        for s in a.option_strings):
                yield prog, a
            if hasattr(a, "choices") and isinstance(a.choices, dict):
                for name, child in a.choices.items():
                    if name not in ("train", "run"):  # their options belong to the learner's config
                        yield from walk(child, f"{prog} {name}")

    found = list(walk(p, "tavi"))
    assert len(found) >= 9
    for prog, a in found:
        text = (a.help or "").lower()
        assert a.required or "default" in text, (prog, a.option_strings, a.help)


# =============================================================================== 2. no silent overwrite
def test_preprocess_refuses_to_write_onto_its_input(data, tmp_path, capsys):
    demo = _copy(data["demo"], tmp_path / "demo.h5")
    before = demo.read_bytes()
    for extra in ([], ["--overwrite"]):
        rc, _, err = run_cli(["data", "preprocess", demo, "--out", demo, *extra], capsys)
        assert_one_line_error(rc, err, 2, demo, "input")
        assert demo.read_bytes() == before


def test_preprocess_refuses_to_write_onto_an_input_in_a_directory(data, tmp_path, capsys):
    demos = _copy(data["demos"], tmp_path / "demos")
    before = {p: p.read_bytes() for p in demos.iterdir()}
    rc, _, err = run_cli(["data", "preprocess", demos, "--out", demos / "demo_1.h5", "--overwrite"], capsys)
    assert_one_line_error(rc, err, 2, demos / "demo_1.h5", "input")
    assert {p: p.read_bytes() for p in demos.iterdir()} == before


@pytest.mark.parametrize("cmd", ["export", "import"])
def test_directory_outputs_refuse_to_replace_their_input(cmd, data, tmp_path, capsys):
    src = _copy(data["demos"] if cmd == "export" else data["holodex"], tmp_path / "src")
    before = {p: p.read_bytes() for p in src.rglob("*") if p.is_file()}
    fmt = "lerobot" if cmd == "export" else "holodex"
    for out in (src, src / "inner", src.parent):
        rc, _, err = run_cli(["data", cmd, src, "--format", fmt, "--out", out, "--overwrite"], capsys)
        assert_one_line_error(rc, err, 2, out, "input")
    assert {p: p.read_bytes() for p in src.rglob("*") if p.is_file()} == before


@pytest.mark.parametrize("cmd", ["preprocess", "inspect"])
def test_existing_outputs_need_overwrite(cmd, data, tmp_path, capsys):
    """An existing output is refused; with --overwrite it is replaced."""
    if cmd == "preprocess":
        out = tmp_path / "aligned.h5"
        argv = ["data", "preprocess", data["demo"], "--out", out]
        made = out
    else:
        out = tmp_path / "figs"
        argv = ["data", "inspect", data["demo"], "--figure-dir", out, "--frames", "2"]
        made = out / "demo_inspect.png"
    rc, _, err = run_cli(argv, capsys)
    assert rc == 0, err
    first = made.read_bytes()
    made.write_bytes(b"edited by the user")
    rc, _, err = run_cli(argv, capsys)
    assert_one_line_error(rc, err, 2, made, "--overwrite")
    assert made.read_bytes() == b"edited by the user"
    rc, _, err = run_cli(argv + ["--overwrite"], capsys)
    assert rc == 0, err
    assert made.read_bytes() != b"edited by the user" and len(made.read_bytes()) > 0
    assert first


# =============================================================================== 3. corrupt inputs
def _empty(p: Path) -> None:
    p.write_bytes(b"")


def _truncate(p: Path) -> None:
    p.write_bytes(p.read_bytes()[: max(1, p.stat().st_size // 3)])


def _garbage(p: Path) -> None:
    p.write_bytes(b"\x89HDF\r\n garbage " * 64)


CORRUPTIONS = {"empty": _empty, "truncated": _truncate, "garbage": _garbage}


def _corrupt_file_cases():
    for corruption in CORRUPTIONS:
        for cmd in ("validate", "preprocess", "inspect", "export", "eval --demo"):
            yield "demo", corruption, cmd
        for cmd in ("validate", "export"):
            yield "aligned", corruption, cmd
        for cmd in ("encoder eval --encoders", "encoder eval --kind tactile", "encoder eval --resnet-weights",
                    "encoder train --weights"):
            yield "encoder", corruption, cmd


def _argv(cmd: str, path: Path, tmp_path: Path) -> list:
    return {
        "validate": ["data", "validate", path],
        "preprocess": ["data", "preprocess", path, "--out", tmp_path / "out" / "a.h5"],
        "inspect": ["data", "inspect", path, "--figure-dir", tmp_path / "out"],
        "export": ["data", "export", path, "--format", "lerobot", "--out", tmp_path / "out" / "ds"],
        "import": ["data", "import", path, "--format", "holodex", "--out", tmp_path / "out" / "demos"],
        "eval --demo": ["eval", "--policy", "openloop", "--demo", path, "--no-progress"],
        "encoder eval --encoders": ["encoder", "eval", "--encoders", path, "--rollouts", "2", "--no-progress",
                                    "--root", tmp_path / "out" / "root"],
        "encoder eval --kind tactile": ["encoder", "eval", "--kind", "tactile", "--encoders", path, "--no-progress",
                                        "--root", tmp_path / "out" / "root"],
        "encoder eval --resnet-weights": ["encoder", "eval", "--resnet-weights", path, "--rollouts", "2",
                                          "--no-progress", "--root", tmp_path / "out" / "root"],
        "encoder train --weights": ["encoder", "train", "--loss", "pretrained", "--weights", path, "--out",
                                    tmp_path / "out" / "enc.pt", "--root", tmp_path / "out" / "root"],
    }[cmd]


@pytest.mark.parametrize("what,corruption,cmd", list(_corrupt_file_cases()))
def test_corrupt_file(what, corruption, cmd, data, image_encoder, tmp_path, capsys, monkeypatch):
    import tavi.encoders.reward_quality as rq
    import tavi.encoders.tactile as tactile

    def no_rollouts(*a, **k):
        raise AssertionError("rollouts collected before the encoder files were checked")

    monkeypatch.setattr(rq, "collect_rollouts", no_rollouts)
    monkeypatch.setattr(tactile, "collect_play_data", no_rollouts)
    src = {"demo": data["demo"], "aligned": data["aligned"], "encoder": Path(image_encoder)}[what]
    path = _copy(src, tmp_path / ("bad" + src.suffix))
    CORRUPTIONS[corruption](path)
    (tmp_path / "out").mkdir()
    rc, out, err = run_cli(_argv(cmd, path, tmp_path), capsys)
    if cmd == "validate":
        assert rc == 1 and "Traceback" not in err, err
        assert str(path) in out and "problem" in out, out
    else:
        assert_one_line_error(rc, err, 2, path)
    assert [p for p in (tmp_path / "out").rglob("*") if p.is_file()] == []


LEROBOT_BREAKS = {
    "info.json empty": lambda d: (d / "meta/info.json").write_text(""),
    "info.json garbage": lambda d: (d / "meta/info.json").write_bytes(b"\x00\xff{{{"),
    "info.json not an object": lambda d: (d / "meta/info.json").write_text("[1, 2]"),
    "data parquet truncated": lambda d: _truncate(d / LEROBOT_DATA),
    "data parquet empty": lambda d: _empty(d / LEROBOT_DATA),
    "episodes parquet garbage": lambda d: _garbage(d / "meta/episodes/chunk-000/file-000.parquet"),
    "video truncated": lambda d: _truncate(d / LEROBOT_VIDEO),
    "video missing": lambda d: (d / LEROBOT_VIDEO).unlink(),
}


@pytest.mark.parametrize("case", list(LEROBOT_BREAKS))
def test_corrupt_lerobot_dataset(case, data, tmp_path, capsys):
    ds = _copy(data["lerobot"], tmp_path / "ds")
    LEROBOT_BREAKS[case](ds)
    rc, out, err = run_cli(["data", "validate", ds], capsys)
    assert rc == 1 and "Traceback" not in err, err
    assert f"{ds} (lerobot)" in out and str(ds) in out.splitlines()[1], out


HOLODEX_BREAKS = {
    "joint states truncated": ("allegro_joint_states.h5", _truncate),
    "joint states empty": ("allegro_joint_states.h5", _empty),
    "touch garbage": ("touch_sensor_values.h5", _garbage),
    "camera metadata garbage": ("cam_0_rgb_video.metadata", _garbage),
    "camera metadata empty": ("cam_0_rgb_video.metadata", _empty),
    "video truncated": ("cam_0_rgb_video.avi", _truncate),
    "video garbage": ("cam_0_rgb_video.avi", _garbage),
}


@pytest.mark.parametrize("cmd", ["validate", "import"])
@pytest.mark.parametrize("case", list(HOLODEX_BREAKS))
def test_corrupt_holodex_recording(case, cmd, data, tmp_path, capsys):
    rec = _copy(data["holodex"], tmp_path / "sponge")
    name, breaker = HOLODEX_BREAKS[case]
    bad = rec / "demonstration_1" / name
    breaker(bad)
    (tmp_path / "out").mkdir()
    rc, out, err = run_cli(_argv(cmd, rec, tmp_path), capsys)
    if cmd == "validate":
        assert rc == 1 and "Traceback" not in err, err
        assert str(bad) in out, out
    else:
        assert_one_line_error(rc, err, 2, bad)
    assert list((tmp_path / "out").iterdir()) == []


# =============================================================================== 4. NaN / inf
ALIGNED_NAN = {
    "NaN in hand_joints": ("hand_joints", 2, np.nan),
    "inf in arm_pose": ("arm_pose", 1, np.inf),
    "NaN in state": ("state", 0, np.nan),
    "-inf in action": ("action", 3, -np.inf),
    "NaN in tactile": ("tactile", 1, np.nan),
    "NaN in fingertips": ("fingertips", 1, np.nan),
}


@pytest.mark.parametrize("cmd", ["validate", "export"])
@pytest.mark.parametrize("case", list(ALIGNED_NAN))
def test_aligned_file_with_nan(case, cmd, data, tmp_path, capsys):
    path = _copy(data["aligned"], tmp_path / "aligned.h5")
    key, row, value = ALIGNED_NAN[case]
    _replace(path, f"demos/demo/{key}", lambda v: _nan_at(v, row, value))
    (tmp_path / "out").mkdir()
    rc, out, err = run_cli(_argv(cmd, path, tmp_path), capsys)
    if cmd == "validate":
        assert rc == 1 and "Traceback" not in err, err
        assert f"demos/demo/{key}" in out and "NaN" in out, out
    else:
        assert_one_line_error(rc, err, 2, path, f"demos/demo/{key}")
    assert list((tmp_path / "out").iterdir()) == []


LEROBOT_NAN = {
    "NaN in observation.state": ("observation.state", 23, np.nan),
    "inf in action": ("action", 23, np.inf),
    "NaN in observation.tactile": ("observation.tactile", 720, np.nan),
}


@pytest.mark.parametrize("case", list(LEROBOT_NAN))
def test_lerobot_dataset_with_nan(case, data, tmp_path, capsys):
    ds = _copy(data["lerobot"], tmp_path / "ds")
    column, width, value = LEROBOT_NAN[case]
    table = pq.read_table(ds / LEROBOT_DATA)
    col = table.column(column).combine_chunks()
    flat = col
    while pa.types.is_list(flat.type) or pa.types.is_fixed_size_list(flat.type):
        flat = flat.flatten()
    values = flat.to_numpy(zero_copy_only=False).copy()
    values[width + 5] = value  # a value of the second frame
    if column == "observation.tactile":
        arr = pa.array(values)
        for d in (3, 4, 4, 15):
            arr = pa.ListArray.from_arrays(pa.array(np.arange(len(arr) // d + 1, dtype=np.int32) * d), arr)
    else:
        arr = pa.FixedSizeListArray.from_arrays(pa.array(values), width)
    table = table.set_column(table.column_names.index(column), column, arr)
    pq.write_table(table, ds / LEROBOT_DATA)
    rc, out, err = run_cli(["data", "validate", ds], capsys)
    assert rc == 1 and "Traceback" not in err, err
    assert column in out and "NaN" in out and str(ds) in out, out


def test_preprocess_and_export_refuse_demo_with_nan_state(data, tmp_path, capsys):
    path = _copy(data["demo"], tmp_path / "demo.h5")
    _replace(path, "streams/hand_joints/data", lambda v: _nan_at(v, 3))
    (tmp_path / "out").mkdir()
    for cmd in ("preprocess", "export"):
        rc, _, err = run_cli(_argv(cmd, path, tmp_path), capsys)
        assert_one_line_error(rc, err, 2, path, "streams/hand_joints/data")
    assert list((tmp_path / "out").iterdir()) == []


# =============================================================================== 5. settings checked before work
SETTINGS = [
    (["demo", "--out", "o"], "--seed", "-1"),
    (["demo", "--out", "o"], "--image-size", "0"),
    (["demo", "--out", "o"], "--image-size", "-84"),
    (["demo", "--out", "o"], "--image-size", "15"),
    (["demo", "--out", "o"], "--image-size", "big"),
    (["eval", "--policy", "expert"], "--seed", "-3"),
    (["eval", "--policy", "expert", "--placements", "random"], "--episodes", "0"),
    (["eval", "--policy", "expert", "--placements", "random"], "--episodes", "-2"),
    (["eval", "--policy", "expert", "--video-dir", "v"], "--videos", "-1"),
    (["bench", "sim"], "--episodes", "0"),
    (["bench", "sim"], "--image-size", "0"),
    (["bench", "preprocess"], "--duration", "0"),
    (["bench", "preprocess"], "--duration", "nan"),
    (["bench", "learner"], "--steps", "0"),
    (["bench", "learner"], "--seed", "-1"),
    (["data", "preprocess", "x.h5", "--out", "o.h5"], "--rate", "0"),
    (["data", "preprocess", "x.h5", "--out", "o.h5"], "--rate", "-10"),
    (["data", "preprocess", "x.h5", "--out", "o.h5"], "--rate", "nan"),
    (["data", "preprocess", "x.h5", "--out", "o.h5"], "--rate", "inf"),
    (["data", "preprocess", "x.h5", "--out", "o.h5"], "--hand-threshold", "-0.01"),
    (["data", "preprocess", "x.h5", "--out", "o.h5"], "--arm-threshold", "nan"),
    (["data", "export", "x.h5", "--format", "lerobot", "--out", "o"], "--rate", "0"),
    (["data", "import", "x", "--format", "holodex", "--out", "o"], "--image-size", "0"),
    (["data", "import", "x", "--format", "holodex", "--out", "o"], "--image-size", "-8"),
    (["data", "import", "x", "--format", "holodex", "--out", "o"], "--control-hz", "0"),
    (["data", "import", "x", "--format", "holodex", "--out", "o"], "--control-hz", "inf"),
    (["data", "import", "x", "--format", "holodex", "--out", "o"], "--camera", "-1"),
    (["data", "inspect", "x.h5"], "--frames", "-1"),
    (["data", "validate", "x"], "--camera", "-2"),
    (["encoder", "train"], "--steps", "0"),
    (["encoder", "train"], "--demos", "-1"),
    (["encoder", "train"], "--batch-size", "0"),
    (["encoder", "train"], "--batch-size", "1"),
    (["encoder", "train"], "--lr", "0"),
    (["encoder", "train"], "--lr", "-0.001"),
    (["encoder", "train"], "--temperature", "0"),
    (["encoder", "train"], "--k", "0"),
    (["encoder", "train"], "--val-fraction", "1.5"),
    (["encoder", "train"], "--val-fraction", "-0.1"),
    (["encoder", "train"], "--max-minutes", "0"),
    (["encoder", "train"], "--play-episodes", "0"),
    (["encoder", "train"], "--play-steps", "0"),
    (["encoder", "train"], "--threads", "-1"),
    (["encoder", "train"], "--seed", "-1"),
    (["encoder", "train"], "--joint-weight", "-1"),
    (["encoder", "train"], "--phase-window", "2"),
    (["encoder", "eval"], "--rollouts", "0"),
    (["encoder", "eval"], "--seed", "-1"),
    (["encoder", "eval"], "--train-seed", "-1"),
    (["encoder", "bench"], "--repeats", "0"),
    (["encoder", "bench"], "--image-size", "0"),
    (["encoder", "bench"], "--steps", "0"),
]


@pytest.mark.parametrize("argv,option,value", SETTINGS, ids=[f"{' '.join(a[:2])} {o} {v}" for a, o, v in SETTINGS])
def test_bad_setting_is_an_argparse_error(argv, option, value, capsys, monkeypatch):
    import tavi.cli
    import tavi.encoders.cli as enc_cli

    def ran(*a, **k):
        raise AssertionError("the command ran")

    for name in ("cmd_demo", "cmd_eval", "cmd_bench"):  # the work never starts: parsing fails
        monkeypatch.setattr(tavi.cli, name, ran)
    for name in ("train_command", "eval_command", "tactile_eval_command"):
        monkeypatch.setattr(enc_cli, name, ran)
    import tavi.bench.encoders as bench_enc

    monkeypatch.setattr(bench_enc, "bench_encode", ran)
    rc, out, err = run_cli(argv + [option, value], capsys)
    assert_one_line_error(rc, err, 2, option, value)


def test_unknown_gymnasium_env_is_bad_input(capsys, monkeypatch):
    import tavi.learner.gym_train as gt

    monkeypatch.setattr(gt, "train_gym", lambda *a, **k: pytest.fail("training started"))
    rc, out, err = run_cli(["bench", "learner", "--env", "NoSuchEnv-v0"], capsys)
    assert_one_line_error(rc, err, 2, "--env NoSuchEnv-v0")


def test_good_settings_still_parse():
    p = build_parser()
    a = p.parse_args(["data", "preprocess", "x.h5", "--out", "o.h5", "--rate", "15", "--hand-threshold", "0"])
    assert a.rate == 15.0 and a.hand_threshold == 0.0
    a = p.parse_args(["encoder", "train", "--val-fraction", "0", "--threads", "0", "--seed", "0"])
    assert a.val_fraction == 0.0 and a.threads == 0 and a.seed == 0
    a = p.parse_args(["eval", "--policy", "expert", "--videos", "0", "--seed", "0"])
    assert a.videos == 0


# =============================================================================== 6. Ctrl-C and kill -9
def _interrupt(*a, **k):
    raise KeyboardInterrupt


INTERRUPTS = {
    "data preprocess": (["data", "preprocess", "DEMOS", "--out", "OUT/a.h5"], "tavi.data.preprocess", "keep_mask"),
    "data export": (["data", "export", "ALIGNED", "--format", "lerobot", "--out", "OUT/ds"], "tavi.data.lerobot",
                    "_write_video"),
    "data import": (["data", "import", "HOLODEX", "--format", "holodex", "--out", "OUT/demos"],
                    "tavi.data.holodex", "_derived_actions"),
    "data inspect": (["data", "inspect", "DEMO", "--figure-dir", "OUT/figs"], "tavi.data.inspection",
                     "stream_summary"),
}


@pytest.mark.parametrize("cmd", list(INTERRUPTS))
def test_ctrl_c_exits_130_and_leaves_nothing(cmd, data, tmp_path, capsys, monkeypatch):
    import importlib

    argv, module, name = INTERRUPTS[cmd]
    monkeypatch.setattr(importlib.import_module(module), name, _interrupt)
    (tmp_path / "o").mkdir()
    subs = {"DEMOS": str(data["demos"]), "DEMO": str(data["demo"]), "ALIGNED": str(data["aligned"]),
            "HOLODEX": str(data["holodex"])}
    rc, out, err = run_cli([subs.get(a, a.replace("OUT", str(tmp_path / "o"))) for a in argv], capsys)
    assert rc == 130 and "Traceback" not in err and err.strip() == "interrupted", err
    assert list((tmp_path / "o").rglob("*")) == []


_KILL_SCRIPT = """
import os, signal, sys
from tavi.io import atomic_file, atomic_dir
kind, target = sys.argv[1], sys.argv[2]
ctx = atomic_file(target) if kind == "file" else atomic_dir(target)
with ctx as tmp:
    if kind == "file":
        tmp.write_bytes(b"half an output")
    else:
        (tmp / "half.txt").write_text("half")
    os.kill(os.getpid(), signal.SIGKILL)
"""


def _kill_mid_write(kind: str, target: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    r = subprocess.run([sys.executable, "-c", _KILL_SCRIPT, kind, str(target)], env=env, capture_output=True)
    assert r.returncode == -signal.SIGKILL, r


KILLED = ["demo dir scan", "validate dir", "inspect dir", "export dir", "demo --out dir", "holodex scan",
          "preprocess --out again", "export --out again", "import --out again"]


@pytest.mark.parametrize("case", KILLED)
def test_kill_9_leaves_no_temporary_that_a_later_run_trips_on(case, data, tmp_path, capsys):
    demos = _copy(data["demos"], tmp_path / "demos")
    if case in ("demo dir scan", "validate dir", "inspect dir", "export dir"):
        _kill_mid_write("file", demos / "demo_2.h5")  # a killed recording into a directory of demos
        assert len(temporaries(demos)) == 1
        argv = {"demo dir scan": ["data", "preprocess", demos, "--out", tmp_path / "a.h5"],
                "validate dir": ["data", "validate", demos],
                "inspect dir": ["data", "inspect", demos, "--no-figure", "--json"],
                "export dir": ["data", "export", demos, "--format", "lerobot", "--out", tmp_path / "ds"]}[case]
        rc, out, err = run_cli(argv, capsys)
        assert rc == 0, err
        if case == "demo dir scan":
            assert set(json.loads(out)["kept_per_demo"]) == {"demo_0", "demo_1"}
    elif case == "demo --out dir":
        out_dir = tmp_path / "demo_out"
        _kill_mid_write("file", out_dir / "demo.h5")
        assert len(temporaries(out_dir)) == 1
        from tavi.io import check_output_dir

        assert check_output_dir(out_dir) == out_dir  # the temporary does not count as an existing output
    elif case == "holodex scan":
        rec = _copy(data["holodex"], tmp_path / "sponge")
        _kill_mid_write("dir", rec / "demonstration_2")
        rc, out, err = run_cli(["data", "import", rec, "--format", "holodex", "--out", tmp_path / "imp"], capsys)
        assert rc == 0, err
        assert [p.name for p in (tmp_path / "imp").iterdir()] == ["demonstration_1.h5"]
    else:
        target = {"preprocess --out again": tmp_path / "a.h5", "export --out again": tmp_path / "ds",
                  "import --out again": tmp_path / "imp"}[case]
        _kill_mid_write("file" if case.startswith("preprocess") else "dir", target)
        assert not target.exists() and len(temporaries(tmp_path)) == 1
        argv = {"preprocess --out again": ["data", "preprocess", demos, "--out", target],
                "export --out again": ["data", "export", demos, "--format", "lerobot", "--out", target],
                "import --out again": ["data", "import", data["holodex"], "--format", "holodex", "--out",
                                       target]}[case]
        rc, out, err = run_cli(argv, capsys)
        assert rc == 0, err
        rc, out, err = run_cli(["data", "validate", target], capsys)
        assert rc == 0, out


# =============================================================================== 7. CLI conventions
def _python(code: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)


def test_import_tavi_registers_the_gymnasium_ids_without_torch():
    r = _python("import sys, tavi, gymnasium\n"
                "ids = [i for i in gymnasium.registry if i.startswith('tavi/')]\n"
                "print(sorted(ids), 'torch' in sys.modules)")
    assert r.returncode == 0, r.stderr
    from tavi.tasks import TASK_NAMES, env_id

    expected = sorted(env_id(n) for n in TASK_NAMES)  # every registered task, e.g. tavi/PegInsertion-v0
    assert "tavi/PegInsertion-v0" in expected and "tavi/SpongeFlipping-v0" in expected
    assert r.stdout.strip() == f"{expected} False", r.stdout


@pytest.mark.slow
def test_gymnasium_make_works_after_import_tavi():
    r = _python("import tavi, gymnasium\n"
                "env = gymnasium.make('tavi/PegInsertion-v0', render_image=False)\n"
                "obs, _ = env.reset(seed=0); print(type(env.unwrapped).__name__)")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "TaviEnv"


def test_version(capsys):
    import tavi

    rc, out, err = run_cli(["--version"], capsys)
    assert rc == 0 and out.strip() == f"tavi {tavi.__version__}", (out, err)


VERBOSE_AFTER = [["data", "validate", "DEMO", "-v"], ["data", "validate", "DEMO", "--verbose"],
                 ["-v", "data", "validate", "DEMO"], ["data", "inspect", "DEMO", "--no-figure", "-v"]]


@pytest.mark.parametrize("argv", VERBOSE_AFTER, ids=[" ".join(a) for a in VERBOSE_AFTER])
def test_verbose_accepted_before_and_after_the_subcommand(argv, data, capsys):
    import logging

    rc, out, err = run_cli([str(data["demo"]) if a == "DEMO" else a for a in argv], capsys)
    assert rc == 0, err
    parsed = build_parser().parse_args([str(data["demo"]) if a == "DEMO" else a for a in argv])
    assert parsed.verbose is True
    logging.getLogger().setLevel(logging.WARNING)


def test_verbose_defaults_off_for_every_command():
    assert build_parser().parse_args(["data", "validate", "x"]).verbose is False
    assert build_parser().parse_args(["encoder", "bench"]).verbose is False


LONG_COMMANDS = [["eval", "--policy", "expert"], ["demo", "--out", "o"], ["data", "preprocess", "x", "--out", "o"],
                 ["data", "import", "x", "--format", "holodex", "--out", "o"],
                 ["data", "export", "x", "--format", "lerobot", "--out", "o"], ["data", "inspect", "x"],
                 ["encoder", "train"], ["encoder", "eval"]]


@pytest.mark.parametrize("argv", LONG_COMMANDS, ids=[" ".join(a[:2]) for a in LONG_COMMANDS])
def test_long_commands_accept_no_progress(argv):
    assert build_parser().parse_args(argv + ["--no-progress"]).no_progress is True
    assert build_parser().parse_args(argv).no_progress is False


def test_eval_shows_a_progress_bar_unless_no_progress(capsys, monkeypatch):
    """The bar counts the episodes on stderr; --no-progress silences it (the episodes are stubbed: the bar is
    what is tested)."""
    import importlib

    ev = importlib.import_module("tavi.evaluation.evaluate")

    class _Ep:
        success, broken, frames = True, False, []

    monkeypatch.setattr(ev, "run_episode", lambda *a, **k: _Ep())
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)  # bars are for terminals only
    rc, out, err = run_cli(["eval", "--policy", "expert", "--task", "peg_insertion"], capsys)
    assert rc == 0, err
    assert "10/10" in err and "episode" in err, err
    rc, out, err = run_cli(["eval", "--policy", "expert", "--task", "peg_insertion", "--no-progress"], capsys)
    assert rc == 0 and err == "", err


def test_no_progress_bar_when_stderr_is_not_a_terminal(capsys, monkeypatch):
    import importlib

    ev = importlib.import_module("tavi.evaluation.evaluate")

    class _Ep:
        success, broken, frames = True, False, []

    monkeypatch.setattr(ev, "run_episode", lambda *a, **k: _Ep())
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    rc, out, err = run_cli(["eval", "--policy", "expert", "--task", "peg_insertion"], capsys)
    assert rc == 0 and err == "", err


def test_ctrl_c_while_parsing_exits_130(capsys, monkeypatch):
    import tavi.cli

    monkeypatch.setattr(tavi.cli, "build_parser", _interrupt)
    rc, out, err = run_cli(["data", "validate", "x"], capsys)
    assert rc == 130 and err.strip() == "interrupted", err


@pytest.mark.slow
def test_sigint_to_a_running_eval_exits_130_and_writes_nothing(tmp_path):
    """A real ``tavi eval`` process, interrupted after its first episode: exit 130, one line, no result file and
    no temporary left."""
    import selectors
    import time

    out = tmp_path / "res.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    # as from a terminal: a test run started in the background (``cmd &`` without job control) would hand the
    # child an ignored SIGINT, and Python then installs no Ctrl-C handler at all
    proc = subprocess.Popen([sys.executable, "-m", "tavi", "eval", "--policy", "expert", "--task", "peg_insertion",
                             "--placements", "random", "--episodes", "500", "--out", str(out), "-v"],
                            env=env, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=tmp_path,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines, deadline = [], time.monotonic() + 240
    sel = selectors.DefaultSelector()
    sel.register(proc.stderr, selectors.EVENT_READ)
    while time.monotonic() < deadline and not any("episode 0" in ln for ln in lines):
        if sel.select(timeout=1.0):
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line)
    assert any("episode 0" in ln for ln in lines), "".join(lines)
    proc.send_signal(signal.SIGINT)
    _, rest = proc.communicate(timeout=120)
    assert proc.returncode == 130, rest
    assert "Traceback" not in rest and rest.strip().splitlines()[-1] == "interrupted", rest
    assert not out.exists() and temporaries(tmp_path) == []


def test_tactile_eval_checks_the_encoder_kind_before_collecting(image_encoder, capsys, monkeypatch):
    import tavi.encoders.tactile as tactile

    monkeypatch.setattr(tactile, "collect_play_data", lambda *a, **k: pytest.fail("play data collected"))
    rc, out, err = run_cli(["encoder", "eval", "--kind", "tactile", "--encoders", image_encoder], capsys)
    assert_one_line_error(rc, err, 2, image_encoder, "not a tactile encoder")


@pytest.mark.parametrize("where", ["working directory", "its parent"])
def test_overwrite_never_replaces_the_working_directory(where, data, tmp_path, capsys, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    (work / "precious.txt").write_text("precious")
    monkeypatch.chdir(work)
    out = "." if where == "working directory" else ".."
    rc, _, err = run_cli(["data", "export", data["aligned"], "--format", "lerobot", "--out", out, "--overwrite"],
                         capsys)
    assert_one_line_error(rc, err, 2, out, "refusing to replace")
    assert (work / "precious.txt").read_text() == "precious"


def test_export_of_an_aligned_file_refuses_preprocessing_options(data, tmp_path, capsys):
    rc, _, err = run_cli(["data", "export", data["aligned"], "--format", "lerobot", "--out", tmp_path / "ds",
                          "--rate", "5"], capsys)
    assert_one_line_error(rc, err, 2, data["aligned"], "already preprocessed")
    assert not (tmp_path / "ds").exists()


def test_export_checks_an_integer_rate_before_preprocessing(data, tmp_path, capsys, monkeypatch):
    import importlib

    monkeypatch.setattr(importlib.import_module("tavi.data.lerobot"), "align_file",
                        lambda *a, **k: pytest.fail("preprocessing started"))
    rc, _, err = run_cli(["data", "export", data["demo"], "--format", "lerobot", "--out", tmp_path / "ds",
                          "--rate", "7.5"], capsys)
    assert_one_line_error(rc, err, 2, "--rate 7.5", "integer")


def test_import_tavi_registers_every_env_of_tavi_envs():
    """``import tavi`` registers the ids of the task registry (one table: tavi.envs.ENV_IDS)."""
    import gymnasium

    import tavi
    import tavi.envs

    assert dict(tavi.ENV_IDS) == dict(tavi.envs.ENV_IDS)
    for env_id in tavi.envs.ENV_IDS.values():
        assert gymnasium.registry[env_id].entry_point == "tavi.envs.dexterous_env:TaviEnv"


@pytest.mark.slow
def test_encoder_train_writes_only_where_out_says(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(["encoder", "train", "--kind", "tactile", "--loss", "byol", "--quick", "--steps", "2",
                            "--play-episodes", "1", "--play-steps", "4", "--no-progress", "--json",
                            "--out", "sub/enc.pt"], capsys)
    assert rc == 0, err
    res = json.loads(out)
    assert res["path"] == "sub/enc.pt" and res["logdir"] == str(Path("sub/tb/enc"))
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "MUJOCO_LOG.TXT") == ["sub"]
