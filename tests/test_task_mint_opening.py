"""Mint opening: the hinged lid rests still and stays where it is left, success is read from the box's state, the
evaluation conditions are fixed, and the hidden physics decide whether the demonstration's hold keeps the box down."""

from __future__ import annotations

import numpy as np
import pytest

from tavi._mujoco import mujoco
from tavi.envs import TaviEnv
from tavi.evaluation import ExpertPolicy, OpenLoopPolicy, run_episode
from tavi.tasks import Condition, Placement, make_task
from tavi.tasks import mint_opening as mo
from tavi.tasks.touch import PrivilegedExpertPolicy


@pytest.fixture(scope="module")
def env():
    e = TaviEnv("mint_opening", render_image=False)
    yield e
    e.close()


def _adr(env, joint):
    return int(env.model.jnt_qposadr[mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, joint)])


def _box(env):
    return mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "mint_box")


def _warned(env):
    return any(env.data.warning[i].number for i in range(len(env.data.warning)))


def test_closed_box_rests_still_for_ten_seconds(env):
    env.reset(seed=0, options={"placement": env.config.nominal})
    p0 = env.data.xpos[_box(env)].copy()
    hold = env.target
    for _ in range(100):  # 100 control periods of 0.1 s
        env.step(hold)
    assert np.linalg.norm(env.data.xpos[_box(env)] - p0) < 1e-3
    assert abs(env.task.lid_angle(env.model, env.data)) < 0.01
    assert not _warned(env) and not env.task.success(env.model, env.data)


def test_the_stiff_hinge_keeps_an_opened_lid_where_it_is_left(env):
    env.reset(seed=0, options={"placement": env.config.nominal})
    env.data.qpos[_adr(env, "mint_hinge")] = 0.8
    mujoco.mj_forward(env.model, env.data)
    hold = env.target
    for _ in range(100):
        env.step(hold)
    assert env.task.lid_angle(env.model, env.data) == pytest.approx(0.8, abs=0.05)
    assert env.task.success(env.model, env.data) and not _warned(env)


def test_success_is_read_from_the_box_state(env):
    env.reset(seed=0, options={"placement": env.config.nominal})
    a, h = _adr(env, "mint_box"), _adr(env, "mint_hinge")
    assert not env.task.success(env.model, env.data)  # closed
    env.data.qpos[h] = mo.OPEN_ANGLE + 0.05
    mujoco.mj_forward(env.model, env.data)
    assert env.task.success(env.model, env.data)
    env.data.qpos[h] = mo.OPEN_ANGLE - 0.05
    mujoco.mj_forward(env.model, env.data)
    assert not env.task.success(env.model, env.data)  # not open far enough
    env.data.qpos[h] = 1.0
    env.data.qpos[a + 2] = 0.03  # lifted off the table with the lid
    mujoco.mj_forward(env.model, env.data)
    assert not env.task.success(env.model, env.data)
    env.data.qpos[a + 2] = 0.0
    env.data.qpos[a + 3 : a + 7] = (np.cos(0.2), 0.0, np.sin(0.2), 0.0)  # tipped 0.4 rad
    mujoco.mj_forward(env.model, env.data)
    assert not env.task.success(env.model, env.data)


def test_evaluation_conditions_are_fixed():
    for variation in ("full", "physics"):
        a, b = make_task("mint_opening", variation=variation), make_task("mint_opening", variation=variation)
        assert a.eval_conditions() == b.eval_conditions()
    c = make_task("mint_opening").eval_conditions()
    assert len(c) == 10
    np.testing.assert_allclose([x.physics.mass for x in c][:3], [0.0219, 0.0262, 0.0314], atol=5e-4)
    np.testing.assert_allclose([x.physics.friction for x in c][:3], [0.675, 0.875, 0.525], atol=1e-9)
    assert c[0].placement == Placement(mo.NOMINAL.x + 0.025 * np.cos(0.3), mo.NOMINAL.y + 0.025 * np.sin(0.3), 0.0)
    assert all(np.isinf(x.physics.break_force) for x in c)  # a metal box does not break


@pytest.mark.slow
def test_demo_hold_lets_a_light_slippery_box_come_up_that_the_privileged_expert_holds():
    env = TaviEnv(make_task("mint_opening", variation="physics"), render_image=False)
    try:
        demo = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
        assert demo.success
        light = Condition(env.config.nominal, mo.PHYSICS.make(0.022, 0.55))
        replay = run_episode(env, OpenLoopPolicy(np.asarray(demo.actions)), condition=light, seed=0)
        expert = run_episode(env, PrivilegedExpertPolicy(env), condition=light, seed=0)
        assert not replay.success and expert.success
    finally:
        env.close()
