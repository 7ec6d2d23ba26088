import json

import numpy as np
import pytest
import torch

from tavi.learner.drqv2 import DrQv2Config
from tavi.learner.held_offset import HeldOffsetConfig
from tavi.learner.online import TrainConfig, train_tavi
from tavi.learner.policy import ResidualPolicy

SMALL = DrQv2Config(seed_steps=60, ou_steps=60, batch_size=32, hidden_dim=32, feature_dim=16)


def _cfg(enc, **kw):
    kw = {"video_every": 0, "steps": 10_000, **kw}
    return TrainConfig(task="peg_insertion", image_encoder=enc, agent=SMALL, **kw)


def test_smoke_training_run_writes_a_loadable_run(image_encoder, tmp_path):
    tr = train_tavi(_cfg(image_encoder, video_every=1), tmp_path / "run", progress=False, max_episodes=2)
    T = tr.task.config.episode_length
    assert tr.episode == 2 and tr.global_step == 2 * T
    assert len(tr.buffer) == 2 * T
    assert (tmp_path / "run" / "checkpoint.pt").is_file()
    assert (tmp_path / "run" / "videos" / "episode_0000.mp4").stat().st_size > 0
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    assert cfg["task"] == "peg_insertion"
    # rewards: the first episode's matched rewards sum to -10, the scale is then frozen
    assert tr.history[0]["reward"] == pytest.approx(-10.0)
    assert tr.rewarder.scale is not None
    policy = ResidualPolicy(tmp_path / "run")
    obs = tr.env.reset(seed=0)[0]
    a = policy.act(obs, 0)
    assert a.shape == (23,) and np.isfinite(a).all()


def test_resume_continues_exactly(image_encoder, tmp_path):
    full = train_tavi(_cfg(image_encoder), tmp_path / "full", progress=False, max_episodes=3)
    part = train_tavi(_cfg(image_encoder), tmp_path / "part", progress=False, max_episodes=2)
    del part  # the "killed" run
    resumed = train_tavi(None, tmp_path / "part", resume=True, progress=False, max_episodes=1)
    assert resumed.episode == 3 and resumed.global_step == full.global_step
    assert [h["reward"] for h in resumed.history] == pytest.approx([h["reward"] for h in full.history])
    for p, q in zip(full.agent.actor.parameters(), resumed.agent.actor.parameters()):
        torch.testing.assert_close(p, q)


def test_bad_settings_are_clear(image_encoder, tmp_path):
    with pytest.raises(ValueError, match="unknown task"):
        TrainConfig(task="juggling", image_encoder=image_encoder)
    with pytest.raises(ValueError, match="image encoder"):
        TrainConfig(task="peg_insertion")
    with pytest.raises(ValueError, match="not found"):
        TrainConfig(task="peg_insertion", image_encoder=str(tmp_path / "missing.pt"))
    with pytest.raises(ValueError, match="reward_features"):
        TrainConfig(task="peg_insertion", image_encoder=image_encoder, reward_features="sound")
    with pytest.raises(ValueError, match="cannot resume"):
        train_tavi(None, tmp_path / "nothing", resume=True)
    with pytest.raises(ValueError, match="not a TAVI run"):
        ResidualPolicy(tmp_path)
    good = _cfg(image_encoder).to_dict()
    with pytest.raises(ValueError, match="unknown held_offset settings.*kernal"):
        TrainConfig.from_dict({**good, "held_offset": {"kernal": "shift"}})
    with pytest.raises(ValueError, match="unknown agent settings"):
        TrainConfig.from_dict({**good, "agent": {"lr_actor": 1e-4}})


def test_a_run_written_before_a_setting_existed_resumes_with_its_default(image_encoder, tmp_path):
    train_tavi(_cfg(image_encoder), tmp_path / "run", progress=False, max_episodes=1)
    # as if the run had been written before these settings were added
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    del cfg["held_offset"]["shift_prior"], cfg["agent"]["self_imitation"]
    (tmp_path / "run" / "config.json").write_text(json.dumps(cfg))
    ck = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    del ck["config"]["held_offset"]["shift_prior"], ck["config"]["agent"]["self_imitation"]
    torch.save(ck, tmp_path / "run" / "checkpoint.pt")
    resumed = train_tavi(None, tmp_path / "run", resume=True, progress=False, max_episodes=1)
    assert resumed.episode == 2 and resumed.config.held_offset.shift_prior == HeldOffsetConfig().shift_prior


