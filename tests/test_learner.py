import numpy as np
import pytest
import torch

from tavi.envs.dexterous_env import _action_bounds
from tavi.learner.agent import EpisodeStart, RewardScale
from tavi.learner.drqv2 import DrQv2Agent, DrQv2Config, ReplayBuffer
from tavi.learner.residual import compose_action, executed_offset
from tavi.tasks import make_task

LOW, HIGH = _action_bounds()


def _episode(T, obs_dim=2, start=0.0):
    obs = np.arange(T + 1, dtype=np.float32)[:, None].repeat(obs_dim, 1) + start
    return obs, np.zeros((T, 1), np.float32), np.arange(1, T + 1, dtype=np.float32)


def test_nstep_return_by_hand():
    buf = ReplayBuffer(2, 1, capacity=100, nstep=3, discount=0.5)
    obs, act, rew = _episode(5)  # rewards 1..5, obs value = index
    buf.add_episode(obs, act, rew, terminated=False)
    rng = np.random.default_rng(0)
    b = buf.sample(500, rng)
    for o, r, d, no in zip(b["obs"][:, 0], b["reward"], b["discount"], b["next_obs"][:, 0]):
        i = int(o)
        n = min(3, 5 - i)  # truncated by the episode end (time limit: bootstrap)
        expect = sum(0.5**k * (i + 1 + k) for k in range(n))
        assert r == pytest.approx(expect)
        assert d == pytest.approx(0.5**n)
        assert no == i + n


def test_nstep_stops_at_termination_and_episode_boundary():
    buf = ReplayBuffer(2, 1, capacity=100, nstep=3, discount=0.9)
    o1, a1, r1 = _episode(2)
    buf.add_episode(o1, a1, r1, terminated=True)
    o2, a2, r2 = _episode(4, start=100.0)
    buf.add_episode(o2, a2, r2, terminated=False)
    b = buf.sample(400, np.random.default_rng(1))
    first = b["obs"][:, 0] < 100
    # from the first episode's step 1 the window ends with termination: no bootstrap, no reward from episode 2
    last = first & (b["obs"][:, 0] == 1)
    assert last.any()
    assert np.all(b["discount"][last] == 0) and np.allclose(b["reward"][last], 2.0)
    step0 = first & (b["obs"][:, 0] == 0)
    assert np.allclose(b["reward"][step0], 1 + 0.9 * 2) and np.all(b["discount"][step0] == 0)
    assert np.all(b["next_obs"][first, 0] < 100)


