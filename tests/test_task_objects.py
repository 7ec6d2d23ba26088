"""New objects (paper §IV-F, issue 14 §3): peg insertion's and bowl unstacking's object variants, ``--object``, and the
rule that a run on a new object learns from the ORIGINAL object's demonstration."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tavi.cli import main
from tavi.envs import TaviEnv
from tavi.evaluation import ExpertPolicy, run_episode
from tavi.experiments.specs import grid
from tavi.learner.config import TrainConfig
from tavi.tasks import ORIGINAL_OBJECT, TASK_NAMES, Condition, make_task, object_names
from tavi.tasks.touch import PrivilegedExpertPolicy

NEW_OBJECTS = {"peg_insertion": ("square", "thick", "heavy"), "bowl_unstacking": ("wide", "deep", "glazed")}
ALL = [(t, o) for t, objs in NEW_OBJECTS.items() for o in (ORIGINAL_OBJECT,) + objs]
NEW = [(t, o) for t, objs in NEW_OBJECTS.items() for o in objs]


def _body(env, name):
    from tavi._mujoco import mujoco

    return mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, name)


def test_each_task_lists_its_objects_original_first():
    for t in TASK_NAMES:
        names = object_names(t)
        assert names[0] == ORIGINAL_OBJECT
        assert names[1:] == NEW_OBJECTS.get(t, ())


@pytest.mark.parametrize("task, obj", NEW)
def test_a_new_object_differs_in_shape_colour_and_inertia(task, obj):
    """Its model differs from the original's in geometry or hidden-physics range, colour, and inertia (per kg by
    more than 5 %, or through its mass range)."""
    a, b = make_task(task), make_task(task, object=obj)
    ea, eb = TaviEnv(a, render_image=False), TaviEnv(b, render_image=False)
    try:
        ia, ib = a.object_body_id(ea.model), b.object_body_id(eb.model)
        ga, gb = np.flatnonzero(ea.model.geom_bodyid == ia), np.flatnonzero(eb.model.geom_bodyid == ib)
        assert not np.allclose(ea.model.geom_rgba[ga[0]], eb.model.geom_rgba[gb[0]])  # colour
        shape = len(ga) != len(gb) or not np.allclose(ea.model.geom_size[ga], eb.model.geom_size[gb]) \
            or not np.array_equal(ea.model.geom_type[ga], eb.model.geom_type[gb])
        heavier = b.config.physics_range.mass != a.config.physics_range.mass
        assert shape or heavier
        inertia = not np.allclose(ea.model.body_inertia[ia] / ea.model.body_mass[ia],  # per kg, by > 5 %
                                  eb.model.body_inertia[ib] / eb.model.body_mass[ib], rtol=0.05)
        assert inertia or heavier
    finally:
        ea.close()
        eb.close()


@pytest.mark.parametrize("task, obj", ALL)
def test_every_object_rests_still_for_ten_seconds(task, obj):
    env = TaviEnv(make_task(task, object=obj), render_image=False)
    try:
        env.reset(seed=0, options={"placement": env.config.nominal})
        bodies = [b for b in ("peg", "bowl", "lower_bowl") if _body(env, b) >= 0]
        p0 = {b: env.data.xpos[_body(env, b)].copy() for b in bodies}
        hold = env.target
        for _ in range(100):  # 100 control periods of 0.1 s
            env.step(hold)
        for b in bodies:
            assert np.linalg.norm(env.data.xpos[_body(env, b)] - p0[b]) < 1e-3, b
        assert not any(env.data.warning[i].number for i in range(len(env.data.warning)))
        assert not env.task.success(env.model, env.data)
    finally:
        env.close()


@pytest.mark.parametrize("task, obj", NEW)
def test_the_privileged_expert_succeeds_on_each_new_object_at_nominal_physics(task, obj):
    env = TaviEnv(make_task(task, object=obj), render_image=False)
    try:
        cond = Condition(env.config.nominal, env.task.nominal_physics)
        ep = run_episode(env, PrivilegedExpertPolicy(env), seed=0, condition=cond)
        assert ep.success and not env.broken
    finally:
        env.close()


def test_the_original_objects_expert_plan_does_not_depend_on_the_variants():
    """The variants' expert adjustments are zero on the original: its plan is the task's plan."""
    for t in NEW_OBJECTS:
        a, b = make_task(t), make_task(t, object=ORIGINAL_OBJECT)
        pa, pb = a.expert(a.config.nominal), b.expert(b.config.nominal)
        assert np.array_equal(pa.actions, pb.actions) and np.array_equal(pa.times, pb.times)
        assert a.objects_xml() == b.objects_xml()
        assert make_task(t, object=NEW_OBJECTS[t][0]).fingerprint() != a.fingerprint()


def test_the_original_demo_replayed_on_a_heavier_object_fails_where_it_succeeds_on_the_original():
    """The original object's demonstration carries a light squeeze: on the heavy peg (80-300 g) at the nominal
    placement it drops the peg, while on the original peg it succeeds."""
    orig = TaviEnv(make_task("peg_insertion"), render_image=False)
    try:
        demo = run_episode(orig, ExpertPolicy(orig.task), placement=orig.config.nominal, seed=0, record=True)
    finally:
        orig.close()
    assert demo.success
    from tavi.evaluation import OpenLoopPolicy

    env = TaviEnv(make_task("peg_insertion", object="heavy"), render_image=False)
    try:
        cond = Condition(env.config.nominal, env.task.config.physics_range.eval_grid()[5])
        assert not run_episode(env, OpenLoopPolicy(np.asarray(demo.actions)), seed=0, condition=cond).success
    finally:
        env.close()


# ------------------------------------------------------------------------------------------------ refusals
def test_unknown_objects_are_refused_in_one_line_listing_the_tasks_objects():
    with pytest.raises(ValueError, match="unknown object 'cube' for task peg_insertion; its objects: original, "
                                         "square, thick, heavy"):
        make_task("peg_insertion", object="cube")
    with pytest.raises(ValueError, match="sponge_flipping has no object variants"):
        make_task("sponge_flipping", object="square")
    with pytest.raises(ValueError, match="unknown object"):
        TrainConfig(task="bowl_unstacking", object="square")
    make_task("sponge_flipping", object=ORIGINAL_OBJECT)  # the default name is fine everywhere


@pytest.mark.parametrize("argv", [
    ["eval", "--task", "peg_insertion", "--policy", "expert", "--object", "cube"],
    ["eval", "--task", "sponge_flipping", "--policy", "openloop", "--object", "square"],
    ["demo", "--task", "bowl_unstacking", "--object", "square", "--out", "d"],
    ["run", "--task", "peg_insertion", "--object", "cube", "--quick", "--out", "r"],
    ["bench", "sim", "--task", "plier_picking", "--object", "wide"],
    ["train", "--out", "r", "--resume", "--object", "square"],
])
def test_the_cli_refuses_bad_objects_before_any_work(argv, capsys, tmp_path):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and len(err.splitlines()) == 1 and "object" in err
    assert not (tmp_path / "d").exists() and not (tmp_path / "r").exists()


# ------------------------------------------------------------------------------------------------ the demo rule
def test_a_training_run_on_a_new_object_records_its_demo_on_the_original(tmp_path):
    """Without --demo the trainer records the expert demonstration on the ORIGINAL object, and trains on the new one;
    the policy file and config record the object."""
    from tavi.learner.trainer import TaviTrainer

    cfg = TrainConfig(task="peg_insertion", object="heavy", steps=95, learner="drqv2",
                      policy_inputs=("tactile", "proprio", "base"), reward_features="tactile", image_size=32,
                      video_every=0, save_episodes=False)
    trainer = TaviTrainer(cfg, tmp_path)
    try:
        assert trainer.recorded_demo.metadata["object"] == ORIGINAL_OBJECT
        assert trainer.recorded_demo.metadata["success"]
        assert trainer.task.object_name == "heavy" and trainer.env.task.object_name == "heavy"
        assert trainer.policy_state()["object"] == "heavy"
        assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))).object == "heavy"
    finally:
        trainer.env.close()


def test_tavi_demo_records_on_the_named_object(tmp_path, capsys):
    from tavi.data.demo import load_demo

    assert main(["demo", "--task", "bowl_unstacking", "--object", "deep", "--out", str(tmp_path / "d"),
                 "--no-video", "--no-progress", "--image-size", "32", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["object"] == "deep" and summary["success"]
    assert load_demo(tmp_path / "d" / "demo.h5").metadata["object"] == "deep"


# ------------------------------------------------------------------------------------------------ the grid
def test_the_objects_grid_runs_every_object_of_each_task_with_the_default_learner():
    specs, notes = grid("objects", seeds=2)
    assert not notes
    want = {(t, o, s) for t, o in ALL for s in (0, 1)}
    assert {(s.task, s.variant, s.seed) for s in specs} == want and len(specs) == len(want)
    for s in specs:
        assert s.method == "tavi" and s.options == (("object", s.variant),)
    only, _ = grid("objects", tasks=("sponge_flipping",), seeds=1)
    assert [(s.task, s.variant) for s in only] == [("sponge_flipping", ORIGINAL_OBJECT)]


def test_the_grid_runner_hands_the_object_to_the_run(tmp_path, monkeypatch):
    import importlib

    from tavi import pipeline

    grid_mod = importlib.import_module("tavi.experiments.grid")

    seen = {}

    def fake_run_main(config):
        seen["config"] = config
        return {}

    monkeypatch.setattr(pipeline, "run_main", fake_run_main)
    spec = next(s for s in grid("objects", tasks=("bowl_unstacking",), seeds=1)[0] if s.variant == "glazed")
    grid_mod.run_spec(spec, tmp_path, quick=True)
    assert seen["config"].train.object == "glazed" and seen["config"].train.task == "bowl_unstacking"
    assert seen["config"].train.learner == TrainConfig().learner


@pytest.mark.slow
def test_tavi_run_on_a_new_object_learns_from_the_original_objects_demo(tmp_path, capsys):
    """``tavi run --object square --quick``: the recorded demonstrations are the original peg's, training and
    evaluation run on the square peg, and results.json and the run's config record the object."""
    from tavi.data.demo import load_demo

    out = tmp_path / "run"
    assert main(["run", "--task", "peg_insertion", "--object", "square", "--quick", "--out", str(out),
                 "--no-progress"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["object"] == "square" and res["train_config"]["object"] == "square"
    assert json.loads((out / "train" / "config.json").read_text())["object"] == "square"
    for f in (out / "demos").glob("*.h5"):
        assert load_demo(f).metadata["object"] == ORIGINAL_OBJECT


def test_the_gymnasium_ids_take_an_object():
    import gymnasium as gym

    from tavi.tasks import env_id

    env = gym.make(env_id("peg_insertion"), object="thick", render_image=False)
    try:
        assert env.unwrapped.task.object_name == "thick"
    finally:
        env.close()
    with pytest.raises(ValueError, match="its objects"):
        gym.make(env_id("peg_insertion"), object="cube")
