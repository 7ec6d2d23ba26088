"""The demonstration file drives training: every source reads as the same 10 Hz aligned demonstration, demos that
do not fit the task are refused before any work, and the base policy replays exactly the file's commands."""

import json
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from tavi.data import load_demo, record_demo, save_demo
from tavi.data.preprocess import PreprocessConfig, align_file, save_aligned
from tavi.data.training import (DemoRequirements, base_actions, check_demo_fits, config_path, load_demos,
                                load_training_demos, observations)
from tavi.envs import TaviEnv
from tavi.envs.rollout import ExpertPolicy, run_episode
from tavi.io import InputError
from tavi.tasks import make_task

TASK = "sponge_flipping"


def _main(*argv):
    from tavi.cli import main

    return main([str(a) for a in argv])


def _req(**kw):
    return replace(DemoRequirements.of_task(make_task(TASK), 84), **kw)


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory):
    """The scripted expert's nominal demonstration of sponge flipping, as ``tavi demo`` writes it (84 px)."""
    env = TaviEnv(TASK)
    demo, _ = record_demo(env, seed=0)
    env.close()
    return save_demo(demo, tmp_path_factory.mktemp("demo") / "demo.h5")


def _rewrite(src: Path, dst: Path, edit) -> Path:
    """A copy of a demo file with ``edit(demo)`` applied (in memory, then saved)."""
    demo = load_demo(src)
    edit(demo)
    return save_demo(demo, dst)


def test_a_demo_file_reads_as_the_env_observations_and_actions(demo_file):
    # The file is the only source, and it holds what the env gave: the T + 1 observations bit for bit, and the T
    # executed targets (stored as float32).
    (d,) = load_demos(demo_file)
    env = TaviEnv(TASK)
    ep = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
    env.close()
    obs = observations(d)
    assert len(obs) == len(ep.observations) == env.config.episode_length + 1
    for key in ("image", "tactile", "hand_joints", "arm_pose"):
        assert np.array_equal(np.stack([o[key] for o in obs]), np.stack([o[key] for o in ep.observations])), key
    stored = load_demo(demo_file).actions.astype(np.float64)
    assert np.array_equal(stored, np.asarray(ep.actions).astype(np.float32))  # the executed targets, as float32
    base = base_actions(d)
    assert np.array_equal(base[:, :19], stored[:, :19])  # joints and wrist position: the file's values
    assert np.abs(base[:, 19:] - stored[:, 19:]).max() < 1e-7  # the wrist quaternion, normalised in float64
    assert np.abs(base[:, 19:] - np.asarray(ep.actions)[:, 19:]).max() < 1e-7
    assert np.allclose(np.linalg.norm(base[:, 19:], axis=1), 1.0, atol=1e-15)
    check_demo_fits(d, _req())


def test_every_source_kind_gives_the_same_training_input(demo_file, tmp_path):
    from tavi.data.lerobot import export_lerobot

    (ref,) = load_demos(demo_file)
    folder = tmp_path / "dir"
    folder.mkdir()
    (folder / "demo.h5").write_bytes(demo_file.read_bytes())
    (folder / "extra_01.h5").write_bytes(demo_file.read_bytes())
    aligned = save_aligned([align_file(demo_file, PreprocessConfig(drop_still=False))], tmp_path / "a.h5")
    export_lerobot(demo_file, tmp_path / "lerobot", config=PreprocessConfig(drop_still=False))
    for source, n in ((folder, 2), (aligned, 1), (tmp_path / "lerobot", 1)):
        demos = load_training_demos(source, _req())
        assert len(demos) == n, source
        d = demos[0]
        assert np.array_equal(base_actions(d), base_actions(ref)), source
        for key in ("hand_joints", "arm_pose", "tactile", "grid_index"):
            assert np.array_equal(getattr(d, key), getattr(ref, key)), (source, key)
        err = np.abs(d.image.astype(int) - ref.image.astype(int)).mean()
        assert err == 0 if source != tmp_path / "lerobot" else err < 8, (source, err)  # H.264 is lossy


def test_demo_to_lerobot_to_training_input_round_trip(demo_file, tmp_path, image_encoder):
    # tavi-demo -> LeRobot v3 export -> --demo of a training run: the trainer replays the same commands and
    # matches the same final frame (up to the video codec).
    from tavi.data.lerobot import export_lerobot
    from tavi.learner.config import TrainConfig
    from tavi.learner.trainer import TaviTrainer

    export_lerobot(demo_file, tmp_path / "lerobot", config=PreprocessConfig(drop_still=False))
    cfg = dict(task=TASK, image_encoder=str(image_encoder), steps=200)
    via = TaviTrainer(TrainConfig(demo=str(tmp_path / "lerobot"), **cfg), tmp_path / "r1")
    direct = TaviTrainer(TrainConfig(demo=str(demo_file), **cfg), tmp_path / "r2")
    assert np.array_equal(via.demo_actions, direct.demo_actions)
    cos = float((via.expert_reward_feats * direct.expert_reward_feats).sum(-1).min())
    assert cos > 0.98, cos
    # the default export drops still steps: its commands skip control steps, refused for the base policy
    export_lerobot(demo_file, tmp_path / "dropped")
    with pytest.raises(InputError, match="skips control steps"):
        load_training_demos(tmp_path / "dropped", _req())
    assert len(load_training_demos(demo_file, _req(), more=[tmp_path / "dropped"])) == 2  # fine as encoder frames


