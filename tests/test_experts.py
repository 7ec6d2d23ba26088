"""The scripted experts solve both tasks; open-loop replay of their demonstration does not generalise."""

from __future__ import annotations

import numpy as np
import pytest

from tavi.envs import TaviEnv
from tavi.evaluation import ExpertPolicy, OpenLoopPolicy, evaluate, run_episode
from tavi.tasks import TASK_NAMES, Placement, make_task
from tavi.tasks.touch import PrivilegedExpertPolicy

TASKS = list(TASK_NAMES)  # every registered task


@pytest.fixture(scope="module", params=TASKS)
def env(request):
    e = TaviEnv(request.param, render_image=False)
    yield e
    e.close()


def _demo(env: TaviEnv, seed: int = 0):
    """The expert demonstration at the nominal placement, with its executed actions."""
    ep = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=seed, record=True)
    assert ep.success, "the demonstration itself failed"
    return ep


def test_expert_succeeds_at_nominal_placement_over_seeds(env):
    policy = ExpertPolicy(env.task)
    results = [run_episode(env, policy, placement=env.config.nominal, seed=s).success for s in range(20)]
    assert sum(results) >= 19, f"{env.config.name}: expert succeeded {sum(results)}/20, failed seeds " + str(
        [s for s, ok in enumerate(results) if not ok]
    )


def test_recorded_demo_has_the_episode_layout(env):
    ep = _demo(env)
    n = env.config.episode_length
    assert ep.steps == n and len(ep.actions) == n and len(ep.observations) == n + 1
    actions = np.asarray(ep.actions)
    assert actions.shape == (n, 23) and np.all(np.isfinite(actions))
    np.testing.assert_allclose(np.linalg.norm(actions[:, 19:], axis=1), 1.0, atol=1e-9)
    assert ep.placement == env.config.nominal


def test_expert_touches_the_object_with_its_pads(env):
    """A grasp shows up on the tactile pads: some pad carries > 0.5 N of normal force at some point."""
    ep = _demo(env)
    normal = np.array([o["tactile"][..., 2].sum(axis=(1, 2)) for o in ep.observations])  # (T, 15)
    assert normal.max() > 0.5, "no pad ever registered the grasp"
    assert np.abs(ep.observations[0]["tactile"]).sum() == 0, "pads read a force before anything was touched"


@pytest.mark.slow
@pytest.mark.parametrize("variation", ["full", "physics"])
def test_open_loop_replay_fails_where_the_privileged_expert_succeeds(env, variation):
    """The bars of issue 13 §1 on the regime's evaluation conditions: the privileged expert (it knows the
    placement and the hidden physics) ≥ 9/10 where the task has hidden physics (≥ 8/10 otherwise), open-loop
    replay of the demonstration ≤ 3/10."""
    if variation == "physics" and env.config.physics_range is None:
        pytest.skip("no hidden physics in this task: the physics regime is the nominal task")
    env = TaviEnv(make_task(env.config.name, variation=variation), render_image=False)
    demo = _demo(env)
    replay = OpenLoopPolicy(np.asarray(demo.actions))
    expert_res, _ = evaluate(env, PrivilegedExpertPolicy(env), placements="eval", seed=0)
    replay_res, _ = evaluate(env, replay, placements="eval", seed=0)
    assert expert_res.episodes == replay_res.episodes == 10
    assert expert_res.successes >= (9 if env.config.physics_range is not None else 8), expert_res.per_episode
    assert replay_res.successes <= 3, replay_res.per_episode
    # evaluate() ran at exactly the regime's evaluation conditions, in order.
    assert [tuple(r["placement"]) for r in replay_res.per_episode] == [
        (c.placement.x, c.placement.y, c.placement.yaw) for c in env.task.eval_conditions()
    ]


def test_open_loop_replay_reproduces_the_demo_at_nominal(env):
    """Sanity of the replay itself: same placement and seed as the demo, so it must succeed."""
    demo = _demo(env, seed=0)
    ep = run_episode(env, OpenLoopPolicy(np.asarray(demo.actions)), placement=env.config.nominal, seed=0, record=True)
    assert ep.success
    # the env re-normalises each commanded wrist quaternion: for an already unit one that may move its last bit
    # (numpy 2.4 does at one step of the eraser's demo), nothing more
    np.testing.assert_allclose(np.asarray(ep.actions), np.asarray(demo.actions), rtol=0, atol=1e-12)


@pytest.mark.parametrize("task", TASKS)
def test_eval_placements_are_deterministic_and_distinct(task):
    a = make_task(task).config.eval_placements
    b = make_task(task).config.eval_placements
    assert len(a) == 10 and all(isinstance(p, Placement) for p in a)
    assert [p.as_array().tolist() for p in a] == [p.as_array().tolist() for p in b]
    xy = np.array([[p.x, p.y] for p in a])
    dist = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(10)
    assert dist.min() > 0.005, "two evaluation placements are (nearly) the same"
    nominal = make_task(task).config.nominal
    assert all(p != nominal for p in a)


@pytest.mark.parametrize("task", TASKS)
def test_eval_placements_lie_in_the_training_distribution(task):
    cfg = make_task(task).config
    r = cfg.train_placements
    for p in cfg.eval_placements:
        dx, dy, dyaw = p.as_array() - cfg.nominal.as_array()
        assert r.dx[0] <= dx <= r.dx[1] and r.dy[0] <= dy <= r.dy[1], p
        assert np.hypot(dx, dy) >= r.min_offset, p
        assert r.dyaw[0] - 1e-12 <= dyaw <= r.dyaw[1] + 1e-12, p


def test_random_evaluation_is_seeded():
    env = TaviEnv("peg_insertion", render_image=False)
    policy = OpenLoopPolicy(np.tile(np.concatenate([env.config.home_joints, env.config.home_arm]), (3, 1)))
    r1, _ = evaluate(env, policy, placements="random", seed=5, episodes=2)
    r2, _ = evaluate(env, policy, placements="random", seed=5, episodes=2)
    r3, _ = evaluate(env, policy, placements="random", seed=6, episodes=2)
    assert r1.per_episode == r2.per_episode
    assert r1.per_episode != r3.per_episode
    with pytest.raises(ValueError, match="placements"):
        evaluate(env, policy, placements="everywhere")
