"""The paper's preprocessing: timestamp alignment, 10 Hz grid, still-step dropping, actions, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tavi.tasks import make_task
from tavi.cli import main
from tavi.data import record_demo, save_demo
from tavi.data.demo import Demo, DemoFormatError, Stream
from tavi.data.preprocess import (
    PreprocessConfig,
    align_demo,
    keep_mask,
    latest_at_or_before,
    load_aligned,
    preprocess,
)
from tavi.envs import TaviEnv
from tavi.evaluation.evaluate import run_episode
from tavi.evaluation.policies import ExpertPolicy
from tavi.robot.allegro import fingertip_positions

HOME = np.linspace(0.2, 1.0, 16).astype(np.float32)


def _tips_moving(steps_m: list[float]) -> np.ndarray:
    """(N, 4, 3) fingertips where all tips move together along x by the given per-step amounts (12-d norm = 2x)."""
    x = np.concatenate([[0.0], np.cumsum(steps_m)]) / 2.0  # 4 tips moving d/2 each -> 12-d norm d
    tips = np.zeros((len(x), 4, 3))
    tips[:, :, 0] = x[:, None]
    return tips


def test_still_demo_keeps_first_and_last_only():
    tips = np.zeros((20, 4, 3))
    keep = keep_mask(tips, np.zeros((20, 3)), PreprocessConfig())
    assert np.flatnonzero(keep).tolist() == [0, 19]
    keep = keep_mask(tips, np.zeros((20, 3)), PreprocessConfig(keep_last=False))
    assert np.flatnonzero(keep).tolist() == [0]
    assert keep_mask(tips, np.zeros((20, 3)), PreprocessConfig(drop_still=False)).all()


def test_cumulative_path_length_reaches_the_threshold():
    # 3 mm per step: 3, 6, 9, 12 mm -> the 4th step reaches 1 cm, then the sum restarts
    tips = _tips_moving([0.003] * 12)
    keep = keep_mask(tips, np.zeros((13, 3)), PreprocessConfig(keep_last=False))
    assert np.flatnonzero(keep).tolist() == [0, 4, 8, 12]
    # a configurable threshold: 6 mm -> every 2nd step
    keep = keep_mask(tips, np.zeros((13, 3)), PreprocessConfig(hand_threshold_m=0.006, keep_last=False))
    assert np.flatnonzero(keep).tolist() == [0, 2, 4, 6, 8, 10, 12]


def test_path_length_vs_displacement_on_oscillation():
    # the fingertips go back and forth by 6 mm: the path grows, the displacement from the start never reaches 1 cm
    tips = _tips_moving([0.006, -0.006] * 5)
    path = keep_mask(tips, np.zeros((11, 3)), PreprocessConfig(keep_last=False))
    disp = keep_mask(tips, np.zeros((11, 3)), PreprocessConfig(accumulate="displacement", keep_last=False))
    assert np.flatnonzero(path).tolist() == [0, 2, 4, 6, 8, 10]
    assert np.flatnonzero(disp).tolist() == [0]


def test_arm_movement_alone_keeps_steps():
    pos = np.zeros((7, 3))
    pos[:, 2] = np.arange(7) * 0.005  # 5 mm per step
    keep = keep_mask(np.zeros((7, 4, 3)), pos, PreprocessConfig(keep_last=False))
    assert np.flatnonzero(keep).tolist() == [0, 2, 4, 6]
    keep = keep_mask(np.zeros((7, 4, 3)), pos, PreprocessConfig(arm_threshold_m=0.02, keep_last=False))
    assert np.flatnonzero(keep).tolist() == [0, 4]


def test_latest_sample_at_or_before():
    ts = np.array([0.0, 0.03, 0.07, 0.1, 0.13])
    rows = latest_at_or_before(ts, np.array([0.0, 0.05, 0.1 - 1e-9, 0.1, 0.2]))
    assert rows.tolist() == [0, 1, 3, 3, 4]  # exact matches (within 1 µs) count as "at"
    assert latest_at_or_before(ts, np.array([-0.01])).tolist() == [-1]


def _demo(n_grid: int = 11, cam_start: float = 0.0, arm_commanded: bool = True) -> Demo:
    """Streams at 30/100/300/100 Hz and commands at 30 Hz, with values that encode their own sample index."""
    dur = (n_grid - 1) / 10.0

    def ts(rate, start=0.0):
        return start + np.arange(int(round((dur - start) * rate)) + 1) / rate

    t_img, t_tac, t_hand, t_arm, t_cmd = ts(30, cam_start), ts(100), ts(300), ts(100), ts(30)
    img = np.zeros((len(t_img), 4, 4, 3), np.uint8)
    img[:, 0, 0, 0] = np.arange(len(t_img)) % 256
    tac = np.zeros((len(t_tac), 15, 4, 4, 3), np.float32)
    tac[:, 0, 0, 0, 2] = np.arange(len(t_tac))
    hand = np.tile(HOME, (len(t_hand), 1))
    hand[:, 1] += np.arange(len(t_hand)) * 1e-3  # the index finger flexes steadily
    arm = np.tile([0.0, 0.0, 0.2, 1, 0, 0, 0], (len(t_arm), 1)).astype(np.float32)
    arm[:, 0] = np.arange(len(t_arm)) * 1e-4
    cmd = np.tile(HOME, (len(t_cmd), 1))
    cmd[:, 0] = np.arange(len(t_cmd))
    streams = {"image": Stream(img, t_img), "tactile": Stream(tac, t_tac, "N"), "hand_joints": Stream(hand, t_hand),
               "arm_pose": Stream(arm, t_arm), "hand_commanded": Stream(cmd, t_cmd)}
    if arm_commanded:
        acmd = np.tile([0.0, 0.0, 0.2, 1, 0, 0, 0], (len(t_cmd), 1)).astype(np.float32)
        acmd[:, 1] = np.arange(len(t_cmd))
        streams["arm_commanded"] = Stream(acmd, t_cmd)
    actions = np.zeros((n_grid - 1, 23), np.float32)
    return Demo(task="t", streams=streams, actions=actions, action_timestamps=np.arange(n_grid - 1) / 10.0)


def test_alignment_picks_latest_sample_and_command_of_the_period():
    demo = _demo()
    a = align_demo(demo, PreprocessConfig(drop_still=False))
    np.testing.assert_allclose(a.timestamps, np.arange(11) / 10.0)
    np.testing.assert_array_equal(a.indices["image"], np.arange(11) * 3)
    np.testing.assert_array_equal(a.indices["tactile"], np.arange(11) * 10)
    np.testing.assert_array_equal(a.indices["hand_joints"], np.arange(11) * 30)
    np.testing.assert_array_equal(a.image[:, 0, 0, 0], np.arange(11) * 3)
    np.testing.assert_array_equal(a.tactile[:, 0, 0, 0, 2], np.arange(11) * 10)
    np.testing.assert_array_equal(a.hand_joints, demo.streams["hand_joints"].data[np.arange(11) * 30])
    np.testing.assert_allclose(a.fingertips, fingertip_positions(a.hand_joints), atol=1e-6)
    np.testing.assert_array_equal(a.state, np.concatenate([a.hand_joints, a.arm_pose], 1))
    # commands at 30 Hz: the action for [t, t + 0.1) is the last command sent before t + 0.1 (row 3k + 2),
    # and after the last command the last one holds
    np.testing.assert_array_equal(a.action[:10, 0], np.arange(10) * 3 + 2)
    np.testing.assert_array_equal(a.action[:10, 17], np.arange(10) * 3 + 2)
    assert a.action[10, 0] == 30


def test_without_arm_commands_the_next_arm_pose_is_the_action():
    a = align_demo(_demo(arm_commanded=False), PreprocessConfig(drop_still=False))
    np.testing.assert_array_equal(a.indices["action_arm:arm_pose"][:10], np.arange(1, 11) * 10)
    np.testing.assert_allclose(a.action[:10, 16], np.arange(1, 11) * 10 * 1e-4, rtol=1e-5)
    assert a.indices["action_arm:arm_pose"][10] == 100  # last grid time: its own (last) sample


def test_grid_starts_at_the_latest_first_sample():
    a = align_demo(_demo(cam_start=0.25), PreprocessConfig(drop_still=False))
    np.testing.assert_allclose(a.timestamps, 0.25 + np.arange(8) / 10.0)
    assert a.indices["hand_joints"][0] == int(round(0.25 * 300))


def test_streams_that_do_not_overlap_are_an_error():
    demo = _demo()
    demo.streams["image"] = Stream(demo.streams["image"].data, demo.streams["image"].timestamps + 5.0)
    with pytest.raises(DemoFormatError, match=r"do not overlap.*streams/\w+ ends at .* before streams/image starts"):
        align_demo(demo)


@pytest.fixture(scope="module")
def sim_demos(tmp_path_factory):
    """Nominal expert demos of both tasks, saved, plus the plain 10 Hz observations of sponge flipping."""
    root = tmp_path_factory.mktemp("demos")
    out = {}
    for task in ("sponge_flipping", "peg_insertion"):
        env = TaviEnv(task, image_size=32)
        demo, _ = record_demo(env, seed=0)
        out[task] = save_demo(demo, root / f"{task}.h5")
        if task == "sponge_flipping":
            out["plain"] = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0,
                                       record=True)
        env.close()
    return out


def test_sim_tuples_equal_the_env_observations(sim_demos, tmp_path):
    preprocess(sim_demos["sponge_flipping"], tmp_path / "all.h5", PreprocessConfig(drop_still=False))
    a = load_aligned(tmp_path / "all.h5")[0]
    obs = sim_demos["plain"].observations
    T = make_task("sponge_flipping").config.episode_length
    assert len(a) == len(obs) == T + 1
    for key in ("hand_joints", "arm_pose", "tactile", "image"):
        np.testing.assert_array_equal(getattr(a, key), np.stack([o[key] for o in obs]), err_msg=key)
    actions = np.asarray(sim_demos["plain"].actions, np.float32)
    np.testing.assert_array_equal(a.action[:T], actions)
    np.testing.assert_array_equal(a.action[T], actions[-1])


def test_preprocess_cli_json(sim_demos, tmp_path, capsys):
    assert main(["data", "preprocess", str(sim_demos["sponge_flipping"].parent), "--out", str(tmp_path / "o.h5"),
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    kept = res["kept_per_demo"]
    assert set(kept) == {"sponge_flipping", "peg_insertion"}
    lengths = {t: make_task(t).config.episode_length for t in ("sponge_flipping", "peg_insertion")}
    assert res["grid_per_demo"] == {t: n + 1 for t, n in lengths.items()}
    for name, k in kept.items():
        assert 30 < k < res["grid_per_demo"][name]  # still steps dropped, most kept
    demos = {d.name: d for d in load_aligned(tmp_path / "o.h5")}
    d = demos["sponge_flipping"]
    assert len(d) == kept["sponge_flipping"] and d.grid_index[0] == 0 and d.grid_index[-1] == lengths["sponge_flipping"]
    assert d.state.shape == (len(d), 23) and d.tactile.shape == (len(d), 15, 4, 4, 3)
    assert d.image.shape == (len(d), 32, 32, 3) and d.tactile_units == "N"
    # every dropped step moved less than the threshold since the previous kept one (path length)
    tips = fingertip_positions(_whole_grid(sim_demos["sponge_flipping"], tmp_path).hand_joints)
    steps = np.linalg.norm(np.diff(tips.reshape(len(tips), -1), axis=0), axis=1)
    for a, b in zip(d.grid_index[:-1], d.grid_index[1:]):
        if b - a > 1:
            assert steps[a:b - 1].sum() < 0.01 + 1e-6
    # a stricter threshold keeps fewer steps
    assert main(["data", "preprocess", str(sim_demos["peg_insertion"]), "--out", str(tmp_path / "p.h5"), "--json",
                 "--hand-threshold", "0.03", "--arm-threshold", "0.03"]) == 0
    assert json.loads(capsys.readouterr().out)["kept_per_demo"]["peg_insertion"] < kept["peg_insertion"]


def _whole_grid(path, tmp_path):
    preprocess(path, tmp_path / "nodrop.h5", PreprocessConfig(drop_still=False))
    return load_aligned(tmp_path / "nodrop.h5")[0]


def test_failed_preprocess_leaves_nothing(sim_demos, tmp_path, capsys):
    src = tmp_path / "in"
    src.mkdir()
    (src / "a.h5").write_bytes(sim_demos["sponge_flipping"].read_bytes())
    (src / "b.h5").write_bytes(sim_demos["peg_insertion"].read_bytes()[:5000])  # truncated
    out = tmp_path / "out"
    out.mkdir()
    assert main(["data", "preprocess", str(src), "--out", str(out / "o.h5")]) == 2
    err = capsys.readouterr().err
    assert "b.h5" in err and "truncated or corrupt" in err
    assert list(out.iterdir()) == []
