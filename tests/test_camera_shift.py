"""The camera experiment's camera moves (paper Table IV): the shift moves the rendered camera for training and
evaluation, never the recorded demos; bad shifts are refused; ``tavi experiment camera`` lists its runs."""

import json

import numpy as np
import pytest

from tavi.envs import TaviEnv, make_env
from tavi.tasks.camera import CAMERA_SHIFTS, CameraConfig, parse_camera_shift

TASK = "bowl_unstacking"


def _sim(env):
    """The TaviEnv behind a make_env env (RobotEnv -> SafeRobot -> SimRobot)."""
    return env.robot.robot.env


def test_presets_and_custom_shifts_parse():
    assert parse_camera_shift("none").is_none
    assert parse_camera_shift("2cm").offset == (0.02, 0.0, 0.0) and not parse_camera_shift("2cm").per_episode
    assert parse_camera_shift("2-10cm").per_episode
    rot = parse_camera_shift("12cm+rotation")
    assert np.linalg.norm(rot.offset) == pytest.approx(0.12) and rot.yaw != 0
    custom = parse_camera_shift("0.01,-0.02,0.03,5")
    assert custom.offset == (0.01, -0.02, 0.03) and custom.yaw == 5.0 and custom.name == "0.01,-0.02,0.03,5"
    assert set(CAMERA_SHIFTS) == {"none", "2cm", "2-10cm", "12cm+rotation"}


@pytest.mark.parametrize("text, words", [
    ("1cm", "expected one of none"), ("0.1,0", "expected one of none"), ("a,b,c", "expected one of none"),
    ("0.5,0,0", "within ±0.3 m"), ("0,0,0,90", "yaw must be within"), ("nan,0,0", "expected one of none"),
    (3, "expected one of none"),
])
def test_bad_shifts_are_clear_errors(text, words):
    with pytest.raises(ValueError, match=words):
        parse_camera_shift(text)


def test_moved_camera_geometry():
    cam = CameraConfig()
    right, up, fwd = cam.axes()
    moved = cam.moved((0.02, 0.0, 0.0))
    np.testing.assert_allclose(np.subtract(moved.pos, cam.pos), 0.02 * right, atol=1e-12)
    np.testing.assert_allclose(moved.axes()[2], fwd, atol=1e-12)  # a pure move keeps the orientation
    turned = cam.moved((0.0, 0.0, 0.0), yaw=10.0)
    assert turned.pos == cam.pos
    cos = float(np.dot(turned.axes()[2][:2], fwd[:2]) / np.linalg.norm(turned.axes()[2][:2]) / np.linalg.norm(fwd[:2]))
    assert np.degrees(np.arccos(cos)) == pytest.approx(10.0)
    assert np.cross(fwd, turned.axes()[2])[2] > 0  # positive yaw turns to the left (counter-clockwise)


def test_camera_quaternion_is_mujocos():
    """:meth:`CameraConfig.quat` is the orientation MuJoCo compiles from the scene's ``xyaxes``."""
    env = TaviEnv(TASK, render_image=False)
    np.testing.assert_allclose(env.model.cam_quat[env._camera_id], env.camera.quat(), atol=1e-6)
    env.close()


def test_the_shift_moves_the_rendered_camera_but_not_the_calibration():
    images, cams = {}, {}
    for shift in ("none", "2cm", "12cm+rotation", "0.05,0,0"):
        env = TaviEnv(TASK, camera_shift=shift)
        obs, _ = env.reset(seed=0, options={"placement": env.config.nominal})
        images[shift], cams[shift] = obs["image"].astype(int), env.view_camera
        assert env.camera == TaviEnv(TASK, render_image=False).camera  # the calibration stays the task's
        np.testing.assert_allclose(env.data.cam_xpos[env._camera_id], env.view_camera.pos, atol=1e-9)
        env.close()
    assert cams["none"].pos == TaviEnv(TASK, render_image=False).camera.pos
    nominal = np.asarray(cams["none"].pos)
    assert np.linalg.norm(np.asarray(cams["2cm"].pos) - nominal) == pytest.approx(0.02)
    assert np.linalg.norm(np.asarray(cams["12cm+rotation"].pos) - nominal) == pytest.approx(0.12)
    diff = {s: np.abs(images[s] - images["none"]).mean() for s in images}
    assert diff["none"] == 0
    assert 0 < diff["2cm"] < diff["0.05,0,0"]  # a larger move changes the image more
    assert diff["12cm+rotation"] > diff["2cm"]