def test_demos_that_do_not_fit_the_task_are_refused_naming_file_and_field(demo_file, tmp_path):
    no_tactile = tmp_path / "nt.h5"
    no_tactile.write_bytes(demo_file.read_bytes())
    with h5py.File(no_tactile, "a") as f:  # a file without a tactile stream (save_demo would refuse to write it)
        del f["streams/tactile"]

    def counts(d):
        d.streams["tactile"].units = "counts"

    cases = [
        (demo_file, _req(task="peg_insertion"), "task is 'sponge_flipping', not the run's task 'peg_insertion'"),
        (demo_file, _req(image_size=64), "84x84 px (camera resolution), the run needs 64x64"),
        (demo_file, _req(episode_length=50), "longer than a sponge_flipping episode"),
        (no_tactile, _req(), "missing stream 'tactile'"),
        (_rewrite(demo_file, tmp_path / "counts.h5", counts), _req(), "tactile_units is 'counts'"),
    ]
    d = align_file(demo_file, PreprocessConfig(drop_still=False))
    d.action = d.action[:, :22]
    cases.append((save_aligned([d], tmp_path / "short_action.h5"), _req(), "action has shape (96, 22)"))
    slow = align_file(demo_file, PreprocessConfig(rate_hz=5.0, drop_still=False))
    cases.append((save_aligned([slow], tmp_path / "5hz.h5"), _req(), "0.2 s apart, the control period is 0.1 s"))
    zero = align_file(demo_file, PreprocessConfig(drop_still=False))
    zero.action[7, 19:] = 0.0
    cases.append((save_aligned([zero], tmp_path / "zero_quat.h5"), _req(), "zero wrist quaternion (dims 19-22) at "
                                                                            "step 7"))
    for path, req, msg in cases:
        with pytest.raises(InputError) as e:
            load_training_demos(path, req)
        text = str(e.value)
        assert msg in text and str(path) in text and "\n" not in text, (path, text)
    with pytest.raises(InputError, match="no such demonstration"):
        load_demos(tmp_path / "nothing.h5")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no demonstrations here"):
        load_demos(tmp_path / "empty")


def test_the_cli_refuses_a_misfit_demo_before_any_work(demo_file, tmp_path, capsys, image_encoder):
    bad = _rewrite(demo_file, tmp_path / "counts.h5", lambda d: setattr(d.streams["tactile"], "units", "counts"))
    for argv in (("train", "--out", tmp_path / "r", "--demo", bad, "--image-encoder", image_encoder),
                 ("run", "--quick", "--out", tmp_path / "r", "--demo", bad),
                 ("run", "--quick", "--out", tmp_path / "r", "--task", "peg_insertion", "--demo", demo_file),
                 ("eval", "--task", "peg_insertion", "--policy", "openloop", "--demo", demo_file)):
        rc = _main(*argv)
        err = capsys.readouterr().err
        assert rc == 2 and err.startswith("error: ") and err.count("\n") == 1, (argv, err)
        assert "counts" in err or "not the run's task" in err, err
        assert not (tmp_path / "r").exists(), argv


def test_frozen_commands_freeze_the_base_policy(demo_file, tmp_path, capsys, image_encoder):
    # Replacing the commands in the file changes what the base policy does: commands that hold the first target
    # (the hand and wrist never move) succeed nowhere, while the original's replay succeeds somewhere.
    def freeze(d):
        for name in ("hand_commanded", "arm_commanded"):
            s = d.streams[name]
            s.data = np.repeat(s.data[:1], len(s.data), axis=0)
        d.actions = np.repeat(d.actions[:1], len(d.actions), axis=0)

    frozen = _rewrite(demo_file, tmp_path / "frozen.h5", freeze)
    outcomes = {}
    for name, path in (("original", demo_file), ("frozen", frozen)):
        assert _main("eval", "--task", TASK, "--policy", "openloop", "--demo", path, "--json", "--no-progress") == 0
        outcomes[name] = json.loads(capsys.readouterr().out)
    assert outcomes["frozen"]["successes"] == 0 and outcomes["frozen"]["episodes"] == 10
    assert outcomes["original"]["successes"] >= 1

    from tavi.learner.config import TrainConfig
    from tavi.learner.trainer import TaviTrainer

    trainer = TaviTrainer(TrainConfig(task=TASK, image_encoder=str(image_encoder), demo=str(frozen)), tmp_path / "r")
    first = load_demo(frozen).actions[0].astype(np.float64)
    assert np.array_equal(trainer.demo_actions, np.repeat(trainer.demo_actions[:1], len(trainer.demo_actions), 0))
    assert np.abs(trainer.demo_actions[0] - first).max() < 1e-7  # the file's first command (quaternion normalised)


