"""The wrist's speed caps (ArmConfig): a far palm command is reached over several control periods at the capped
speed, a near one in one period exactly as before, and no scripted expert ever moves fast enough to be capped."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tavi._mujoco import mujoco
from tavi.envs import TaviEnv
from tavi.envs.dexterous_env import capped_wrist_target
from tavi.envs.scene import CONTROL_HZ
from tavi.robot import ArmConfig
from tavi.tasks import TASK_NAMES


def _angle(q0, q1) -> float:
    v = np.zeros(3)
    mujoco.mju_subQuat(v, np.asarray(q1, float), np.asarray(q0, float))
    return float(np.linalg.norm(v))


def _turned(q, axis, angle) -> np.ndarray:
    r = np.zeros(4)
    mujoco.mju_axisAngle2Quat(r, np.asarray(axis, float), angle)
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(q, float), r)
    return out


@pytest.fixture
def env():
    e = TaviEnv("peg_insertion", render_image=False)
    e.reset(seed=0, options={"placement": e.config.nominal})
    yield e
    e.close()


def _hold(env) -> np.ndarray:
    """An action that keeps the hand's joints and the wrist where they are now."""
    a = env.target.copy()
    a[16:19], a[19:] = env.data.mocap_pos[0], env.data.mocap_quat[0]
    return a


@pytest.mark.parametrize("kwargs", [{"max_wrist_speed": 0.0}, {"max_wrist_speed": -1.0},
                                    {"max_wrist_speed": math.inf}, {"max_wrist_speed": math.nan},
                                    {"max_wrist_turn_rate": 0}, {"max_wrist_turn_rate": True},
                                    {"max_wrist_turn_rate": "fast"}])
def test_arm_config_rejects_non_positive_or_non_finite_caps(kwargs):
    name = next(iter(kwargs))
    with pytest.raises(ValueError, match=f"ArmConfig.{name} must be a positive finite number"):
        ArmConfig(**kwargs)


def test_env_rejects_an_arm_that_is_not_an_arm_config():
    with pytest.raises(ValueError, match="arm must be a tavi.robot.ArmConfig"):
        TaviEnv("peg_insertion", render_image=False, arm={"max_wrist_speed": 1.0})


def test_capped_wrist_target_within_both_caps_is_none_and_beyond_scales_both_motions_alike():
    p0, q0 = np.array([0.1, 0.0, 0.2]), np.array([1.0, 0.0, 0.0, 0.0])
    q1 = _turned(q0, [0, 0, 1], 0.3)
    assert capped_wrist_target(p0, q0, p0 + [0.05, 0, 0], q1, 0.1, 0.5) is None
    # The position binds: a quarter of the way, by position and by rotation.
    p, q = capped_wrist_target(p0, q0, p0 + [0.4, 0, 0], q1, 0.1, 0.5)
    np.testing.assert_allclose(p, p0 + [0.1, 0, 0], atol=1e-12)
    assert _angle(q0, q) == pytest.approx(0.075, abs=1e-9)
    # The rotation binds: 0.5 of 2.0 rad about the same axis, a quarter of the way in position.
    p, q = capped_wrist_target(p0, q0, p0 + [0.04, 0, 0], _turned(q0, [0, 0, 1], 2.0), 0.1, 0.5)
    np.testing.assert_allclose(p, p0 + [0.01, 0, 0], atol=1e-12)
    np.testing.assert_allclose(q, _turned(q0, [0, 0, 1], 0.5), atol=1e-9)


def test_far_wrist_target_is_reached_over_several_steps_at_the_capped_speed(env):
    max_step = env.arm.max_wrist_speed / CONTROL_HZ
    a = _hold(env)
    start = a[16:19].copy()
    goal = start + np.array([0.0, 0.3, 0.1])  # 0.316 m away, in the workspace and clear of the table
    a[16:19] = goal
    dist = float(np.linalg.norm(goal - start))
    n = math.ceil(dist / max_step)
    assert n >= 3
    for k in range(1, n + 1):
        env.step(a)
        expected = goal if k == n else start + (goal - start) * (k * max_step / dist)
        np.testing.assert_allclose(env.data.mocap_pos[0], expected, atol=1e-9)
    assert env.wrist_capped_steps == n - 1
    palm = env.read_arm_pose()[:3]
    assert np.linalg.norm(palm - goal) < 0.03, "the hand follows its wrist target"


def test_far_wrist_turn_is_reached_over_several_steps_at_the_capped_rate(env):
    max_turn = env.arm.max_wrist_turn_rate / CONTROL_HZ
    a = _hold(env)
    q0 = a[19:].copy()
    a[19:] = _turned(q0, [1, 0, 0], 2.0)
    n = math.ceil(2.0 / max_turn)
    for k in range(1, n + 1):
        env.step(a)
        assert _angle(q0, env.data.mocap_quat[0]) == pytest.approx(min(2.0, k * max_turn), abs=1e-6)
    assert env.wrist_capped_steps == n - 1
    assert _angle(env.data.mocap_quat[0], a[19:]) < 1e-9


def test_near_wrist_target_is_reached_in_one_step_unchanged(env):
    a = _hold(env)
    a[16:19] += [0.03, -0.02, 0.05]
    a[19:] = _turned(a[19:], [0, 1, 0], 0.2)
    env.step(a)
    assert env.wrist_capped_steps == 0
    assert np.array_equal(env.data.mocap_pos[0], a[16:19])
    np.testing.assert_allclose(env.data.mocap_quat[0], a[19:], atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("task", TASK_NAMES)
def test_no_expert_plan_binds_the_wrist_caps(task):
    """Every task's expert, both regimes, the nominal demo and the 10 evaluation conditions: no step is capped and
    the largest per-step motion is at most half the caps, so the experts' trajectories are those of an uncapped
    wrist (docs/robot.md, "Joint limits", has the before/after digests)."""
    from tavi.bench.wrist_motion import measure

    cap = ArmConfig()
    for variation in ("physics", "full"):
        r = measure(task, variation, random_episodes=0)
        assert r["wrist_capped_steps"] == 0, r
        assert r["max_wrist_step_m"] <= 0.5 * cap.max_wrist_speed / CONTROL_HZ, r
        assert r["max_wrist_turn_rad"] <= 0.6 * cap.max_wrist_turn_rate / CONTROL_HZ, r
        assert r["demo"]["success"] and r["eval_successes"] == 10, r


@pytest.mark.slow
def test_a_cap_below_the_experts_motion_binds_and_changes_the_trajectory():
    """The control for the test above: with a cap the sponge expert's fastest step exceeds, the cap binds."""
    from tavi.evaluation import ExpertPolicy, run_episode

    def joints(arm):
        e = TaviEnv("sponge_flipping", render_image=False, arm=arm)
        try:
            ep = run_episode(e, ExpertPolicy(e.task), placement=e.config.nominal, seed=0, record=True)
            return np.array([o["hand_joints"] for o in ep.observations]), e.wrist_capped_steps
        finally:
            e.close()

    free, n_free = joints(None)
    slow, n_slow = joints(ArmConfig(max_wrist_speed=0.2))
    assert n_free == 0 and n_slow > 0
    assert not np.array_equal(free, slow)
