import numpy as np
import pytest
import torch

from tavi.envs.dexterous_env import _action_bounds
from tavi.learner.drqv2 import DrQv2Agent, DrQv2Config
from tavi.learner.replay import ReplayBuffer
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
        a1.update(buf.sample(16, np.random.default_rng(step)), step)
    state, bstate = a1.state_dict(), buf.state_dict()
    a2 = DrQv2Agent(3, 2, cfg, seed=99)
    a2.load_state_dict(state)
    buf2 = ReplayBuffer(3, 2, 100, 3, 0.99)
    buf2.load_state_dict(bstate)
    torch.manual_seed(5)
    m1 = a1.update(buf.sample(16, np.random.default_rng(42)), 12)
    torch.manual_seed(5)
    m2 = a2.update(buf2.sample(16, np.random.default_rng(42)), 12)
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


def test_mc_returns_by_hand_and_only_for_terminated_episodes():
    buf = ReplayBuffer(2, 1, capacity=100, nstep=1, discount=0.5)
    o, a, r = _episode(3)  # rewards 1, 2, 3
    buf.add_episode(o, a, r, terminated=True)
    o2, a2, r2 = _episode(2, start=100.0)
    buf.add_episode(o2, a2, r2, terminated=False)
    b = buf.sample(300, np.random.default_rng(3))
    expect = {0: 1 + 0.5 * 2 + 0.25 * 3, 1: 2 + 0.5 * 3, 2: 3.0}
    for ob, g in zip(b["obs"][:, 0], b["mc_return"]):
        if ob < 100:
            assert g == pytest.approx(expect[int(ob)])
        else:  # truncated: the reward sum to the cut is not a return of the task
            assert g == -np.inf


def test_mc_target_takes_the_larger_of_td_and_mc():
    agent = DrQv2Agent(3, 2, DrQv2Config(hidden_dim=8, feature_dim=4, mc_target=True))
    b = {"next_obs": torch.randn(4, 3), "reward": torch.zeros(4), "discount": torch.zeros(4),
         "mc_return": torch.tensor([5.0, -5.0, -np.inf, 0.5])}
    t = agent.critic_target_value(b, step=0)[:, 0]
    torch.testing.assert_close(t, torch.tensor([5.0, 0.0, 0.0, 0.5]))
    plain = DrQv2Agent(3, 2, DrQv2Config(hidden_dim=8, feature_dim=4))
    torch.testing.assert_close(plain.critic_target_value(b, step=0)[:, 0], torch.zeros(4))


def test_held_noise_stays_for_its_steps_and_restarts_each_episode():
    mask = np.array([1.0, 0.0, 1.0])
    agent = DrQv2Agent(2, 3, DrQv2Config(hidden_dim=8, feature_dim=4, ou_steps=0, std_start=0.2, std_end=0.2,
                                         noise_hold=3), mask=mask, seed=0)
    obs = np.zeros(2)
    mu = agent.actor(torch.zeros(1, 2))[0].detach().numpy()
    noise = [agent.act(obs, step=t) - mu for t in range(6)]
    assert np.allclose(noise[0], noise[1]) and np.allclose(noise[1], noise[2])
    assert not np.allclose(noise[2], noise[3]) and np.allclose(noise[3], noise[5])
    assert np.all(np.stack(noise)[:, 1] == 0)  # masked dims get no noise
    agent.episode_start()
    assert not np.allclose(agent.act(obs, step=6) - mu, noise[5])
    with pytest.raises(ValueError, match="noise_hold"):
        DrQv2Config(noise_hold=0)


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


def test_self_imitation_pulls_the_actor_to_actions_that_beat_the_critic():
    """With the critic frozen at ~0, stored actions with a higher MC return pull the actor's mean to them; the same
    batch with truncated (-inf) or lower returns leaves the actor where the Q term alone puts it."""
    mask = np.array([1.0, 1.0, 0.0])
    target = torch.tensor([[0.5, -0.4, 0.0]]).repeat(64, 1)

    def trained(mc: float, sil: float) -> np.ndarray:
        agent = DrQv2Agent(2, 3, DrQv2Config(hidden_dim=16, feature_dim=8, lr=3e-3, self_imitation=sil,
                                             actor_zero_init=True, std_start=0.0, std_end=0.0), mask=mask, seed=0)
        for p in agent.critic.parameters():  # a flat critic: only the SIL term can move the actor
            p.requires_grad_(False)
            p.data.zero_()
        b = {"obs": torch.ones(64, 2), "action": target, "mc_return": torch.full((64,), mc)}
        for _ in range(200):
            agent.update_actor(b, step=0)
        return agent.actor(torch.ones(1, 2))[0].detach().numpy()

    np.testing.assert_allclose(trained(mc=1.0, sil=1.0), [0.5, -0.4, 0.0], atol=0.05)
    for mc, sil in ((-np.inf, 1.0), (-1.0, 1.0), (1.0, 0.0)):
        assert np.abs(trained(mc, sil)).max() < 0.05
    with pytest.raises(ValueError, match="self_imitation"):
        DrQv2Config(self_imitation=-1.0)