def test_config_records_the_demo_path_and_resume_reads_it(demo_file, tmp_path, image_encoder):
    from tavi.learner.trainer import read_checkpoint, train_tavi
    from tavi.learner.config import TrainConfig

    out = tmp_path / "run"
    (out / "demos").mkdir(parents=True)
    (out / "demos" / "demo.h5").write_bytes(demo_file.read_bytes())
    assert config_path(out / "demos" / "demo.h5", out / "train") == "../demos/demo.h5"
    assert config_path(out / "train" / "d.h5", out / "train") == "d.h5"
    assert config_path(demo_file, out / "train") == str(demo_file.resolve())
    cfg = TrainConfig(task=TASK, image_encoder=str(image_encoder), demo=str(out / "demos"), steps=95,
                      video_every=0)
    train_tavi(cfg, out / "train", progress=False)
    saved = json.loads((out / "train" / "config.json").read_text())
    assert saved["demo"] == "../demos"
    trainer = train_tavi(None, out / "train", resume=True, steps=190, progress=False)
    assert trainer.episode == 2 and trainer.config.demo == "../demos"
    assert read_checkpoint(out / "train" / "checkpoint.pt")["config"]["demo"] == "../demos"


def test_a_run_without_demo_records_one_and_then_uses_that_file(tmp_path, image_encoder):
    from tavi.learner.config import TrainConfig
    from tavi.learner.trainer import train_tavi

    cfg = TrainConfig(task=TASK, image_encoder=str(image_encoder), steps=95, video_every=0)
    trainer = train_tavi(cfg, tmp_path / "r", progress=False)
    assert json.loads((tmp_path / "r" / "config.json").read_text())["demo"] == "demo.h5"
    (d,) = load_demos(tmp_path / "r" / "demo.h5")
    assert np.array_equal(trainer.demo_actions, base_actions(d))
    policy = torch.load(tmp_path / "r" / "policy.pt", weights_only=True)
    assert np.array_equal(policy["demo_actions"].numpy(), base_actions(d))
    resumed = train_tavi(None, tmp_path / "r", resume=True, steps=190, progress=False)
    assert resumed.episode == 2 and np.array_equal(resumed.demo_actions, trainer.demo_actions)


@pytest.mark.slow
def test_run_with_a_demo_recorded_by_tavi_demo_equals_the_default_run(tmp_path, capsys):
    # `tavi demo` records the same files `tavi run` records for itself; given them, the run is the same.
    assert _main("demo", "--task", TASK, "--out", tmp_path / "d", "--extra", "4", "--no-progress", "--json") == 0
    capsys.readouterr()
    runs = {}
    for name, extra in (("default", ()), ("given", ("--demo", tmp_path / "d"))):
        assert _main("run", "--quick", "--task", TASK, "--seed", "0", "--out", tmp_path / name, "--no-progress",
                     *extra) == 0
        capsys.readouterr()
        runs[name] = json.loads((tmp_path / name / "results.json").read_text())
    a, b = runs["default"], runs["given"]
    for key in ("successes", "base_successes", "per_episode", "train_episodes", "env_steps", "demos", "demo_steps"):
        assert a[key] == b[key], key
    assert a["demo"] == "demos" and b["demo"] == str((tmp_path / "d").resolve())
    pa, pb = (torch.load(tmp_path / n / "train" / "policy.pt", weights_only=True) for n in ("default", "given"))
    assert torch.equal(pa["demo_actions"], pb["demo_actions"])
    ha, hb = (torch.load(tmp_path / n / "train" / "checkpoint.pt", weights_only=False)["history"]
              for n in ("default", "given"))
    assert [h["reward"] for h in ha] == [h["reward"] for h in hb]
    for f in ("demo.h5", "extra_04.h5"):
        with h5py.File(tmp_path / "default" / "demos" / f) as x, h5py.File(tmp_path / "d" / f) as y:
            assert np.array_equal(x["actions/data"][()], y["actions/data"][()])


def test_a_raw_holodex_recording_is_refused_with_the_import_command(tmp_path):
    from test_data_holodex import write_holodex

    write_holodex(tmp_path / "rec" / "demonstration_1")
    with pytest.raises(InputError, match="a Holo-Dex recording; import it first"):
        load_demos(tmp_path / "rec")


def test_encoder_training_takes_its_frames_from_demo_files(demo_file, tmp_path):
    from tavi.encoders.cli import train_command

    res = train_command(TASK, "image", "tavi", out=tmp_path / "enc.pt", steps=2, root=tmp_path / "root",
                        progress=False, demo=str(demo_file), val_fraction=0.0)
    assert res["train_demos"] == 1 and Path(res["path"]).is_file()
    assert not (tmp_path / "root" / TASK / "cache").exists()  # no scripted rollouts were made
    small = tmp_path / "small"
    small.mkdir()
    env = TaviEnv(TASK, image_size=32)
    save_demo(record_demo(env, seed=0)[0], small / "b.h5")
    env.close()
    (small / "a.h5").write_bytes(demo_file.read_bytes())
    with pytest.raises(InputError, match="different image sizes"):
        train_command(TASK, "image", "tavi", out=tmp_path / "enc2.pt", steps=2, root=tmp_path / "root",
                      progress=False, demo=str(small))
