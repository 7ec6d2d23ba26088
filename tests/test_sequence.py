"""The long-horizon sequence scene and ``tavi sequence`` (paper §IV-G, issue 14 §4)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tavi._mujoco import mujoco
from tavi.cli import main
from tavi.envs import TaviEnv
from tavi.envs.sequence import DEFAULT_SEQUENCE, SequenceEnv
from tavi.evaluation.sequence import StageView, evaluate_sequence, run_sequence
from tavi.tasks import Condition
from tavi.tasks.touch import PrivilegedExpertPolicy


def _nominal(env: SequenceEnv) -> list[Condition]:
    return [Condition(s.config.nominal, s.task.nominal_physics) for s in env.stations]


def _warnings(data) -> int:
    return int(sum(data.warning[i].number for i in range(len(data.warning))))


@pytest.fixture(scope="module")
def env():
    e = SequenceEnv(render_image=False)
    yield e
    e.close()


def test_scene_rests_still_and_each_stage_is_in_its_task_frame(env):
    env.reset(seed=0, options={"conditions": _nominal(env)})
    bodies = [s.task.object_body_id(env.model) for s in env.stations]
    for s, b in zip(env.stations, bodies):  # each object at its placement moved by its station's offset
        p = env.composite.conditions[s.index].placement
        assert np.allclose(env.data.xpos[b][:2], [p.x + s.offset[0], p.y + s.offset[1]], atol=0.03)
    start = env.data.xpos[bodies].copy()
    for k, s in enumerate(env.stations):
        obs, info = env.begin_stage(k)
        # the observed palm pose is the task's home pose in the task's frame, reached after the transit
        assert np.abs(obs["arm_pose"][:3] - np.asarray(s.config.home_arm[:3])).max() < 0.003
        assert info["stage"] == k and info["step"] == 0 and not info["success"]
        for _ in range(20):  # hold the home pose: 2 s
            obs, _, _, _, info = env.step(env.target)
        assert np.allclose(env.target[16:19], s.config.home_arm[:3], atol=1e-6)  # actions in the task frame
    assert np.abs(env.data.xpos[bodies] - start).max() < 0.001, "an object moved at rest"
    assert _warnings(env.data) == 0


def test_privileged_experts_succeed_three_in_a_row_at_the_nominal_condition(env):
    policies = [PrivilegedExpertPolicy(StageView(env, k)) for k in range(len(env.stations))]
    res = run_sequence(env, policies, _nominal(env), seed=0)
    assert [r["task"] for r in res["stages"]] == list(DEFAULT_SEQUENCE)
    assert all(r["success"] and r["success_at_end"] and not r["broken"] for r in res["stages"]), res["stages"]
    assert res["all_in_a_row"]


def test_a_stage_fails_when_its_policy_does_nothing(env):
    """The stage's success is its task's own test: holding the home pose achieves none of the three."""

    class Hold:
        name = "hold"

        def reset(self, placement):
            pass

        def act(self, obs, step):
            return env.target

    res = run_sequence(env, [Hold()] * 3, _nominal(env), seed=0)
    assert [r["success"] for r in res["stages"]] == [False, False, False] and not res["all_in_a_row"]


def test_each_stage_sees_its_tasks_first_image():
    """With isolate_views the first image of every stage is the task's own first image at that placement (but
    for a few pixels where the settled hand differs); with every station visible, the neighbours show."""
    counts = {}
    for isolate in (True, False):
        env = SequenceEnv(isolate_views=isolate, variation="physics")
        env.reset(seed=0, options={"conditions": [s.task.eval_conditions()[0] for s in env.stations]})
        counts[isolate] = []
        for k, s in enumerate(env.stations):
            obs, _ = env.begin_stage(k)
            single = TaviEnv(s.task)
            single.reset(seed=0, options={"condition": env.composite.conditions[k]})
            s.task.place_objects(single.model, single.data, env.placement)  # no second jitter
            mujoco.mj_forward(single.model, single.data)
            diff = np.abs(obs["image"].astype(int) - single.camera_image().astype(int)).max(-1)
            counts[isolate].append(int((diff > 10).sum()))
            single.close()
        env.close()
    assert max(counts[True]) <= 10, counts  # of 84 x 84
    assert min(counts[False]) > 50, counts


def _cli(*args) -> int:
    return main(["sequence", "--no-progress", *args])


def test_refusals(tmp_path, capsys):
    assert _cli("--policies", "expert", "openloop") == 2
    assert "2 given for 3 tasks" in capsys.readouterr().err
    assert _cli("--policies", "expert", "expert", str(tmp_path / "missing")) == 2
    assert "missing: not openloop or expert and not a directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert _cli("--policies", "expert", "expert", str(tmp_path / "empty")) == 2
    assert "policy.pt: missing" in capsys.readouterr().err
    assert _cli("--policies", "expert", "expert", "--tasks", "sponge_flipping", "sponge_flipping") == 2
    assert "sponge_flipping appears 2 times" in capsys.readouterr().err
    assert _cli("--policies", "expert", "expert", "expert", "--conditions", "11") == 2
    assert "--conditions 11: expected 1 to 10" in capsys.readouterr().err
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert _cli("--policies", "expert", "expert", "expert", "--out", str(out)) == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "x"


def test_results_json(tmp_path, capsys):
    out = tmp_path / "seq"
    assert _cli("--policies", "expert", "expert", "expert", "--conditions", "2", "--variation", "physics",
                "--out", str(out), "--json") == 0
    summary = json.loads(capsys.readouterr().out)
    res = json.loads((out / "results.json").read_text())
    assert summary["all_in_a_row"] == res["all_in_a_row"] == 2
    assert res["tasks"] == list(DEFAULT_SEQUENCE) and res["policies"] == ["expert"] * 3
    assert res["variations"] == ["physics"] * 3 and res["conditions"] == 2 and res["stage_successes"] == [2, 2, 2]
    assert len(res["per_condition"]) == 2
    row = res["per_condition"][1]
    assert row["condition"] == 1 and row["all_in_a_row"] is True
    assert [s["task"] for s in row["stages"]] == list(DEFAULT_SEQUENCE)
    assert set(row["stages"][0]) >= {"placement", "physics", "success", "broken", "success_at_end"}
    assert "All 3 in a row: 2/2" in (out / "report.md").read_text()
    assert sorted(p.name for p in out.iterdir()) == ["report.md", "results.json"]


@pytest.mark.slow
def test_a_trained_run_plays_its_stage_and_a_wrong_task_is_refused(image_encoder, tmp_path):
    from tavi.learner.config import TrainConfig
    from tavi.learner.trainer import train_tavi

    cfg = TrainConfig(task="plier_picking", image_encoder=image_encoder, video_every=0)
    train_tavi(cfg, tmp_path / "out" / "train", progress=False, max_episodes=1)
    with pytest.raises(ValueError, match="trained on 'plier_picking', but stage 1 is 'sponge_flipping'"):
        evaluate_sequence([str(tmp_path / "out"), "expert", "expert"], conditions=1)
    # a `tavi run` output directory (its train/ holds policy.pt) in the pliers' stage
    res = evaluate_sequence(["expert", str(tmp_path / "out"), "expert"], conditions=1)
    assert res["policies"][1] == str(tmp_path / "out")
    assert res["per_condition"][0]["stages"][1]["policy"] == "tavi:train"


def test_every_task_composes_into_one_scene():
    """The composition is generic: all six tasks (the bowls' adhesion actuator included) on one table."""
    from tavi.tasks import TASK_NAMES

    offsets = [(x, y) for y in (-0.25, 0.25) for x in (-0.2, 0.0, 0.2)][: len(TASK_NAMES)]
    env = SequenceEnv(TASK_NAMES, offsets=offsets, render_image=False)
    try:
        env.reset(seed=0)
        for k, s in enumerate(env.stations):
            obs, info = env.begin_stage(k)
            assert np.abs(obs["arm_pose"][:2] - np.asarray(s.config.home_arm[:2])).max() < 0.003
            assert not info["success"]
    finally:
        env.close()
    with pytest.raises(ValueError, match="station offsets of 2 tasks"):
        SequenceEnv(["sponge_flipping", "mint_opening"])
