"""Bowl unstacking: the stack rests still and clings, success is read from the bowls' state, the evaluation
conditions are fixed, and the hidden physics decide whether the demonstration's grip holds."""

from __future__ import annotations

import numpy as np
import pytest

from tavi._mujoco import mujoco
from tavi.envs import TaviEnv
from tavi.evaluation import ExpertPolicy, OpenLoopPolicy, run_episode
from tavi.tasks import Condition, Placement, make_task
from tavi.tasks import bowl_unstacking as bu
from tavi.tasks.touch import PrivilegedExpertPolicy

@pytest.fixture(scope="module")
def env():
    e = TaviEnv("bowl_unstacking", render_image=False)
    yield e
    e.close()

def _body(env, name):
    return mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, name)

def _set_top(env, pos, quat=(1.0, 0.0, 0.0, 0.0)):
    a = int(env.model.jnt_qposadr[mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, "bowl")])
    env.data.qpos[a : a + 3] = pos
    env.data.qpos[a + 3 : a + 7] = quat
    mujoco.mj_forward(env.model, env.data)

def test_the_cling_is_a_task_actuator_the_policy_does_not_drive(env):
    """The adhesion is the scene's 17th actuator (Task.actuators_xml); the action space stays the hand's and arm's."""
    assert env.model.nu == 17 and env.action_space.shape == (23,)
    env.reset(seed=0, options={"placement": env.config.nominal})
    assert env.data.ctrl[16] == 1.0
    env.step(env.target)
    assert env.data.ctrl[16] == 1.0


def test_stack_rests_still_for_ten_seconds(env):
    env.reset(seed=0, options={"placement": env.config.nominal})
    top, low = _body(env, "bowl"), _body(env, "lower_bowl")
    p0 = env.data.xpos[top].copy(), env.data.xpos[low].copy()
    hold = env.target
    for _ in range(100):  # 100 control periods of 0.1 s
        env.step(hold)
    assert np.linalg.norm(env.data.xpos[top] - p0[0]) < 1e-3
    assert np.linalg.norm(env.data.xpos[low] - p0[1]) < 1e-3
    assert not any(env.data.warning[i].number for i in range(len(env.data.warning)))
    assert not env.task.success(env.model, env.data)

@pytest.mark.parametrize("extra, lifts", [(-0.3, False), (+0.3, True)])
def test_the_top_bowl_clings_to_the_stack(env, extra, lifts):
    """An upward pull of its weight plus the cling ± 0.3 N: below, the bowl stays; above, it comes off."""
    env.reset(seed=0, options={"placement": env.config.nominal})
    top, low = _body(env, "bowl"), _body(env, "lower_bowl")
    z0 = env.data.xpos[top][2]
    env.data.xfrc_applied[top, 2] = env.model.body_mass[top] * 9.81 + bu.CLING + extra
    hold = env.target
    for _ in range(5):
        env.step(hold)
    env.data.xfrc_applied[top] = 0.0
    assert (env.data.xpos[top][2] - z0 > 0.01) == lifts
    assert abs(env.data.xpos[low][2]) < 1e-3  # the lower bowl stays on the table either way

def test_success_is_read_from_the_bowls_state(env):
    env.reset(seed=0, options={"placement": env.config.nominal})
    p = env.data.xpos[_body(env, "lower_bowl")].copy()
    assert not env.task.success(env.model, env.data)  # still stacked
    _set_top(env, (p[0], p[1] + 0.12, 0.0))
    assert env.task.success(env.model, env.data)  # upright on the table beside the stack
    _set_top(env, (p[0], p[1] + 0.06, 0.0))
    assert not env.task.success(env.model, env.data)  # too close: overlapping the stack
    _set_top(env, (p[0], p[1] + 0.12, 0.04))
    assert not env.task.success(env.model, env.data)  # in the air
    tipped = (np.cos(0.4), np.sin(0.4), 0.0, 0.0)  # 0.8 rad about x
    _set_top(env, (p[0], p[1] + 0.12, 0.0), tipped)
    assert not env.task.success(env.model, env.data)

def test_evaluation_conditions_are_fixed():
    for variation in ("full", "physics"):
        a, b = make_task("bowl_unstacking", variation=variation), make_task("bowl_unstacking", variation=variation)
        assert a.eval_conditions() == b.eval_conditions()
    c = make_task("bowl_unstacking").eval_conditions()
    assert len(c) == 10
    np.testing.assert_allclose([x.physics.mass for x in c][:3], [0.0650, 0.0764, 0.0897], atol=5e-4)
    np.testing.assert_allclose([x.physics.friction for x in c][:3], [0.74, 0.90, 0.62], atol=1e-9)
    assert c[0].placement == Placement(bu.NOMINAL.x + 0.025 * np.cos(0.3), bu.NOMINAL.y + 0.025 * np.sin(0.3), 0.0)
    # The break force counts the cling: 1.9 × (m g + cling) / μ.
    x = c[0].physics
    assert x.break_force == pytest.approx(1.9 * (x.mass * 9.81 + bu.CLING) / x.friction)

