"""Hidden physics that only touch reveals (issue 13 §1): sampled per seed, invisible to the camera, fixed
evaluation conditions, a privileged expert that succeeds, and failures (dropped, broken) that count as failures."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tavi.envs import TaviEnv
from tavi.evaluation import ExpertPolicy, OpenLoopPolicy, evaluate, run_episode
from tavi.tasks import TASK_NAMES, VARIATIONS, Condition, Physics, make_task
from tavi.tasks.touch import ConstantResidualPolicy, PrivilegedExpertPolicy

#: Tasks with hidden physics (a physics range in their config).
PHYSICS_TASKS = [t for t in TASK_NAMES if make_task(t).config.physics_range is not None]


def _demo_actions(env: TaviEnv) -> np.ndarray:
    ep = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
    assert ep.success
    return np.asarray(ep.actions)


def test_peg_insertion_has_hidden_physics():
    assert "peg_insertion" in PHYSICS_TASKS


@pytest.mark.parametrize("variation", VARIATIONS)
@pytest.mark.parametrize("task", PHYSICS_TASKS)
def test_hidden_physics_sampled_reproducibly_per_seed(task, variation):
    env = TaviEnv(task, render_image=False, variation=variation)
    r = env.config.physics_range
    seen = []
    for seed in range(6):
        env.reset(seed=seed)
        a = env.condition
        env.reset(seed=seed)
        assert env.condition == a, "the same seed gave another condition"
        f = a.physics
        assert r.mass[0] <= f.mass <= r.mass[1] and r.friction[0] <= f.friction <= r.friction[1]
        assert f.break_force == pytest.approx(r.break_factor * f.grip)
        # The model really carries the sampled values.
        bid = env.task.object_body_id(env.model)
        assert env.model.body_mass[bid] == pytest.approx(f.mass)
        assert np.all(env.model.geom_friction[env.model.geom_bodyid == bid, 0] == pytest.approx(f.friction))
        seen.append((f.mass, f.friction))
    assert len(set(seen)) == len(seen), "different seeds gave the same physics"
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    assert env.task.sample_condition(rng_a) == env.task.sample_condition(rng_b)


@pytest.mark.parametrize("task", PHYSICS_TASKS)
def test_physics_reset_to_the_compiled_values(task):
    env = TaviEnv(task, render_image=False)
    bid = env.task.object_body_id(env.model)
    env.reset(seed=0)
    env.reset(seed=0, options={"placement": env.config.nominal})
    assert env.condition.physics == env.task.nominal_physics
    assert env.model.body_mass[bid] == pytest.approx(env.task.nominal_physics.mass)


@pytest.mark.parametrize("task", PHYSICS_TASKS)
def test_hidden_physics_invisible_in_the_first_frame(task):
    """Pixel-identical first images (and identical proprioception and touch) at the same placement and seed,
    whatever the hidden physics."""
    env = TaviEnv(task)
    try:
        conds = env.task.eval_conditions()
        for c in (conds[0], conds[-1]):
            a = env.reset(seed=4, options={"condition": c})[0]
            b = env.reset(seed=4, options={"condition": Condition(c.placement, env.task.nominal_physics)})[0]
            for k in ("image", "hand_joints", "arm_pose", "tactile"):
                np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    finally:
        env.close()


@pytest.mark.parametrize("task", PHYSICS_TASKS)
def test_observation_and_info_do_not_expose_the_hidden_values(task):
    env = TaviEnv(task, render_image=False)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"image", "tactile", "hand_joints", "arm_pose"}
    assert set(info) == {"success", "broken", "placement", "requested_placement", "step", "time"}
    assert not any(isinstance(v, (Condition, Physics)) for v in info.values())
    obs, _, _, _, info = env.step(np.concatenate([env.config.home_joints, env.config.home_arm]))
    assert set(info) == {"success", "broken", "placement", "requested_placement", "step", "time"}


@pytest.mark.parametrize("variation", VARIATIONS)
@pytest.mark.parametrize("task", PHYSICS_TASKS)
def test_eval_conditions_are_fixed(task, variation):
    a = make_task(task, variation=variation).eval_conditions()
    b = make_task(task, variation=variation).eval_conditions()
    assert a == b and len(a) == 10
    masses = [c.physics.mass for c in a]
    assert len(set(masses)) == 10, "evaluation conditions repeat a mass"
    cfg = make_task(task).config
    placements = [c.placement for c in a]
    if variation == "full":
        assert placements == list(cfg.eval_placements)
    else:
        off = np.array([p.as_array() - cfg.nominal.as_array() for p in placements])
        j = cfg.jitter_placements
        assert np.all(np.abs(off[:, 0]) <= max(abs(j.dx[0]), abs(j.dx[1]))), off
        assert np.all(np.abs(off[:, 1]) <= max(abs(j.dy[0]), abs(j.dy[1]))), off


def test_bad_variation_and_condition_raise():
    with pytest.raises(ValueError, match="variation"):
        make_task("peg_insertion", variation="chaos")
    with pytest.raises(ValueError, match="variation"):
        TaviEnv("peg_insertion", variation="chaos")
    env = TaviEnv("peg_insertion", render_image=False)
    with pytest.raises(ValueError, match="condition"):
        env.reset(seed=0, options={"condition": (0.06, -0.08)})
    with pytest.raises(ValueError, match="positive"):
        Physics(-0.1, 0.8)


def test_privileged_expert_succeeds_at_nominal_and_at_the_extremes():
    env = TaviEnv("peg_insertion", render_image=False, variation="physics")
    conds = sorted(env.task.eval_conditions(), key=lambda c: c.physics.mass)
    nominal = Condition(env.config.nominal, env.task.nominal_physics)
    for c in (nominal, conds[0], conds[-1]):
        ep = run_episode(env, PrivilegedExpertPolicy(env), seed=1, condition=c)
        assert ep.success and not ep.broken, c


def test_a_dropped_peg_is_a_failure():
    """The demonstration's light grip cannot hold the heaviest evaluation peg: it is dropped (left on the table,
    away from the cup, where the final frames show it), not broken."""
    from tavi.tasks.peg_insertion import CUP_INNER_RADIUS, CUP_POS

    env = TaviEnv("peg_insertion", render_image=False, variation="physics")
    heavy = max(env.task.eval_conditions(), key=lambda c: c.physics.mass)
    ep = run_episode(env, OpenLoopPolicy(_demo_actions(env)), seed=0, condition=heavy)
    assert not ep.success and not ep.broken
    bid = env.task.object_body_id(env.model)
    x, y, z = env.data.xpos[bid]
    assert np.hypot(x - CUP_POS[0], y - CUP_POS[1]) > 2 * CUP_INNER_RADIUS and z < 0.05, (x, y, z)


def test_a_broken_peg_is_a_failure_and_looks_broken():
    env = TaviEnv("peg_insertion", variation="physics")
    try:
        light = min(env.task.eval_conditions(), key=lambda c: c.physics.mass)
        base = _demo_actions(env)
        ok = run_episode(env, OpenLoopPolicy(base), seed=0, condition=light, record=True)
        assert ok.success and not ok.broken
        off = np.zeros(23)
        off[:16] = 0.1 * env.task.grip_direction  # far harder than this peg can take
        ep = run_episode(env, ConstantResidualPolicy(base, off), seed=0, condition=light, record=True)
        assert ep.broken and not ep.success
        bid = env.task.object_body_id(env.model)
        from tavi.tasks.peg_insertion import BROKEN_RGBA

        assert np.allclose(env.model.geom_rgba[env.model.geom_bodyid == bid], BROKEN_RGBA)
        # It was crushed (thinner) and fell out of the pinch: it lies on the table, not in the retracted hand.
        assert env.data.xpos[bid][2] < 0.05
        geoms = env.model.geom_bodyid == bid
        assert np.all(env.model.geom_size[geoms, 0] < 0.01)
        # The last frame shows it: the broken peg is pale where the intact one is red.
        red = lambda img: int(((img[..., 0] > 150) & (img[..., 1] < 90)).sum())  # noqa: E731
        assert red(ok.observations[-1]["image"]) > 20 and red(ep.observations[-1]["image"]) == 0
        # The next reset restores the peg.
        env.reset(seed=0, options={"condition": light})
        assert not env.broken and np.allclose(env.model.geom_rgba[env.model.geom_bodyid == bid][0, :3],
                                              (0.85, 0.2, 0.15))
        assert env.model.geom_size[env.model.geom_bodyid == bid][0, 0] == pytest.approx(0.015)
    finally:
        env.close()


def test_tactile_law_reads_only_the_pads_and_holds_light_and_heavy_pegs():
    """The pads at the closing pinch tell a heavy peg from a light one: the task's law (its map calibrated on training
    conditions, never the evaluation ones) pinches the heaviest evaluation peg harder than the lightest, holds the
    heavy one the demonstration drops, does not crush the light one, and holds its pinch only over the hold; it
    reads nothing but ``obs["tactile"]``."""
    from tavi.tasks.peg_insertion import LAW_WINDOW

    env = TaviEnv("peg_insertion", render_image=False, variation="physics")
    base = _demo_actions(env)
    law = env.task.tactile_law(env, base)
    conds = sorted(env.task.eval_conditions(), key=lambda c: c.physics.mass)
    pinches = []
    for c in (conds[0], conds[-1]):
        ep = run_episode(env, law, seed=0, condition=c)
        assert ep.success and not ep.broken, c
        pinches.append(law.d)
    assert pinches[1] > pinches[0] + 0.05
    ep = run_episode(env, OpenLoopPolicy(base), seed=0, condition=conds[-1])
    assert not ep.success
    # Only the tactile reading moves the law, and only within its window.
    obs, _ = env.reset(seed=0, options={"condition": conds[-1]})
    blank = {k: np.zeros_like(v) for k, v in obs.items() if k != "tactile"}
    tac = np.zeros((15, 4, 4, 3), dtype=np.float32)
    runs = []
    for o in (obs, blank):
        law.reset(None)
        runs.append(np.array([law.act({**o, "tactile": tac}, t) for t in range(env.config.episode_length)]))
    np.testing.assert_array_equal(runs[0], runs[1])
    moved = np.flatnonzero(np.abs(runs[0] - base[: len(runs[0])]).max(axis=1) > 0)
    assert moved.min() == LAW_WINDOW[0] and moved.max() == LAW_WINDOW[1] - 1


def test_random_evaluation_samples_physics():
    env = TaviEnv("peg_insertion", render_image=False)
    pol = OpenLoopPolicy(np.tile(np.concatenate([env.config.home_joints, env.config.home_arm]), (3, 1)))
    r, _ = evaluate(env, pol, placements="random", seed=5, episodes=3)
    masses = [row["physics"]["mass"] for row in r.per_episode]
    assert len(set(masses)) == 3
    r2, _ = evaluate(env, pol, placements="random", seed=5, episodes=3)
    assert r2.per_episode == r.per_episode


def test_variation_regimes_differ_in_placement_only():
    full, phys = make_task("peg_insertion"), make_task("peg_insertion", variation="physics")
    assert full.variation == "full" and phys.variation == "physics"
    rng = np.random.default_rng(0)
    far = [full.sample_placement(rng) for _ in range(50)]
    near = [phys.sample_placement(rng) for _ in range(50)]
    spread = lambda ps: max(np.hypot(p.x - full.config.nominal.x, p.y - full.config.nominal.y) for p in ps)  # noqa: E731
    assert spread(near) <= 0.006 < spread(far)
    assert dataclasses.replace(full.config) == phys.config


@pytest.mark.parametrize("task", PHYSICS_TASKS)
def test_no_proprioceptive_leak_before_the_first_touch(task):
    """Same seed, placement and actions, lightest vs heaviest evaluation object: hand joints and arm pose are
    identical at every step until a pad first feels the object."""
    env = TaviEnv(task, render_image=False, variation="physics")
    base = _demo_actions(env)
    conds = sorted(env.task.eval_conditions(), key=lambda c: c.physics.mass)
    runs = []
    for c in (conds[0], conds[-1]):
        obs, _ = env.reset(seed=2, options={"condition": Condition(env.config.nominal, c.physics)})
        steps = []
        for t in range(40):
            obs, *_ = env.step(base[t])
            steps.append(obs)
        runs.append(steps)
    touched = [t for t in range(40) if np.abs(runs[0][t]["tactile"]).sum() + np.abs(runs[1][t]["tactile"]).sum() > 0]
    assert touched, "no pad touched the object in 40 steps"
    for t in range(touched[0]):
        for k in ("hand_joints", "arm_pose"):
            np.testing.assert_array_equal(runs[0][t][k], runs[1][t][k], err_msg=f"{k} at step {t}")


def test_physics_regime_of_a_task_without_hidden_physics_uses_small_jitter():
    for name in TASK_NAMES:
        t = make_task(name, variation="physics")
        n = t.config.nominal
        assert all(np.hypot(c.placement.x - n.x, c.placement.y - n.y) <= 0.0045 for c in t.eval_conditions())
