"""The offline reward-ranking benchmark (``python -m tavi.bench.reward_auroc --offline``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tavi.bench.reward_auroc import OUTCOMES, in_view, main, ot_returns, outcome_of, ranking_of


def test_outcome_classes():
    assert outcome_of(True, False, 0.0) == "success"
    assert outcome_of(False, True, 0.1) == "broken"
    assert outcome_of(False, False, 0.05) == "dropped"
    assert outcome_of(False, False, 0.005) == "missed"


def test_ranking_per_failure_mode():
    ret = np.array([-1.0, -1.5, -2.0, -0.5, -3.0, -3.0])
    out = np.array(["success", "success", "broken", "dropped", "missed", "missed"])
    r = ranking_of(ret, out)
    assert r["counts"] == {"success": 2, "broken": 1, "dropped": 1, "missed": 2}
    assert r["auroc_broken"] == 1.0 and r["auroc_dropped"] == 0.0 and r["auroc_missed"] == 1.0
    assert r["auroc_all"] == pytest.approx(0.75)
    assert ranking_of(ret[:2], out[:2])["auroc_broken"] is None  # no failure of that kind


def test_in_view_of_the_default_camera():
    from tavi.tasks.camera import CameraConfig

    cam = CameraConfig()
    assert in_view(cam, cam.target)
    assert in_view(cam, (*cam.backproject(0.05, 0.95), 0.0))
    assert not in_view(cam, (0.06, -0.6, 0.0))  # far in front of the table, below the image
    assert not in_view(cam, np.asarray(cam.pos) + (np.asarray(cam.pos) - np.asarray(cam.target)))  # behind


class _Mean:
    """A toy encoder: the image's mean colour (3 features)."""

    def encode(self, x):
        return np.asarray(x, float).reshape(len(x), -1, 3).mean(axis=1) + 1e-3


def test_ot_returns_is_the_trainers_reward_sum():
    from tavi.reward import RewardConfig
    from tavi.reward.ot import ot_rewards

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (3, 12, 4, 4, 3), dtype=np.uint8)
    goal = frames[0, -1]
    ret = ot_returns(_Mean(), frames, goal)
    enc = _Mean()
    want = [ot_rewards(enc.encode(f), enc.encode(goal[None]), RewardConfig())[0].sum() for f in frames]
    np.testing.assert_allclose(ret, want)
    assert ret[0] > ret[1:].min()  # the episode whose last frame is the goal is not the worst