@pytest.mark.slow
def test_demo_grip_drops_a_heavy_slippery_bowl_that_the_privileged_expert_lifts():
    env = TaviEnv(make_task("bowl_unstacking", variation="physics"), render_image=False)
    try:
        demo = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
        assert demo.success
        heavy = Condition(env.config.nominal, bu.PHYSICS.make(0.28, 0.62))

        replay = run_episode(env, OpenLoopPolicy(np.asarray(demo.actions)), condition=heavy, seed=0)
        expert = run_episode(env, PrivilegedExpertPolicy(env), condition=heavy, seed=0)
        assert not replay.success and expert.success
    finally:
        env.close()


def test_a_cracked_bowl_slips_out_of_the_pinch_and_is_not_carried_beside_the_stack():
    from tavi.tasks.base import Physics

    env = TaviEnv(make_task("bowl_unstacking", variation="physics"), render_image=False)
    try:
        nominal = bu.PHYSICS.make(0.1, 0.8)
        fragile = Condition(env.config.nominal, Physics(nominal.mass, nominal.friction, nominal.grip, 0.5))
        ep = run_episode(env, PrivilegedExpertPolicy(env), condition=fragile, seed=0)
        top, low = env.data.xpos[_body(env, "bowl")], env.data.xpos[_body(env, "lower_bowl")]
        geoms = np.flatnonzero(env.model.geom_bodyid == _body(env, "bowl"))
        assert ep.broken and not ep.success
        assert np.allclose(env.model.geom_friction[geoms, 0], bu.BROKEN_FRICTION)
        assert np.hypot(*(top[:2] - low[:2])) < bu.R_RIM  # it stayed on the stack: the pinch could not carry it
        # The next episode restores the bowl: the same expert lifts a sound one off the stack.
        ok = run_episode(env, PrivilegedExpertPolicy(env), condition=Condition(env.config.nominal, nominal), seed=0)
        assert ok.success and not ok.broken
    finally:
        env.close()


def test_a_bowl_cracked_as_it_is_set_down_falls_apart_and_the_next_episode_restores_it():
    """A bowl that cracks under the set-down's press (break force between the carry's grip and the press's) lies
    beside the stack, but without its wall and collar: those are neither drawn nor colliding, so the camera never
    shows an upright bowl there for a cracked one. A reset brings the whole bowl back."""
    from tavi.tasks.base import Physics

    env = TaviEnv(make_task("bowl_unstacking", variation="physics"), render_image=False)
    try:
        nominal = bu.PHYSICS.make(0.1, 0.8)
        expert = PrivilegedExpertPolicy(env)
        obs, info = env.reset(seed=0, options={"condition": Condition(env.config.nominal, nominal)})
        expert.reset(info["placement"])
        grips = []
        for t in range(env.config.episode_length):
            obs, *_ = env.step(expert.act(obs, t))
            grips.append(env.grip_force)
        grips = np.asarray(grips)
        geoms = np.flatnonzero(env.model.geom_bodyid == _body(env, "bowl"))
        sound = env.model.geom_contype[geoms].copy(), env.model.geom_rgba[geoms].copy()
        carry = grips[45:65].max()  # carried high above the table
        press = grips[65:].max()  # set down beside the stack
        assert press > carry
        between = Physics(nominal.mass, nominal.friction, nominal.grip, (carry + press) / 2)
        ep = run_episode(env, PrivilegedExpertPolicy(env), condition=Condition(env.config.nominal, between), seed=0)
        assert ep.broken and not ep.success
        names = [mujoco.mj_id2name(env.model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or "" for g in geoms]
        shards = np.array([n.startswith(("bowl_wall", "bowl_collar")) for n in names])
        assert shards.sum() == 2 * bu.N_SLABS
        assert np.all(env.model.geom_rgba[geoms[shards], 3] == 0)
        assert np.all(env.model.geom_contype[geoms[shards]] == 0)
        assert np.all(env.model.geom_conaffinity[geoms[shards]] == 0)
        assert np.all(env.model.geom_rgba[geoms[~shards], 3] == 1)  # the foot and floor stay, dark
        top, low = env.data.xpos[_body(env, "bowl")], env.data.xpos[_body(env, "lower_bowl")]
        assert np.hypot(*(top[:2] - low[:2])) > 2 * bu.R_RIM  # it cracked beside the stack
        ok = run_episode(env, PrivilegedExpertPolicy(env), condition=Condition(env.config.nominal, nominal), seed=0)
        assert ok.success and not ok.broken
        assert np.array_equal(env.model.geom_contype[geoms], sound[0])
        assert np.array_equal(env.model.geom_rgba[geoms], sound[1])
    finally:
        env.close()