def test_ring_buffer_does_not_chain_newest_to_oldest():
    buf = ReplayBuffer(2, 1, capacity=7, nstep=3, discount=1.0)
    for k in range(4):
        o, a, r = _episode(3, start=10.0 * k)
        buf.add_episode(o, a, r, terminated=False)
    b = buf.sample(300, np.random.default_rng(2))
    # each sample's next_obs must come from the same episode (same tens digit)
    assert np.all(b["next_obs"][:, 0] // 10 == b["obs"][:, 0] // 10)


def test_actor_masks_inside_and_critic_learns_on_masked_actions():
    mask = np.zeros(5, np.float32)
    mask[[1, 3]] = 1
    agent = DrQv2Agent(4, 5, DrQv2Config(batch_size=8, hidden_dim=16, feature_dim=8, ou_steps=0), mask=mask)
    obs = torch.randn(32, 4)
    mu = agent.actor(obs)
    s = agent.actor.sample(obs, std=0.5, clip=0.3)
    assert torch.all(mu[:, [0, 2, 4]] == 0) and torch.all(s[:, [0, 2, 4]] == 0)
    assert torch.any(s[:, 1] != 0)
    a = agent.act(np.zeros(4), step=10)
    assert np.all(a[[0, 2, 4]] == 0)
    # OU exploration phase is masked too
    agent2 = DrQv2Agent(4, 5, DrQv2Config(ou_steps=100), mask=mask)
    assert np.all(agent2.act(np.zeros(4), step=0)[[0, 2, 4]] == 0)


def test_critic_target_uses_min_of_twin_q():
    agent = DrQv2Agent(3, 2, DrQv2Config(hidden_dim=8, feature_dim=4))
    b = {"next_obs": torch.randn(6, 3), "reward": torch.ones(6), "discount": torch.full((6,), 0.5)}
    torch.manual_seed(0)
    t = agent.critic_target_value(b, step=0)
    torch.manual_seed(0)
    with torch.no_grad():
        a = agent.actor.sample(b["next_obs"], agent.config.std(0), agent.config.std_clip)
        q1, q2 = agent.critic_target(b["next_obs"], a)
    torch.testing.assert_close(t, 1 + 0.5 * torch.min(q1, q2))


def test_checkpoint_round_trip_continues_identically():
    cfg = DrQv2Config(batch_size=16, hidden_dim=16, feature_dim=8)
    a1 = DrQv2Agent(3, 2, cfg, seed=1)
    buf = ReplayBuffer(3, 2, 100, 3, 0.99)
    rng = np.random.default_rng(0)
    buf.add_episode(rng.normal(size=(21, 3)), rng.uniform(-1, 1, (20, 2)), rng.normal(size=20), False)
    for step in range(1, 9):
        a1.learn(buf.sample(16, np.random.default_rng(step)), step)
    state, bstate = a1.state_dict(), buf.state_dict()
    a2 = DrQv2Agent(3, 2, cfg, seed=99)
    a2.load_state_dict(state)
    buf2 = ReplayBuffer(3, 2, 100, 3, 0.99)
    buf2.load_state_dict(bstate)
    torch.manual_seed(5)
    m1 = a1.learn(buf.sample(16, np.random.default_rng(42)), 12)
    torch.manual_seed(5)
    m2 = a2.learn(buf2.sample(16, np.random.default_rng(42)), 12)
    assert m1 == pytest.approx(m2)
    for p, q in zip(a1.actor.parameters(), a2.actor.parameters()):
        torch.testing.assert_close(p, q)


def test_compose_action_mask_scale_and_rotation():
    task = make_task("peg_insertion")
    cfg = task.config
    base = np.concatenate([cfg.home_joints, cfg.home_arm])
    out = np.ones(23)
    a = compose_action(base, out, cfg.offset_scale, cfg.offset_mask, LOW, HIGH)
    m = cfg.offset_mask.astype(bool)
    assert np.allclose(a[:19][~m[:19]], base[:19][~m[:19]])  # no offset on masked dims
    assert np.allclose(a[16:18], base[16:18] + cfg.arm_offset_scale)
    assert np.allclose(a[19:], base[19:] / np.linalg.norm(base[19:]))  # no rotation dims enabled
    # rotation offset: 0.1 rad about world z composes into a unit quaternion rotated by 0.1 rad
    mask = np.zeros(23)
    mask[21] = 1
    scale = np.full(23, 0.1)
    a = compose_action(base, np.eye(23)[21], scale, mask, LOW, HIGH)
    assert np.linalg.norm(a[19:]) == pytest.approx(1)
    dot = abs(np.dot(a[19:], base[19:] / np.linalg.norm(base[19:])))
    assert 2 * np.arccos(min(dot, 1.0)) == pytest.approx(0.1, abs=1e-9)


def test_rotation_offsets_turn_the_hand_about_the_pivot():
    from tavi.learner.residual import quat_to_mat

    cfg = make_task("sponge_flipping").config
    assert cfg.rotation_pivot is not None and cfg.arm_rotation_scale > 0
    base = np.concatenate([cfg.home_joints, cfg.home_arm])
    pivot = np.asarray(cfg.rotation_pivot)
    mask = np.zeros(23)
    mask[21] = 1  # wrist yaw only
    out = np.zeros(23)
    out[21] = 0.7
    a = compose_action(base, out, cfg.offset_scale, mask, LOW, HIGH, pivot)
    before = base[16:19] + quat_to_mat(base[19:]) @ pivot
    after = a[16:19] + quat_to_mat(a[19:]) @ pivot
    np.testing.assert_allclose(after, before, atol=1e-9)  # the pinch point stays where it was
    assert np.linalg.norm(a[16:19] - base[16:19]) > 0.01  # while the palm moved around it
    # with a position offset as well, the executed offset is recovered exactly
    mask[[16, 17]] = 1
    out[[16, 17]] = [0.5, -0.25]
    a = compose_action(base, out, cfg.offset_scale, mask, LOW, HIGH, pivot)
    exe = executed_offset(base, a, out, cfg.offset_scale, mask, pivot)
    np.testing.assert_allclose(exe[[16, 17, 21]], [0.5, -0.25, 0.7], atol=1e-9)


def test_executed_offset_reflects_clipping():
    task = make_task("peg_insertion")
    cfg = task.config
    base = np.concatenate([cfg.home_joints, cfg.home_arm])
    d = cfg.residual_dims[0]  # a finger dim of the offset mask
    base[d] = HIGH[d] - 0.05  # near its limit: a full offset gets clipped
    out = np.zeros(23)
    out[d] = 1.0
    a = compose_action(base, out, cfg.offset_scale, cfg.offset_mask, LOW, HIGH)
    assert a[d] == pytest.approx(HIGH[d])
    exe = executed_offset(base, a, out, cfg.offset_scale, cfg.offset_mask)
    assert exe[d] == pytest.approx(0.05 / cfg.hand_offset_scale)


def test_unused_quaternion_dim_must_be_masked():
    mask = np.zeros(23)
    mask[22] = 1
    with pytest.raises(ValueError, match="dim 22"):
        compose_action(np.r_[np.zeros(19), 1, 0, 0, 0], np.zeros(23), np.ones(23), mask, LOW, HIGH)


def test_reach_window_fades_after_the_demo_lifts_what_it_touched():
    from tavi.learner.residual import reach_window

    z = np.array([0.3, 0.2, 0.1, 0.05, 0.05, 0.05, 0.055, 0.07, 0.1, 0.2, 0.2, 0.2])
    touch = np.array([0, 0, 0, 2.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 0, 0])
    w = reach_window(z, touch, fade=2, rise=0.01)
    # contact at step 3; lowest 0.05 since then; first step 1 cm above it is step 7 (0.07)
    np.testing.assert_allclose(w, [1, 1, 1, 1, 1, 1, 1, 1, 0.5, 0, 0, 0])
    assert np.all(reach_window(z, np.zeros_like(z)) == 1)  # no contact: arm offsets everywhere
    with pytest.raises(ValueError, match="equal-length"):
        reach_window(z, touch[:-1])


def test_time_varying_mask_scales_actions_and_is_stored_with_next_obs():
    mask = np.ones(3)
    agent = DrQv2Agent(2, 3, DrQv2Config(hidden_dim=8, feature_dim=4, ou_steps=0, std_start=0.3, std_end=0.3),
                       mask=mask, seed=0)
    a = agent.act(np.ones(2), step=5, scale=np.array([1.0, 0.0, 0.5]))
    assert a[1] == 0 and a[0] != 0
    s = agent.actor.sample(torch.ones(4, 2), 0.3, 0.3, torch.tensor([[1.0, 0.0, 1.0]] * 4))
    assert torch.all(s[:, 1] == 0)
    buf = ReplayBuffer(2, 3, capacity=50, nstep=2, discount=0.9)
    o, _, r = _episode(4)
    scale = np.ones((5, 3), np.float32)
    scale[:, 2] = np.arange(5) / 4  # the scale in force at observation t
    buf.add_episode(o, np.zeros((4, 3), np.float32), r, terminated=False, act_scale=scale)
    b = buf.sample(100, np.random.default_rng(0))
    np.testing.assert_allclose(b["act_scale"][:, 2], b["obs"][:, 0] / 4)
    np.testing.assert_allclose(b["next_act_scale"][:, 2], b["next_obs"][:, 0] / 4)
    with pytest.raises(ValueError, match="act_scale"):
        buf.add_episode(o, np.zeros((4, 3), np.float32), r, terminated=False, act_scale=scale[:4])


def test_feature_stats_floor_and_start_block_use_image_statistics():
    from tavi.learner.features import FeatureExtractor

    class Enc:
        def encode(self, x, batch_size=256):
            return np.asarray(x, np.float32).reshape(len(x), -1)[:, :4]

    fx = FeatureExtractor(Enc(), None, ("image", "start", "proprio"))
    rng = np.random.default_rng(0)
    T = 30
    img = rng.normal(size=(T, 4)).astype(np.float32)
    proprio_j, arm = rng.normal(size=(T, 16)), np.zeros((T, 7))
    arm[:, 2] = np.linspace(0.1, 0.3, T)  # only the wrist height moves in the "demo"
    blocks = fx.blocks(None, np.zeros((T, 15, 4, 4, 3)), proprio_j, arm, np.zeros((T, 23)), img)
    fx.fit(blocks, img)
    np.testing.assert_allclose(fx.stats["start"][0], fx.stats["image"][0])
    np.testing.assert_allclose(fx.stats["start"][1], fx.stats["image"][1])
    std = fx.stats["proprio"][1]
    assert std.min() >= 0.1 * np.median(np.concatenate([proprio_j, arm], 1).std(0)) - 1e-9
    # an episode whose wrist sits 2 cm to the side of the demo's is not pushed to the clip
    other = fx.blocks(None, np.zeros((1, 15, 4, 4, 3)), proprio_j[:1], arm[:1] + [0.02, 0, 0, 0, 0, 0, 0],
                      np.zeros((1, 23)), img[:1], start_feats=img[5:6])
    v = fx.vector(other)
    assert np.abs(v).max() < 10


def test_the_agent_owns_its_buffer_and_the_last_step_is_terminal_by_default():
    """B3: an episode's last transition is terminal (no bootstrap from the static end state) unless
    ``terminal_at_end`` is off; the agent fills its own buffer from observe/end_episode."""
    T = 5
    for terminal, expect in ((True, 0.0), (False, 0.99 ** 1)):
        agent = DrQv2Agent(2, 3, DrQv2Config(hidden_dim=8, feature_dim=4, nstep=1, terminal_at_end=terminal),
                           capacity=50)
        agent.episode_start(EpisodeStart({}, np.zeros(2)), True)
        for t in range(T):
            agent.observe(np.full(2, t), np.ones(3), np.full(2, t + 1), np.ones(3), np.ones(3))
        agent.end_episode(np.arange(T, dtype=float))
        assert len(agent.buffer) == T and agent.buffer.terminal[T - 1] == terminal
        b = agent.buffer.sample(200, np.random.default_rng(0))
        last = b["obs"][:, 0] == T - 1
        assert last.any() and np.allclose(b["discount"][last], expect)
        assert np.allclose(b["discount"][~last], 0.99)  # the other steps bootstrap


def test_sampled_rewards_take_the_runs_reward_scale():
    scale = RewardScale(episodes=2, target_sum=10.0)
    agent = DrQv2Agent(2, 1, DrQv2Config(hidden_dim=8, feature_dim=4, nstep=1), capacity=50, reward_scale=scale)
    agent.episode_start(EpisodeStart({}, np.zeros(2)), True)
    agent.observe(np.zeros(2), np.zeros(1), np.ones(2), np.ones(1), np.ones(1))
    agent.end_episode(np.array([-4.0]))
    scale.observe(-4.0)
    b = agent.buffer.sample(4, np.random.default_rng(0), scale.value)
    np.testing.assert_allclose(b["reward"], -10.0)


def test_reward_scale_comes_from_several_episodes_then_freezes():
    """B2: the scale is target / mean |return| of the first ``episodes`` episodes, not of the first alone."""
    s = RewardScale(episodes=3, target_sum=10.0)
    assert s.value == 1.0
    s.observe(-0.01)  # an episode near the nominal placement: tiny raw cost
    assert s.value == pytest.approx(1000.0)
    s.observe(-1.0)
    s.observe(-1.99)
    assert s.frozen and s.value == pytest.approx(10.0 / 1.0)
    s.observe(-100.0)  # frozen: later episodes do not move it
    assert s.value == pytest.approx(10.0)
    s2 = RewardScale(3)
    s2.load_state_dict(s.state_dict())
    assert s2.value == s.value


def test_loaded_acting_agent_has_no_buffer_and_acts_like_the_trained_one():
    agent = DrQv2Agent(4, 3, DrQv2Config(hidden_dim=8, feature_dim=4), mask=np.array([1.0, 0.0, 1.0]), seed=3)
    acting = DrQv2Agent.from_policy_state(agent.policy_state())
    assert acting.buffer is None
    x = np.random.default_rng(0).normal(size=4)
    np.testing.assert_array_equal(acting.act(x, 0, eval_mode=True), agent.act(x, 0, eval_mode=True))


@pytest.mark.parametrize("task_name", ["sponge_flipping", "peg_insertion"])
def test_normalisation_does_not_saturate_on_residual_dims_or_unused_pads(task_name):
    """B1: statistics from the one demonstration put a full-scale residual offset on the joints it moves, and a
    touch on a pad the demonstration never used, at the ±10 clip; the physical std floors keep them inside."""
    from tavi.envs import TaviEnv
    from tavi.envs.rollout import ExpertPolicy, run_episode
    from tavi.learner.features import FeatureExtractor, physical_std_floors

    task = make_task(task_name)
    env = TaviEnv(task, render_image=False)
    demo = run_episode(env, ExpertPolicy(task), placement=task.config.nominal, seed=0, record=True)
    env.close()
    obs = demo.observations[:-1]
    tactile = np.stack([o["tactile"] for o in obs])
    joints, arm = np.stack([o["hand_joints"] for o in obs]), np.stack([o["arm_pose"] for o in obs])
    base = np.asarray(demo.actions)
    mask, scale = task.config.offset_mask, task.config.offset_scale
    # an episode whose residual holds a full-scale offset on every masked hand dim, touching an unused pad
    pads = np.abs(tactile[..., 2]).sum(axis=(0, 2, 3))
    unused = int(np.argmin(pads))
    moved_tactile = tactile.copy()
    moved_tactile[:, unused, :, :, 2] += 2.0 / 16  # 2 N on that pad
    moved_joints = joints + (scale * mask)[:16]

    def worst(floors):
        fx = FeatureExtractor(None, None, ("tactile", "proprio", "base"))
        fx.fit(fx.blocks(None, tactile, joints, arm, base), floors=floors)
        v = fx.vector(fx.blocks(None, moved_tactile, moved_joints, arm, base))
        return np.abs(v).max(axis=0)

    before = worst(None)
    after = worst(physical_std_floors(task.config))
    assert before.max() >= 10  # the audit's finding, reproduced: without the floors the inputs saturate
    assert after.max() < 10


def test_every_registered_learner_is_an_agent_and_round_trips_its_acting_part():
    from tavi.learner.agent import Agent, LearnerSetup
    from tavi.learner.config import TrainConfig
    from tavi.learner.learners import LEARNERS, agent_from_policy_state, make_agent, policy_state_of

    from dataclasses import asdict

    from tavi.envs.scene import CameraConfig

    task = make_task("sponge_flipping")
    setup = LearnerSetup(obs_dim=60, mask=task.config.offset_mask.astype(float),
                         demo_first_image=np.zeros((8, 8, 3), np.uint8), camera=asdict(CameraConfig()),
                         object_height=0.02, arm_offset_scale=0.04, reward_scale=RewardScale(),
                         demo_touch=np.r_[np.zeros(30), np.full(40, 2.0), np.zeros(25)], tactile_slice=(10, 55),
                         grip_direction=task.grip_direction)
    for name in LEARNERS:
        agent = make_agent(TrainConfig(learner=name), setup)
        assert isinstance(agent, Agent), name
        acting = agent_from_policy_state(policy_state_of(agent))
        assert type(acting) is type(agent)
        np.testing.assert_array_equal(acting.mask, agent.mask)
    with pytest.raises(ValueError, match="learner must be"):
        make_agent(type("C", (), {"learner": "ppo"})(), setup)