def test_offline_needs_a_task(capsys):
    assert main(["--offline"]) == 2
    assert "error: --offline needs --task" in capsys.readouterr().err
    assert main(["--offline", "--task", "peg_insertion", "--encoder-arg", "steps"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err


@pytest.mark.slow
def test_offline_benchmark_tiny(tmp_path, capsys):
    """End to end at a tiny size: 2 demonstrations, a 5-step encoder, 2 evaluation conditions; then from the
    caches (no re-rolling, no retraining) with the same numbers."""
    args = ["--offline", "--task", "peg_insertion", "--seed", "3", "--demos", "1", "--eval-conditions", "2",
            "--random-conditions", "0", "--encoder-arg", "steps=5", "--cache", str(tmp_path / "c"), "--json"]
    assert main(args + ["--out", str(tmp_path / "r.json")]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 1 and rows[0]["task"] == "peg_insertion" and rows[0]["seed"] == 3
    r = rows[0]
    assert r["rollouts"] == sum(r["counts"].values()) == 2 * len(r["by_policy"])
    assert set(r["counts"]) == set(OUTCOMES) and r["counts"]["success"] >= 2  # the privileged expert
    assert all(v is None or 0.0 <= v <= 1.0 for k, v in r.items() if k.startswith("auroc"))
    assert json.loads((tmp_path / "r.json").read_text()) == rows
    caches = sorted(p.name for p in (tmp_path / "c" / "peg_insertion").iterdir())
    assert any(n.startswith("rollouts_") for n in caches) and any(n.startswith("image_tavi_s3") for n in caches)
    assert main(args) == 0
    again = json.loads(capsys.readouterr().out)[0]
    assert again["rollout_s"] < r["rollout_s"] and again["auroc_all"] == r["auroc_all"]
    assert main(args + ["--out", str(tmp_path / "r.json")]) == 2  # an existing output needs --overwrite
    assert "exists" in capsys.readouterr().err


def test_a_peg_crushed_in_the_cup_looks_pale_not_like_a_success():
    """A peg crushed as the hand sets it into the cup stays in the cup: its last frame must not look like the red
    peg standing there (it did when a crushed peg was dark grey: the OT reward ranked it with the successes)."""
    from tavi.envs import TaviEnv
    from tavi.evaluation import ExpertPolicy, run_episode
    from tavi.tasks.peg_insertion import CUP_INNER_RADIUS, CUP_POS, SQUEEZE_DIRECTION
    from tavi.tasks.touch import ConstantResidualPolicy, PrivilegedExpertPolicy

    env = TaviEnv("peg_insertion", variation="physics")
    try:
        base = np.asarray(run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0,
                                      record=True).actions)
        cond = env.task.eval_conditions()[2]  # 63 g: the +0.06 rad squeeze holds it and crushes it at the cup
        ok = run_episode(env, PrivilegedExpertPolicy(env), seed=0, condition=cond, record=True)
        off = np.zeros(23)
        off[:16] = 0.06 * SQUEEZE_DIRECTION
        ep = run_episode(env, ConstantResidualPolicy(base, off), seed=0, condition=cond, record=True)
        x, y, _ = env.data.xpos[env.task.object_body_id(env.model)]
    finally:
        env.close()
    assert ok.success and ep.broken and not ep.success
    assert np.hypot(x - CUP_POS[0], y - CUP_POS[1]) < CUP_INNER_RADIUS  # it stayed in the cup

    def red(img):
        return int(((img[..., 0] > 150) & (img[..., 1] < 90)).sum())

    def pale(img):
        return int((img.min(axis=-1) > 170).sum())

    a, b = ok.observations[-1]["image"], ep.observations[-1]["image"]
    assert red(a) > 10 and red(b) == 0 and pale(b) > 0 and pale(a) == 0


def _fake_run(tmp_path, image_encoder):
    """A training run's files, as ``tavi run`` lays them out, with four saved episodes: two that end on the
    demonstration's last image (successes) and two that end on noise (failures)."""
    import dataclasses
    import shutil

    from tavi.data import record_demo, save_demo
    from tavi.envs import TaviEnv

    env = TaviEnv("sponge_flipping")
    demo, _ = record_demo(env, seed=0)
    env.close()
    run = tmp_path / "run"
    (run / "train" / "episodes").mkdir(parents=True)
    save_demo(demo, run / "demos" / "demo.h5")
    (run / "encoders").mkdir()
    shutil.copy(image_encoder, run / "encoders" / "image_tavi.pt")
    (run / "train" / "config.json").write_text(json.dumps({
        "task": "sponge_flipping", "demo": "../demos", "image_encoder": "../encoders/image_tavi.pt",
        "reward_features": "image", "episode_frames": 10, "expert_frames": 1, "reward_reg": 0.05}))
    rng = np.random.default_rng(0)
    for i, ok in enumerate((True, False, True, False)):
        image = demo.streams["image"]
        data = image.data.copy()
        if not ok:
            data[-12:] = rng.integers(0, 255, data[-12:].shape, dtype=np.uint8)
        ep = dataclasses.replace(demo, streams={**demo.streams, "image": dataclasses.replace(image, data=data)},
                                 metadata={**demo.metadata, "success": ok, "broken": False})
        save_demo(ep, run / "train" / "episodes" / f"{i:06d}.h5")
    return run


def test_rescore_ranks_a_runs_saved_episodes_under_other_encoders(tmp_path, image_encoder, capsys):
    run = _fake_run(tmp_path, image_encoder)
    assert main([str(run), "--rescore", "run", "untrained", "pixels", image_encoder, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["encoder"] for r in rows] == ["run", "untrained", "pixels", image_encoder]
    for r in rows:
        assert r["episodes"] == 4 and r["successes"] == 2 and r["broken"] == 0
        assert r["auroc_all"] == 1.0  # a success ends on the expert's last image, a failure on noise
    # what is missing or unknown is named, no traceback
    assert main([str(run), "--rescore", "nosuch"]) == 2
    assert "--rescore nosuch: not one of run, untrained, pixels" in capsys.readouterr().err
    for f in (run / "train" / "episodes").iterdir():
        f.unlink()
    assert main([str(run), "--rescore", "run"]) == 2
    assert "no saved training episodes" in capsys.readouterr().err
    assert main([str(tmp_path), "--rescore", "run"]) == 2
    assert "no config.json" in capsys.readouterr().err
