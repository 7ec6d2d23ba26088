"""Eraser turning: the expert turns the eraser over, the success test reads the simulator state, the evaluation
conditions are fixed, the eraser rests still, and random actions keep the hand within its limits."""

from __future__ import annotations

import numpy as np
import pytest

from tavi._mujoco import mujoco
from tavi.envs import TaviEnv
from tavi.evaluation import ExpertPolicy, run_episode
from tavi.robot.allegro import JOINT_HIGH, JOINT_LOW
from tavi.tasks import Condition, make_task
from tavi.tasks.eraser_turning import ERASER_HALF, PHYSICS
from tavi.tasks.geometry import mat_to_quat, rot_x
from tavi.tasks.touch import PrivilegedExpertPolicy

TASK = "eraser_turning"


@pytest.fixture(scope="module")
def env():
    e = TaviEnv(TASK, render_image=False)
    yield e
    e.close()


def _put(env, quat, z, xy=(0.06, 0.0)):
    """Reset, then put the eraser at ``xy`` and height ``z`` (m) with orientation ``quat`` (hand at home)."""
    env.reset(seed=0, options={"placement": env.config.nominal})
    a = int(env.model.jnt_qposadr[mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, "eraser")])
    env.data.qpos[a : a + 3] = (*xy, z)
    env.data.qpos[a + 3 : a + 7] = quat
    mujoco.mj_forward(env.model, env.data)
    return env.task.success(env.model, env.data)


def test_expert_turns_the_eraser_at_nominal(env):
    ep = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0)
    assert ep.success
    bid = env.task.object_body_id(env.model)
    assert env.data.xmat[bid].reshape(3, 3)[2, 2] < -0.9, "the felt should face up"


@pytest.mark.parametrize("mass,friction", [(PHYSICS.mass[0], PHYSICS.friction[1]),
                                           (PHYSICS.mass[1], PHYSICS.friction[0])])
def test_privileged_expert_at_the_extremes_of_the_hidden_physics(env, mass, friction):
    cond = Condition(env.config.nominal, PHYSICS.make(mass, friction))
    assert run_episode(env, PrivilegedExpertPolicy(env), condition=cond, seed=1).success


def test_success_detection_on_hand_made_states(env):
    h = ERASER_HALF
    flipped = mat_to_quat(rot_x(np.pi))
    assert _put(env, flipped, h[2]), "upside down on the table is a success"
    assert _put(env, mat_to_quat(rot_x(np.pi - 0.2)), h[2] + 0.002), "11 degrees off upside down still counts"
    assert not _put(env, (1.0, 0.0, 0.0, 0.0), h[2]), "lying on its felt is not turned"
    assert not _put(env, mat_to_quat(rot_x(-np.pi / 2)), h[1]), "on its side is half way"
    assert not _put(env, flipped, h[2] + 0.03), "upside down but in the air is not resting on the table"
    # Upside down on the table under the index fingertip, the hand lowered until the tip presses 2 mm into it.
    env.reset(seed=0, options={"placement": env.config.nominal})
    a = int(env.model.jnt_qposadr[mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_JOINT, "eraser")])
    tip = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, "ff_tip")
    mujoco.mj_forward(env.model, env.data)
    env.data.qpos[a : a + 2] = env.data.site_xpos[tip][:2]
    env.data.qpos[a + 2] = h[2]
    env.data.qpos[a + 3 : a + 7] = flipped
    env.data.qpos[2] -= env.data.site_xpos[tip][2] - (2 * h[2] + 0.006)  # hand root: the first free joint
    mujoco.mj_forward(env.model, env.data)
    assert not env.task.success(env.model, env.data), "the hand still touches the eraser"


def test_progress_runs_from_flat_to_turned(env):
    env.reset(seed=0, options={"placement": env.config.nominal})
    progress = env.task.progress(env.model, env.data)
    assert progress() == pytest.approx(0.0, abs=1e-6)
    _put(env, mat_to_quat(rot_x(np.pi)), ERASER_HALF[2])
    assert progress() == pytest.approx(1.0, abs=1e-6)


def test_evaluation_conditions_are_fixed():
    full, phys = make_task(TASK).eval_conditions(), make_task(TASK, variation="physics").eval_conditions()
    assert full == make_task(TASK).eval_conditions() and len(full) == len(phys) == 10
    # Pinned: the documented table of docs/tasks.md.
    c0, c9 = full[0], full[9]
    assert (round(c0.placement.x, 4), round(c0.placement.y, 4), round(c0.placement.yaw, 2)) == (0.0839, 0.0074, 0.12)
    assert (round(c0.physics.mass, 3), round(c0.physics.friction, 3)) == (0.055, 0.542)
    assert (round(c9.physics.mass, 3), round(c9.physics.friction, 3)) == (0.318, 0.708)
    assert [c.physics for c in phys] == [c.physics for c in full]
    assert len({(c.placement.x, c.placement.y) for c in full}) == 10


def test_eraser_rests_still_for_10_s(env):
    """The hand held at home (clear of the eraser) for 100 control steps: the eraser does not move."""
    env.reset(seed=0, options={"placement": env.config.nominal})
    bid = env.task.object_body_id(env.model)
    p0, R0 = env.data.xpos[bid].copy(), env.data.xmat[bid].copy()
    home = np.concatenate([env.config.home_joints, env.config.home_arm])
    for _ in range(100):
        env.step(home)
    assert np.linalg.norm(env.data.xpos[bid] - p0) < 5e-4
    assert np.abs(env.data.xmat[bid] - R0).max() < 1e-3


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