def test_a_per_episode_shift_draws_reproducible_moves_of_2_to_10cm():
    env = TaviEnv(TASK, render_image=False, camera_shift="2-10cm", camera_seed=4)
    placements = env.task.config.eval_placements
    pos = []
    for p in placements:  # as the evaluation resets: one seed, ten placements
        env.reset(seed=0, options={"placement": p})
        pos.append(np.asarray(env.view_camera.pos))
    nominal = np.asarray(env.camera.pos)
    dist = [np.linalg.norm(q - nominal) for q in pos]
    assert all(0.02 - 1e-9 <= d <= 0.10 + 1e-9 for d in dist)
    assert len({round(d, 6) for d in dist}) == len(placements)  # every episode its own move
    env.reset(seed=0, options={"placement": placements[3]})  # the same episode again: the same move
    np.testing.assert_allclose(env.view_camera.pos, pos[3])
    other = TaviEnv(TASK, render_image=False, camera_shift="2-10cm", camera_seed=5)
    other.reset(seed=0, options={"placement": placements[3]})
    assert not np.allclose(other.view_camera.pos, pos[3])  # another camera seed, other moves
    for e in (env, other):
        e.close()


def test_make_env_passes_the_shift_and_refuses_it_for_a_served_robot():
    from tavi.io import InputError

    env = make_env(TASK, render_image=False, camera_shift="2cm")
    env.reset(seed=0)
    assert _sim(env).camera_shift.name == "2cm" and _sim(env).view_camera != _sim(env).camera
    env.close()
    with pytest.raises(InputError, match="camera-shift 2cm.*own"):
        make_env(TASK, robot="tcp://127.0.0.1:1", camera_shift="2cm")


def test_train_config_checks_the_shift():
    from tavi.learner.config import TrainConfig

    assert TrainConfig(task=TASK, camera_shift="2-10cm").to_dict()["camera_shift"] == "2-10cm"
    with pytest.raises(ValueError, match="camera_shift: expected one of"):
        TrainConfig(task=TASK, camera_shift="sideways")
    with pytest.raises(ValueError, match="robot at tcp://h:1 has its own"):
        TrainConfig(task=TASK, camera_shift="2cm", robot="tcp://h:1")
    assert TrainConfig(task=TASK, robot="tcp://h:1").camera_shift == "none"


def test_cli_refuses_a_bad_shift(capsys):
    from tavi.cli import main

    with pytest.raises(SystemExit) as e:  # an argparse error: one line, exit 2
        main(["eval", "--task", TASK, "--policy", "openloop", "--camera-shift", "3cm"])
    assert e.value.code == 2
    assert "argument --camera-shift: expected one of none" in capsys.readouterr().err
    assert main(["run", "--task", TASK, "--camera-shift", "0,0,1", "--out", "x"]) == 2
    assert "within ±0.3 m" in capsys.readouterr().err