def test_tactile_only_policy_without_image_inputs(image_encoder, tmp_path):
    # the paper's "tactile only" baseline: tactile + proprio policy, tactile reward -> no image encoder needed
    cfg = TrainConfig(task="sponge_flipping", steps=10_000, policy_inputs=("tactile", "proprio", "base"),
                      reward_features="tactile", video_every=0, agent=SMALL)
    tr = train_tavi(cfg, tmp_path / "run", progress=False, max_episodes=1)
    assert tr.agent.obs_dim == 45 + 23 + 23


def test_residual_dims_override_the_task_mask(image_encoder, tmp_path):
    tr = train_tavi(_cfg(image_encoder, residual_dims=(16, 17)), tmp_path / "run", progress=False, max_episodes=1)
    assert np.flatnonzero(tr.mask).tolist() == [16, 17]
    assert np.flatnonzero(tr.agent.mask_np).tolist() == [16, 17]
    with pytest.raises(ValueError, match="residual_dims"):
        _cfg(image_encoder, residual_dims=(22,))


def test_finite_horizon_episodes_end_terminal_with_mc_returns(image_encoder, tmp_path):
    agent = DrQv2Config(seed_steps=60, ou_steps=0, batch_size=32, hidden_dim=32, feature_dim=16, noise_hold=20,
                        mc_target=True, actor_zero_init=True, actor_burnin_steps=150, residual_penalty=1.0)
    cfg = TrainConfig(task="peg_insertion", steps=10_000, image_encoder=image_encoder, agent=agent, video_every=0,
                      finite_horizon=True, policy_inputs=("start", "proprio", "base"))
    tr = train_tavi(cfg, tmp_path / "run", progress=False, max_episodes=2)
    T = tr.task.config.episode_length
    b = tr.buffer
    assert b.terminal[:2 * T].sum() == 2 and b.terminal[T - 1] and b.terminal[2 * T - 1]
    # the MC return of an episode's first step is its discounted reward sum
    r = b.reward[:T].astype(np.float64)
    assert b.mc_return[0] == pytest.approx(np.sum(r * 0.99 ** np.arange(T)), rel=1e-4)
    with pytest.raises(ValueError, match="finite_horizon"):
        TrainConfig(task="peg_insertion", image_encoder=image_encoder, agent=DrQv2Config(mc_target=True))


def test_cli_agent_settings_are_typed_and_checked():
    from tavi.cli import _agent_settings

    assert _agent_settings(["noise_hold=20", "mc_target=true", "lr=3e-4"]) == {
        "noise_hold": 20, "mc_target": True, "lr": 3e-4}
    with pytest.raises(SystemExit, match="NAME=VALUE"):
        _agent_settings(["warp_speed=9"])
    with pytest.raises(SystemExit, match="expects a bool"):
        _agent_settings(["mc_target=maybe"])
    with pytest.raises(SystemExit, match="expects an int"):
        _agent_settings(["noise_hold=1.5"])
    from tavi.learner.held_offset import HeldOffsetConfig

    assert _agent_settings(["context=features", "ensemble=3"], HeldOffsetConfig, "--held-offset") == {
        "context": "features", "ensemble": 3}
    with pytest.raises(SystemExit, match="--held-offset expects NAME=VALUE"):
        _agent_settings(["noise_hold=3"], HeldOffsetConfig, "--held-offset")


def test_reach_window_confines_arm_offsets_to_the_grasp(image_encoder, tmp_path):
    cfg = _cfg(image_encoder, arm_offset_window="reach")
    tr = train_tavi(cfg, tmp_path / "run", progress=False, max_episodes=1)
    w = tr.arm_weight
    assert w[0] == 1 and w[-1] == 0 and 0 < np.argmin(w) < len(w)
    T = tr.task.config.episode_length
    late = np.arange(T) >= np.argmin(w)
    # executed arm offsets are zero once the window has closed; finger offsets are not confined
    assert np.all(tr.buffer.action[:T][late][:, 16:22] == 0)
    fingers = [d for d in tr.task.config.residual_dims if d < 16]
    assert np.any(tr.buffer.action[:T][late][:, fingers] != 0)
    with pytest.raises(ValueError, match="arm_offset_window"):
        _cfg(image_encoder, arm_offset_window="sometimes")


def test_training_never_exceeds_the_step_budget(image_encoder, tmp_path):
    """Whole episodes while the next fits: a budget of 2.5 episodes trains 2; less than one is a clear error."""
    T = 95  # peg insertion's episode length
    tr = train_tavi(_cfg(image_encoder, steps=2 * T + T // 2), tmp_path / "run", progress=False)
    assert tr.episode == 2 and tr.global_step == 2 * T
    with pytest.raises(ValueError, match="less than one peg_insertion episode"):
        train_tavi(_cfg(image_encoder, steps=T - 1), tmp_path / "short", progress=False)
