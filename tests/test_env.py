"""The Gymnasium environment: API conformance, observations, determinism, action validation, placements, soak."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from tavi._mujoco import mujoco
from tavi.envs import ENV_IDS, TaviEnv
from tavi.envs.dexterous_env import WORKSPACE
from tavi.evaluation import ExpertPolicy
from tavi.robot.allegro import JOINT_HIGH, JOINT_LOW
from tavi.robot.tactile import TACTILE_SHAPE
from tavi.tasks import TASK_NAMES, Placement, make_task

TASKS = list(TASK_NAMES)  # every registered task
OBJECT_BODY = {name: make_task(name).config.object_body for name in TASK_NAMES}


def _home_action(env: TaviEnv) -> np.ndarray:
    return np.concatenate([env.config.home_joints, env.config.home_arm]).astype(np.float64)


def _expert_actions(task: str, placement: Placement, n: int) -> list[np.ndarray]:
    policy = ExpertPolicy(make_task(task))
    policy.reset(placement)
    return [policy.act({}, k) for k in range(n)]


def _object_xy_yaw(env: TaviEnv, task: str) -> np.ndarray:
    bid = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, OBJECT_BODY[task])
    R = env.data.xmat[bid].reshape(3, 3)
    return np.array([env.data.xpos[bid][0], env.data.xpos[bid][1], np.arctan2(R[1, 0], R[0, 0])])


# ------------------------------------------------------------------------------------------------- API conformance
#: check_env's advice that does not apply here: the action space is physical (radians, metres, a quaternion) and the
#: tactile and arm-pose observations are unbounded.
_BENIGN_CHECKER_WARNINGS = ("symmetric and normalized space", "minimum value is -infinity", "maximum value is infinity")


def test_gymnasium_env_checker_passes():
    import warnings

    from gymnasium.utils.env_checker import check_env

    env = TaviEnv("sponge_flipping")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()
    unexpected = [str(w.message) for w in caught if not any(b in str(w.message) for b in _BENIGN_CHECKER_WARNINGS)]
    assert not unexpected, unexpected


@pytest.mark.parametrize("task", TASKS)
def test_gym_make_registered_ids(task):
    import tavi.envs  # noqa: F401  (registers the ids)

    env = gym.make(ENV_IDS[task], render_image=False)
    try:
        assert isinstance(env.unwrapped, TaviEnv)
        assert env.unwrapped.task.name == task
        obs, info = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        obs, reward, terminated, truncated, info = env.step(_home_action(env.unwrapped))
        assert reward == 0.0 and not terminated and not truncated
        assert isinstance(info["success"], bool)
    finally:
        env.close()
    assert ENV_IDS["sponge_flipping"] == "tavi/SpongeFlipping-v0"
    assert set(ENV_IDS) == set(TASK_NAMES)


def test_episode_is_truncated_after_episode_length():
    env = TaviEnv("peg_insertion", render_image=False)
    env.reset(seed=0)
    a = _home_action(env)
    for k in range(env.config.episode_length):
        _, _, terminated, truncated, info = env.step(a)
        assert not terminated
        assert truncated == (k == env.config.episode_length - 1)
    assert info["step"] == env.config.episode_length


# ----------------------------------------------------------------------------------------------------- observations
@pytest.mark.parametrize("task", TASKS)
def test_observation_shapes_and_dtypes(task):
    env = TaviEnv(task)
    try:
        for obs in (env.reset(seed=1)[0], env.step(_home_action(env))[0]):
            assert obs["image"].shape == (84, 84, 3) and obs["image"].dtype == np.uint8
            assert obs["tactile"].shape == TACTILE_SHAPE == (15, 4, 4, 3) and obs["tactile"].dtype == np.float32
            assert obs["hand_joints"].shape == (16,) and obs["hand_joints"].dtype == np.float32
            assert obs["arm_pose"].shape == (7,) and obs["arm_pose"].dtype == np.float32
            assert np.linalg.norm(obs["arm_pose"][3:]) == pytest.approx(1.0, abs=1e-5)
            assert obs["image"].std() > 0, "the camera image is blank"
            assert env.observation_space.contains(obs)
        # The palm starts where the task says.
        np.testing.assert_allclose(obs["arm_pose"][:3], env.config.home_arm[:3], atol=5e-3)
    finally:
        env.close()


def test_render_image_false_gives_zero_image():
    env = TaviEnv("sponge_flipping", render_image=False)
    obs, _ = env.reset(seed=0)
    assert obs["image"].shape == (84, 84, 3) and obs["image"].dtype == np.uint8
    assert not obs["image"].any()


# ------------------------------------------------------------------------------------------------------ determinism
def _rollout(env: TaviEnv, seed: int, actions) -> list[dict]:
    obs, _ = env.reset(seed=seed, options={"placement": env.config.nominal})
    out = [obs]
    for a in actions:
        out.append(env.step(a)[0])
    return out


def _assert_same_rollout(r1, r2):
    assert len(r1) == len(r2)
    for k, (o1, o2) in enumerate(zip(r1, r2)):
        for key in ("tactile", "hand_joints", "arm_pose", "image"):
            assert np.array_equal(o1[key], o2[key]), f"{key} differs at step {k}"


def test_same_seed_same_actions_are_deterministic():
    task = "sponge_flipping"
    actions = _expert_actions(task, make_task(task).config.nominal, 50)  # into the test lift: the index pad loaded
    env1, env2 = TaviEnv(task), TaviEnv(task)
    try:
        r1 = _rollout(env1, 7, actions)
        r2 = _rollout(env2, 7, actions)
        _assert_same_rollout(r1, r2)
        _assert_same_rollout(r1, _rollout(env1, 7, actions))  # same env, reset again
        # The rollout did something: the fingers touched the sponge by the end.
        assert np.abs(r1[-1]["tactile"]).sum() > 0.05
    finally:
        env1.close()
        env2.close()


def test_different_seeds_give_different_placements():
    env = TaviEnv("peg_insertion", render_image=False)
    placements = {env.reset(seed=s)[1]["placement"] for s in range(5)}
    assert len(placements) == 5
    requested = {env.reset(seed=s)[1]["requested_placement"] for s in range(5)}
    assert len(requested) == 5
    # And the same seed gives the same placement again.
    assert env.reset(seed=3)[1]["placement"] == env.reset(seed=3)[1]["placement"]


# ------------------------------------------------------------------------------------------------ action validation
@pytest.fixture(scope="module")
def env():
    e = TaviEnv("sponge_flipping", render_image=False)
    e.reset(seed=0)
    return e


@pytest.mark.parametrize(
    "make_bad, match",
    [
        (lambda a: np.where(np.arange(23) == 3, np.nan, a), r"NaN or infinite.*\[3\]"),
        (lambda a: np.where(np.arange(23) == 17, np.inf, a), r"NaN or infinite.*\[17\]"),
        (lambda a: np.where(np.arange(23) == 0, -np.inf, a), r"NaN or infinite.*\[0\]"),
        (lambda a: a[:22], r"shape \(23,\).*\(22,\)"),
        (lambda a: np.append(a, 0.0), r"shape \(23,\).*\(24,\)"),
        (lambda a: a.reshape(23, 1), r"shape \(23,\).*\(23, 1\)"),
        (lambda a: a[None], r"shape \(23,\).*\(1, 23\)"),
        (lambda a: np.concatenate([a[:19], np.zeros(4)]), r"quaternion.*zero norm"),
        (lambda a: "twenty-three numbers", r"23 numbers.*str"),
        (lambda a: None, r"shape \(23,\)"),
        (lambda a: float(a[0]), r"shape \(23,\)"),
    ],
    ids=["nan", "inf", "-inf", "short", "long", "column", "batched", "zero_quat", "string", "none", "scalar"],
)
def test_bad_actions_raise_clear_value_errors(env, make_bad, match):
    good = _home_action(env)
    before = env.target
    qpos = env.data.qpos.copy()
    with pytest.raises(ValueError, match=match):
        env.step(make_bad(good))
    # A rejected action changes nothing.
    np.testing.assert_array_equal(env.target, before)
    np.testing.assert_array_equal(env.data.qpos, qpos)


def test_quaternion_is_normalised(env):
    a = _home_action(env)
    unit = a[19:] / np.linalg.norm(a[19:])
    a[19:] = unit * 0.5  # inside the action space's [-1, 1] box, but not unit length
    env.step(a)
    np.testing.assert_allclose(env.target[19:], unit, atol=1e-9)
    assert np.linalg.norm(env.target[19:]) == pytest.approx(1.0)


def test_scaled_quaternion_keeps_its_rotation(env):
    a = _home_action(env)
    unit = np.array([0.9, 0.3, -0.3, 0.1])
    unit /= np.linalg.norm(unit)
    a[19:] = unit * 3.0  # the documented behaviour: "the quaternion is normalised"
    env.step(a)
    np.testing.assert_allclose(np.abs(env.target[19:] @ unit), 1.0, atol=1e-9)


def test_out_of_range_targets_are_clipped(env):
    a = _home_action(env)
    a[:16] = np.where(np.arange(16) % 2 == 0, 9.0, -9.0)
    a[16:19] = (1.0, -1.0, -0.5)
    env.step(a)
    t = env.target
    np.testing.assert_allclose(t[:16], np.where(np.arange(16) % 2 == 0, JOINT_HIGH, JOINT_LOW), atol=1e-6)
    np.testing.assert_allclose(t[16:19], (WORKSPACE[0, 1], WORKSPACE[1, 0], WORKSPACE[2, 0]), atol=1e-6)
    # The mocap target actually goes to the clipped position, not the requested one (over several steps: the wrist
    # moves at most ArmConfig.max_wrist_speed; tests/test_wrist_cap.py).
    for _ in range(12):
        env.step(a)
    np.testing.assert_allclose(env.data.mocap_pos[0], t[16:19], atol=1e-9)


def test_in_range_action_is_passed_through(env):
    a = _home_action(env)
    a[:16] = (JOINT_LOW + JOINT_HIGH) / 2
    a[16:19] += (0.01, -0.02, 0.03)
    env.step(a)
    np.testing.assert_allclose(env.target[:19], a[:19], atol=1e-9)
    np.testing.assert_allclose(env.data.ctrl[:16], a[:16], atol=1e-9)


# ------------------------------------------------------------------------------------------------------- placements
@pytest.mark.parametrize("task", TASKS)
def test_reset_uses_given_placement_within_jitter(task):
    env = TaviEnv(task, render_image=False)
    cfg = env.config
    jitter = np.asarray(cfg.placement_jitter)
    assert np.all(jitter > 0)
    wanted = Placement(cfg.nominal.x + 0.021, cfg.nominal.y - 0.017, cfg.nominal.yaw + 0.1)
    seen = []
    for seed in range(6):
        _, info = env.reset(seed=seed, options={"placement": wanted})
        assert info["requested_placement"] == wanted
        actual = info["placement"].as_array()
        assert np.all(np.abs(actual - wanted.as_array()) <= jitter + 1e-12), actual
        # The object really is there.
        pose = _object_xy_yaw(env, task)
        np.testing.assert_allclose(pose, actual, atol=1e-9)
        seen.append(actual)
    assert len({tuple(s) for s in seen}) == len(seen), "jitter should vary with the seed"
    # A placement given as an array works too.
    _, info = env.reset(seed=0, options={"placement": wanted.as_array()})
    assert info["requested_placement"] == wanted


def test_reset_without_placement_samples_training_distribution():
    env = TaviEnv("sponge_flipping", render_image=False)
    cfg = env.config
    rng_range = cfg.train_placements
    jitter = np.asarray(cfg.placement_jitter)
    for seed in range(10):
        _, info = env.reset(seed=seed)
        off = info["requested_placement"].as_array() - cfg.nominal.as_array()
        assert rng_range.dx[0] <= off[0] <= rng_range.dx[1]
        assert rng_range.dy[0] <= off[1] <= rng_range.dy[1]
        assert rng_range.dyaw[0] <= off[2] <= rng_range.dyaw[1]
        assert np.hypot(off[0], off[1]) >= rng_range.min_offset
        assert np.all(np.abs(info["placement"].as_array() - info["requested_placement"].as_array()) <= jitter)


@pytest.mark.parametrize("bad", [np.array([0.1, 0.2]), np.array([0.1, np.nan, 0.0])])
def test_bad_placement_option_raises(bad):
    env = TaviEnv("peg_insertion", render_image=False)
    with pytest.raises(ValueError, match="placement"):
        env.reset(seed=0, options={"placement": bad})


# ----------------------------------------------------------------------------------------------- construction errors
def test_unknown_task_name_raises_listing_known_tasks():
    with pytest.raises(ValueError, match="unknown task 'juggling'") as e:
        TaviEnv("juggling")
    for name in TASK_NAMES:
        assert name in str(e.value)
    with pytest.raises(ValueError, match="known tasks"):
        make_task("juggling")


@pytest.mark.parametrize("kwargs", [{"render_mode": "human"}, {"image_size": 8}, {"image_size": 84.0}])
def test_bad_constructor_arguments_raise(kwargs):
    with pytest.raises(ValueError):
        TaviEnv("sponge_flipping", **kwargs)


# ------------------------------------------------------------------------------------------------------------- soak
@pytest.mark.parametrize("task", TASKS)
def test_random_action_soak_has_no_mujoco_warnings(task):
    env = TaviEnv(task, render_image=False)
    env.reset(seed=11)
    rng = np.random.default_rng(11)
    home = np.asarray(env.config.home_arm, dtype=float)
    pos = home[:3].copy()
    for _ in range(300):
        q = rng.uniform(JOINT_LOW, JOINT_HIGH)
        pos = np.clip(pos + rng.normal(0.0, 0.01, 3), home[:3] - 0.04, home[:3] + 0.04)
        quat = home[3:] + rng.normal(0.0, 0.05, 4)
        obs, *_ = env.step(np.concatenate([q, pos, quat]))
        assert np.all(np.isfinite(env.data.qpos)) and np.all(np.isfinite(env.data.qvel))
        assert np.all(np.isfinite(obs["tactile"]))
    warnings = {mujoco.mjtWarning(i).name: int(env.data.warning[i].number) for i in range(len(env.data.warning))}
    assert not any(warnings.values()), warnings
    # The palm followed the wandering target (the weld holds).
    np.testing.assert_allclose(env.data.xpos[env._root], pos, atol=0.02)


def test_substep_hook_sees_every_substep_and_does_not_change_physics():
    from tavi.envs.scene import SUBSTEPS

    task = "peg_insertion"
    actions = _expert_actions(task, make_task(task).config.nominal, 40)
    plain, hooked = TaviEnv(task, render_image=False), TaviEnv(task, render_image=False)
    times: list[float] = []
    hooked.set_substep_hook(lambda e: times.append(e.data.time))
    r_plain = _rollout(plain, 2, actions)
    r_hooked = _rollout(hooked, 2, actions)
    _assert_same_rollout(r_plain, r_hooked)
    np.testing.assert_array_equal(plain.data.qpos, hooked.data.qpos)
    assert len(times) == SUBSTEPS * len(actions)
    np.testing.assert_allclose(np.diff(times), hooked.model.opt.timestep, rtol=1e-6)


# ------------------------------------------------------------------------------------------------- task registry
def test_a_new_task_registers_itself_and_gets_an_env_id_and_progress(monkeypatch):
    """Adding a task is one file: a decorated Task subclass is known to make_task, gets a Gymnasium id and a
    default progress measure, with no other edit."""
    import dataclasses

    from tavi.tasks import env_id, register_task
    from tavi.tasks import registry
    from tavi.tasks.peg_insertion import PegInsertion

    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    cfg = dataclasses.replace(make_task("peg_insertion").config, name="peg_stacking")

    @register_task(cfg)
    class PegStacking(PegInsertion):
        def progress(self, model, data):  # the Task default (success as 0/1), not the peg's
            return lambda: float(self.success(model, data))

    task = make_task("peg_stacking")
    assert isinstance(task, PegStacking) and task.config is cfg
    assert env_id("peg_stacking") == "tavi/PegStacking-v0"
    env = TaviEnv(task, render_image=False)
    env.reset(seed=0)
    assert env.task.progress(env.model, env.data)() == 0.0
    with pytest.raises(ValueError, match="registered twice"):
        register_task(cfg)(PegInsertion)


def test_task_fingerprint_changes_with_config_and_variation():
    import dataclasses

    t = make_task("peg_insertion")
    assert t.fingerprint() == make_task("peg_insertion").fingerprint()
    other = make_task("peg_insertion", dataclasses.replace(t.config, episode_length=50))
    assert other.fingerprint() != t.fingerprint()
    assert make_task("peg_insertion", variation="physics").fingerprint() != t.fingerprint()


@pytest.mark.parametrize("task", TASKS)
def test_task_progress_is_in_unit_interval(task):
    env = TaviEnv(task, render_image=False)
    env.reset(seed=0, options={"placement": env.config.nominal})
    prog = env.task.progress(env.model, env.data)
    for a in _expert_actions(task, env.config.nominal, 30):
        env.step(a)
        assert 0.0 <= prog() <= 1.0


def test_camera_pose_is_set_per_task():
    import dataclasses

    from tavi.tasks import CameraConfig

    t = make_task("peg_insertion")
    cam = CameraConfig(pos=(0.3, -0.3, 0.35))
    moved = TaviEnv(make_task("peg_insertion", dataclasses.replace(t.config, camera=cam)))
    plain = TaviEnv(t)
    try:
        a, b = moved.reset(seed=0)[0]["image"], plain.reset(seed=0)[0]["image"]
        assert moved.camera.pos == cam.pos and moved.camera.width == 256  # the env sets the resolution
        assert not np.array_equal(a, b)
    finally:
        moved.close()
        plain.close()