@pytest.mark.slow
def test_training_sees_the_moved_camera_the_demo_does_not_and_resume_keeps_it(image_encoder, tmp_path, capsys):
    from tavi.cli import main
    from tavi.data import load_demo, record_demo
    from tavi.learner.config import TrainConfig
    from tavi.learner.drqv2 import DrQv2Config
    from tavi.learner.policy import load_policy
    from tavi.learner.trainer import train_tavi

    cfg = TrainConfig(task=TASK, image_encoder=image_encoder, steps=10_000, video_every=0, learner="drqv2",
                      camera_shift="12cm+rotation", drqv2=DrQv2Config(seed_steps=60, ou_steps=60, batch_size=32,
                                                                      hidden_dim=32, feature_dim=16))
    tr = train_tavi(cfg, tmp_path / "run", progress=False, max_episodes=1)
    # the recorded expert demo is from the calibrated view: the same images as a demo recorded with no shift
    demo = load_demo(tmp_path / "run" / "demo.h5")
    env = TaviEnv(TASK)
    plain, _ = record_demo(env, seed=0)
    env.close()
    np.testing.assert_array_equal(demo.streams["image"].data, plain.streams["image"].data)
    # the training env's camera is moved: its first image at the demo's placement differs from the demo's
    obs, _ = tr.env.reset(seed=0, options={"placement": tr.task.config.nominal})
    assert np.abs(obs["image"].astype(int) - demo.streams["image"].data[0].astype(int)).mean() > 5
    assert json.loads((tmp_path / "run" / "config.json").read_text())["camera_shift"] == "12cm+rotation"
    assert load_policy(tmp_path / "run").camera_shift == "12cm+rotation"
    resumed = train_tavi(None, tmp_path / "run", resume=True, progress=False, max_episodes=1)
    assert resumed.config.camera_shift == "12cm+rotation" and _sim(resumed.env).camera_shift.name == "12cm+rotation"
    # --resume takes the run's own shift: giving one is refused
    assert main(["train", "--resume", "--out", str(tmp_path / "run"), "--camera-shift", "2cm"]) == 2
    assert "camera_shift" in capsys.readouterr().err


def test_the_camera_experiment_lists_a_run_per_shift_and_seed():
    from tavi.experiments.specs import PAPER, grid

    specs, notes = grid("camera", seeds=2)
    assert not notes
    assert [(s.task, s.method, s.variant, s.seed) for s in specs] == [
        (TASK, "tavi", v, seed) for v in CAMERA_SHIFTS for seed in (0, 1)]
    assert all(s.option("camera_shift") == s.variant for s in specs)
    assert set(PAPER["camera"]) == set(CAMERA_SHIFTS)
    assert [PAPER["camera"][v][TASK] for v in CAMERA_SHIFTS] == [9, 6, 2, 1]
    specs, _ = grid("camera", seeds=1, learner="two_level")
    assert all(s.option("learner") == "two_level" for s in specs)


def test_an_experiment_run_passes_the_shift_to_tavi_run(monkeypatch, tmp_path):
    import tavi.pipeline as pipeline
    from tavi.experiments.grid import run_spec
    from tavi.experiments.specs import grid

    seen = {}
    monkeypatch.setattr(pipeline, "run_main", lambda config: seen.setdefault("cfg", config))
    spec = [s for s in grid("camera", seeds=1)[0] if s.variant == "2-10cm"][0]
    run_spec(spec, tmp_path, quick=True)
    assert seen["cfg"].train.camera_shift == "2-10cm" and seen["cfg"].train.task == TASK


def test_the_camera_experiment_writes_its_table_beside_the_papers(tmp_path):
    from tavi.experiments import run_experiment

    def runner(spec, run_dir, quick):  # no simulation: success falls with the shift
        n = {"none": 8, "2cm": 5, "2-10cm": 3, "12cm+rotation": 1}[spec.variant]
        res = {"task": spec.task, "method": spec.method, "seed": spec.seed, "success_rate": n / 10, "successes": n,
               "episodes": 10, "wall_s": 0.0, "quick": quick, "camera_shift": spec.option("camera_shift")}
        (run_dir / "results.json").write_text(json.dumps(res))
        return res

    res = run_experiment("camera", tmp_path / "cam", seeds=1, backend="local", runner=runner, progress=False)
    assert not res.failed and len(res.ran) == len(CAMERA_SHIFTS)
    table = (tmp_path / "cam" / "table.md").read_text()
    for shift, mine, paper in (("none", 8, 9), ("2cm", 5, 6), ("2-10cm", 3, 2), ("12cm+rotation", 1, 1)):
        assert f"| {shift} | {mine}" in table and f"paper {paper}" in table, (shift, table)
