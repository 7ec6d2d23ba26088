"""Plier picking: the expert picks the pliers up, the success test reads the simulator state, the evaluation
conditions are fixed, the hinged pliers rest still, and random actions keep the hand within its limits."""

from __future__ import annotations

import numpy as np
import pytest

from tavi._mujoco import mujoco
from tavi.envs import TaviEnv
from tavi.evaluation import ExpertPolicy, run_episode
from tavi.robot.allegro import JOINT_HIGH, JOINT_LOW
from tavi.tasks import Condition, make_task
from tavi.tasks.geometry import mat_to_quat, rot_z
from tavi.tasks.plier_picking import HANDLE_HALF, HINGE_CLOSED, PHYSICS, TRAY_HALF, TRAY_POS

TASK = "plier_picking"


@pytest.fixture(scope="module")
def env():
    e = TaviEnv(TASK, render_image=False)
    yield e
    e.close()


def _hinge_adr(env) -> int:
    return int(env.model.jnt_qposadr[mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, "plier_hinge")])


def _put(env, quat, z, hinge=0.0, xy=None):
    """Reset, then put the pliers (body frame at the pinch line) at ``xy`` (default: where they were placed) and
    height ``z`` (m) with ``quat``, the hinge at ``hinge`` rad; the hand stays at home."""
    env.reset(seed=0, options={"placement": env.config.nominal})
    a = int(env.model.jnt_qposadr[mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, "plier")])
    if xy is not None:
        env.data.qpos[a : a + 2] = xy
    env.data.qpos[a + 2] = z
    env.data.qpos[a + 3 : a + 7] = quat
    env.data.qpos[_hinge_adr(env)] = hinge
    mujoco.mj_forward(env.model, env.data)
    return env.task.success(env.model, env.data)


def test_expert_puts_the_pliers_on_the_tray_at_nominal(env):
    ep = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
    assert ep.success
    # While carried, the pinch held the pliers squeezed against their spring (at rest 0 rad, shut at HINGE_CLOSED).
    env.reset(seed=0, options={"placement": env.config.nominal})
    for a in ep.actions[:60]:  # replayed to the middle of the carry (6 s)
        env.step(a)
    assert env.data.xipos[env.task.object_body_id(env.model)][2] > 0.05, "carried in the air"
    assert HINGE_CLOSED - 0.01 < env.data.qpos[_hinge_adr(env)] < -0.05


@pytest.mark.parametrize("mass,friction", [(PHYSICS.mass[0], PHYSICS.friction[1]),
                                           (PHYSICS.mass[1], PHYSICS.friction[0])])
def test_privileged_expert_at_the_extremes_of_the_hidden_physics(env, mass, friction):
    from tavi.tasks.touch import PrivilegedExpertPolicy

    cond = Condition(env.config.nominal, PHYSICS.make(mass, friction))
    assert run_episode(env, PrivilegedExpertPolicy(env), condition=cond, seed=1).success


def test_success_detection_on_hand_made_states(env):
    flat = (1.0, 0.0, 0.0, 0.0)
    on_tray = 2 * TRAY_HALF[2] + HANDLE_HALF[2]
    assert _put(env, flat, on_tray, xy=TRAY_POS), "lying on the tray is a success"
    assert _put(env, mat_to_quat(rot_z(0.4)), on_tray, hinge=HINGE_CLOSED, xy=(TRAY_POS[0], TRAY_POS[1] + 0.02))
    assert not _put(env, flat, HANDLE_HALF[2]), "still on the table where they lay"
    assert not _put(env, flat, on_tray + 0.03, xy=TRAY_POS), "above the tray is not on it"
    # Half on the tray: the pliers' axis across its edge, one link's centre off it.
    assert not _put(env, flat, on_tray, xy=(TRAY_POS[0] - TRAY_HALF[0] + 0.005, TRAY_POS[1]))
    # On the tray with the index fingertip pressed 2 mm into the near handle: the hand still touches them.
    env.reset(seed=0, options={"placement": env.config.nominal})
    tip = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, "ff_tip")
    mujoco.mj_forward(env.model, env.data)
    a = int(env.model.jnt_qposadr[mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, "plier")])
    env.data.qpos[a : a + 3] = (*TRAY_POS, on_tray)
    handle = env.model.geom(mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, "plier_b_handle")).id
    mujoco.mj_forward(env.model, env.data)
    env.data.qpos[0:2] += env.data.geom_xpos[handle][:2] - env.data.site_xpos[tip][:2]  # hand root: first free joint
    env.data.qpos[2] -= env.data.site_xpos[tip][2] - (on_tray + HANDLE_HALF[2] + 0.006)
    mujoco.mj_forward(env.model, env.data)
    assert not env.task.success(env.model, env.data)


def test_hidden_mass_is_per_link(env):
    env.reset(seed=3)
    m = env.condition.physics.mass
    ids = env.task._bodies(env.model)
    assert [env.model.body_mass[b] for b in ids] == pytest.approx([m, m])
    geoms = np.flatnonzero(np.isin(env.model.geom_bodyid, ids))
    assert np.all(env.model.geom_friction[geoms, 0] == pytest.approx(env.condition.physics.friction))


def test_evaluation_conditions_are_fixed():
    full, phys = make_task(TASK).eval_conditions(), make_task(TASK, variation="physics").eval_conditions()
    assert full == make_task(TASK).eval_conditions() and len(full) == len(phys) == 10
    c0, c9 = full[0], full[9]  # pinned: the table of docs/tasks.md
    assert (round(c0.placement.x, 4), round(c0.placement.y, 4), round(c0.placement.yaw, 2)) == (0.0839, 0.0074, 0.12)
    assert (round(c0.physics.mass, 3), round(c0.physics.friction, 3)) == (0.027, 0.64)
    assert (round(c9.physics.mass, 3), round(c9.physics.friction, 3)) == (0.115, 0.76)
    assert [c.physics for c in phys] == [c.physics for c in full]


def test_hinged_pliers_rest_still_for_10_s(env):
    """Lying open on the table (the hinge at the spring's rest angle) for 100 control steps with the hand at home:
    neither link moves and the hinge does not turn."""
    env.reset(seed=0, options={"placement": env.config.nominal})
    home = np.concatenate([env.config.home_joints, env.config.home_arm])
    ids = env.task._bodies(env.model)
    p0 = [env.data.xipos[b].copy() for b in ids]
    h0 = env.data.qpos[_hinge_adr(env)]
    for _ in range(100):
        env.step(home)
    for b, p in zip(ids, p0):
        assert np.linalg.norm(env.data.xipos[b] - p) < 5e-4
    assert abs(env.data.qpos[_hinge_adr(env)] - h0) < 2e-3
    assert env.data.xipos[ids[0]][2] == pytest.approx(HANDLE_HALF[2], abs=1e-3)


def test_random_soak_keeps_joints_within_limits_and_mujoco_quiet():
    env = TaviEnv(TASK, render_image=False)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    worst, warned = 0.0, 0
    for _ in range(1000):
        obs, _, _, truncated, _ = env.step(rng.uniform(env.action_space.low, env.action_space.high))
        q = obs["hand_joints"]
        assert np.all(np.abs(q) <= np.pi)
        worst = max(worst, float(np.max(np.maximum(q - JOINT_HIGH, JOINT_LOW - q))))
        if truncated:
            warned += sum(int(w.number) for w in env.data.warning)
            env.reset()
    warned += sum(int(w.number) for w in env.data.warning)
    env.close()
    assert warned == 0
    assert worst < 0.3, f"a joint went {worst:.3f} rad past its limit"
