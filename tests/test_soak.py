"""Random-action soaks: the hand's joints stay within their limits (plus a small margin) and MuJoCo never warns.

Actions are drawn uniformly from the whole action space, so the palm is commanded anywhere in the workspace and
turned by up to 180 degrees in one 0.1 s step, and the hand is driven into the table and the objects. With MuJoCo's
default joint-limit softness, such a soak bent fingers up to 1.6 rad past their limits within 1000 steps (and past
the observation bound of pi in longer soaks, issue 14); with stiff limits but an uncapped wrist (6-8 m/s palm jumps)
100 000 steps still went up to 0.37 rad past. The wrist now moves at most 1 m/s and 2 pi rad/s (ArmConfig);
docs/robot.md ("Joint limits") has the measurements.
"""

from __future__ import annotations

import numpy as np
import pytest

from tavi._mujoco import mujoco
from tavi.envs import TaviEnv
from tavi.envs.robot import RobotEnv, SimRobot
from tavi.robot.allegro import JOINT_HIGH, JOINT_LOW
from tavi.tasks import TASK_NAMES

#: Every registered task (the paper's six). The 100 000-step soaks of each are in docs/tasks.md ("Random-action
#: soaks"): python -m tavi.bench.task_bars --task T --soak 100000.
TASKS = list(TASK_NAMES)
#: Largest violation allowed (rad). With the wrist's speed caps this test's 2000 steps stay within 0.01 rad and
#: 100 000 random steps of every task under half of it (docs/tasks.md); without them (0.3 rad then) they reached
#: 0.37 rad, and with soft limits the first 1000 steps of this seed went 1.6 rad past.
MARGIN = 0.1
#: Through the safety layer (rate limits) the violations are smaller still (this test's 1000 steps: at most
#: 0.015 rad, 2026-12-15; 0.1 before the wrist's speed caps).
SAFE_MARGIN = 0.05


def _warnings(data) -> dict[str, int]:
    return {mujoco.mjtWarning(i).name: int(data.warning[i].number) for i in range(len(data.warning))
            if data.warning[i].number}


def _soak(env, data, steps: int, seed: int) -> tuple[float, dict[str, int]]:
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    worst, warned = 0.0, {}
    for _ in range(steps):
        obs, _, _, truncated, _ = env.step(rng.uniform(env.action_space.low, env.action_space.high))
        q = obs["hand_joints"]
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(obs["tactile"]))
        assert np.all(np.abs(q) <= np.pi), "joint angle past the declared observation bound"
        worst = max(worst, float(np.max(np.maximum(q - JOINT_HIGH, JOINT_LOW - q))))
        if truncated:
            for k, v in _warnings(data).items():  # reset clears the warning counters
                warned[k] = warned.get(k, 0) + v
            env.reset()
    for k, v in _warnings(data).items():
        warned[k] = warned.get(k, 0) + v
    return worst, warned


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_random_soak_keeps_joints_within_limits(task):
    env = TaviEnv(task, render_image=False)
    try:
        worst, warned = _soak(env, env.data, 2000, seed=0)
    finally:
        env.close()
    assert not warned, warned
    assert worst < MARGIN, f"a joint went {worst:.3f} rad past its limit"


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_random_soak_through_the_safety_layer(task):
    robot = SimRobot(task, render_image=False)
    env = RobotEnv(robot, task)
    try:
        worst, warned = _soak(env, robot.env.data, 1000, seed=1)
    finally:
        env.close()
    assert not warned, warned
    assert worst < SAFE_MARGIN, f"a joint went {worst:.3f} rad past its limit"
