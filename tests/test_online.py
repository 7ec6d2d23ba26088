import json
import shutil

import numpy as np
import pytest
import torch

from tavi.envs.rollout import run_episode
from tavi.learner.config import TrainConfig
from tavi.learner.drqv2 import DrQv2Config
from tavi.learner.held_offset import HeldOffsetConfig
from tavi.learner.touch_offset import TouchOffsetConfig
from tavi.learner.policy import load_policy
from tavi.learner.trainer import train_tavi

SMALL = DrQv2Config(seed_steps=60, ou_steps=60, batch_size=32, hidden_dim=32, feature_dim=16)
HELD = HeldOffsetConfig(seed_episodes=1, candidates=256)
TOUCH = TouchOffsetConfig(seed_episodes=1, candidates=256)


def _cfg(enc, **kw):
    kw = {"video_every": 0, "steps": 10_000, "learner": "drqv2", "drqv2": SMALL, "held_offset": HELD,
          "touch_offset": TOUCH, **kw}
    return TrainConfig(task="peg_insertion", image_encoder=enc, **kw)


@pytest.mark.slow
def test_smoke_training_run_writes_a_loadable_run(image_encoder, tmp_path):
    tr = train_tavi(_cfg(image_encoder, video_every=1), tmp_path / "run", progress=False, max_episodes=2)
    T = tr.task.config.episode_length
    assert tr.episode == 2 and tr.global_step == 2 * T
    assert len(tr.agent.buffer) == 2 * T  # the DrQ-v2 agent's own buffer
    for f in ("checkpoint.pt", "policy.pt", "config.json", "videos/episode_0000.mp4"):
        assert (tmp_path / "run" / f).stat().st_size > 0
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    assert cfg["task"] == "peg_insertion" and cfg["learner"] == "drqv2" and cfg["method"] == "tavi"
    assert not cfg["image_encoder"].startswith("/")  # stored relative to the run directory
    # rewards: the first episode's sum to -10 (the scale of episode 1 alone, until more episodes come)
    assert tr.history[0]["reward"] == pytest.approx(-10.0)
    assert tr.reward_scale.returns and not tr.reward_scale.frozen
    import tavi

    assert tavi.load_policy is load_policy  # the public API
    policy = tavi.load_policy(tmp_path / "run")
    obs = tr.env.reset(seed=0)[0]
    a = policy.act(obs, 0)
    assert a.shape == (23,) and np.isfinite(a).all()


@pytest.mark.slow
@pytest.mark.parametrize("learner", ["drqv2", "held_offset", "two_level", "held_touch"])
def test_loaded_policy_reproduces_the_trainers_evaluation_actions(image_encoder, tmp_path, learner):
    tr = train_tavi(_cfg(image_encoder, learner=learner), tmp_path / "run", progress=False, max_episodes=2)
    policy = load_policy(tmp_path / "run")  # policy.pt and the encoder only
    for k, placement in enumerate(tr.task.config.eval_placements[:2]):
        want = tr.run_episode(train=False, placement=placement, seed=k)["actions"]
        got = np.stack(run_episode(tr.env, policy, placement=placement, seed=k, record=True).actions)
        np.testing.assert_array_equal(got, want)
    assert np.abs(want - tr.demo_actions[:len(want)]).max() > 0  # the learner's offsets are in there


@pytest.mark.slow
def test_run_directories_are_portable(image_encoder, tmp_path):
    """A run trained in one place, moved with its encoder, loads and resumes from another working directory."""
    a = tmp_path / "a"
    (a / "encoders").mkdir(parents=True)
    shutil.copy(image_encoder, a / "encoders" / "image.pt")
    tr = train_tavi(_cfg(str(a / "encoders" / "image.pt")), a / "run", progress=False, max_episodes=1)
    placement = tr.task.config.eval_placements[0]
    want = tr.run_episode(train=False, placement=placement, seed=0)["actions"]
    shutil.move(a, tmp_path / "b")
    policy = load_policy(tmp_path / "b" / "run")
    got = np.stack(run_episode(tr.env, policy, placement=placement, seed=0, record=True).actions)
    np.testing.assert_array_equal(got, want)
    resumed = train_tavi(None, tmp_path / "b" / "run", resume=True, progress=False, max_episodes=1)
    assert resumed.episode == 2


@pytest.mark.slow
@pytest.mark.parametrize("learner", ["drqv2", "two_level"])
def test_resume_continues_exactly(image_encoder, tmp_path, learner):
    full = train_tavi(_cfg(image_encoder, learner=learner), tmp_path / "full", progress=False, max_episodes=3)
    part = train_tavi(_cfg(image_encoder, learner=learner), tmp_path / "part", progress=False, max_episodes=2)
    del part  # the "killed" run
    resumed = train_tavi(None, tmp_path / "part", resume=True, progress=False, max_episodes=1)
    assert resumed.episode == 3 and resumed.global_step == full.global_step
    assert [h["reward"] for h in resumed.history] == pytest.approx([h["reward"] for h in full.history])
    drq = (lambda tr: tr.agent) if learner == "drqv2" else (lambda tr: tr.agent.parts["drqv2"])
    for p, q in zip(drq(full).actor.parameters(), drq(resumed).actor.parameters()):
        torch.testing.assert_close(p, q)


def test_two_level_agent_acts_with_both_parts(image_encoder, tmp_path):
    """The held offset moves the arm, DrQ-v2 the fingers: each part changes the composed action, on its own dims."""
    tr = train_tavi(_cfg(image_encoder, learner="two_level"), tmp_path / "run", progress=False, max_episodes=2)
    parts = tr.agent.parts
    assert set(parts) == {"held_offset", "drqv2"}
    assert not np.any((parts["held_offset"].mask > 0) & (parts["drqv2"].mask > 0))
    assert np.flatnonzero(parts["held_offset"].mask).min() >= 16 and np.flatnonzero(parts["drqv2"].mask).max() < 16
    from tavi.learner.agent import EpisodeStart
    from tavi.learner.residual import compose_action

    obs = tr.env.reset(seed=0, options={"placement": tr.task.config.eval_placements[3]})[0]
    vec, _ = tr.policy_vector(obs, 0)
    tr.agent.episode_start(EpisodeStart(obs, vec), False)
    outs = tr.agent.part_actions(vec, 0, eval_mode=True, scale=tr.action_scale(0))
    both = tr.agent.act(vec, 0, eval_mode=True, scale=tr.action_scale(0))
    compose = lambda out: compose_action(tr.base_action(0), out, tr.scale, tr.mask, tr.low, tr.high, tr.pivot)  # noqa
    full = compose(both)
    for name, out in outs.items():
        without = compose(both - out)
        assert np.abs(full - without).max() > 1e-6, f"the {name} part does not change the action"
    assert len(parts["drqv2"].buffer) == 2 * tr.task.config.episode_length and len(parts["held_offset"].returns) == 2


def test_bad_settings_are_clear(image_encoder, tmp_path):
    with pytest.raises(ValueError, match="unknown task"):
        TrainConfig(task="juggling", image_encoder=image_encoder)
    with pytest.raises(ValueError, match="image encoder"):
        train_tavi(TrainConfig(task="peg_insertion"), tmp_path / "x")
    with pytest.raises(ValueError, match="not found"):
        train_tavi(TrainConfig(task="peg_insertion", image_encoder=str(tmp_path / "missing.pt")), tmp_path / "x")
    with pytest.raises(ValueError, match="reward_features"):
        TrainConfig(task="peg_insertion", image_encoder=image_encoder, reward_features="sound")
    with pytest.raises(ValueError, match="config.json: missing"):
        train_tavi(None, tmp_path / "nothing", resume=True)
    with pytest.raises(ValueError, match="policy.pt: missing"):
        load_policy(tmp_path)
    good = _cfg(image_encoder).to_dict()
    with pytest.raises(ValueError, match="unknown or removed held_offset settings.*kernal"):
        TrainConfig.from_dict({**good, "held_offset": {"kernal": "shift"}})
    with pytest.raises(ValueError, match="unknown or removed drqv2 settings.*noise_hold"):
        TrainConfig.from_dict({**good, "drqv2": {"noise_hold": 5}})
    with pytest.raises(ValueError, match="unknown or removed training settings.*finite_horizon"):
        TrainConfig.from_dict({**good, "finite_horizon": True})
    for bad, msg in (({"seed": -1}, "seed"), ({"steps": 0}, "steps"), ({"learner": "ppo"}, "learner"),
                     ({"method": "vision"}, "method"), ({"variation": "some"}, "variation"),
                     ({"episode_frames": 0}, "episode_frames")):
        with pytest.raises(ValueError, match=msg):
            TrainConfig(task="peg_insertion", **bad)


def test_tactile_only_method_needs_no_image_encoder(tmp_path):
    # the paper's "tactile only" baseline: tactile + proprio policy, tactile reward -> no image encoder needed
    cfg = TrainConfig(task="sponge_flipping", steps=10_000, method="tactile_only", learner="drqv2", video_every=0,
                      drqv2=SMALL)
    tr = train_tavi(cfg, tmp_path / "run", progress=False, max_episodes=1)
    assert tr.agent.obs_dim == 45 + 23 + 23
    assert tr.expert_reward_feats.shape[1] == 45  # the reward matches tactile features only
    with pytest.raises(ValueError, match="no image policy input"):
        TrainConfig(task="sponge_flipping", method="tactile_only", policy_inputs=("image", "proprio"))


def test_avi_removes_every_tactile_input(image_encoder, tmp_path):
    """Method avi: the actor's input has no tactile block, and perturbing the tactile observation does not change the
    action (tavi's does)."""
    sizes, changed = {}, {}
    for method in ("tavi", "avi"):
        tr = train_tavi(_cfg(image_encoder, method=method), tmp_path / method, progress=False, max_episodes=1)
        sizes[method] = tr.agent.actor.trunk[0].in_features
        policy = load_policy(tmp_path / method)
        obs = tr.env.reset(seed=0, options={"placement": tr.task.config.eval_placements[0]})[0]
        policy.reset(None)
        a = policy.act(obs, 0)
        touched = {**obs, "tactile": obs["tactile"] + np.random.default_rng(0).uniform(0, 3, obs["tactile"].shape)}
        policy.reset(None)
        changed[method] = np.abs(policy.act(touched, 0) - a).max()
    assert sizes["tavi"] - sizes["avi"] == 45  # the per-pad force block
    assert changed["avi"] == 0 and changed["tavi"] > 0
    with pytest.raises(ValueError, match="no tactile policy input"):
        TrainConfig(task="peg_insertion", method="avi", policy_inputs=("image", "tactile"))


def test_image_tactile_reward_concatenates_features(image_encoder, tmp_path):
    tr = train_tavi(_cfg(image_encoder, method="image_tactile_reward"), tmp_path / "run", progress=False,
                    max_episodes=1)
    assert tr.expert_reward_feats.shape[1] == 16 + 45
    assert tr.config.reward == "image+tactile"


def test_residual_dims_override_the_task_mask(image_encoder, tmp_path):
    tr = train_tavi(_cfg(image_encoder, residual_dims=(16, 17)), tmp_path / "run", progress=False, max_episodes=1)
    assert np.flatnonzero(tr.mask).tolist() == [16, 17]
    assert np.flatnonzero(tr.agent.mask).tolist() == [16, 17]
    with pytest.raises(ValueError, match="residual_dims"):
        _cfg(image_encoder, residual_dims=(22,))


def test_reach_window_confines_arm_offsets_to_the_grasp(image_encoder, tmp_path):
    tr = train_tavi(_cfg(image_encoder, arm_offset_window="reach"), tmp_path / "run", progress=False, max_episodes=1)
    w = tr.arm_weight
    assert w[0] == 1 and w[-1] == 0 and 0 < np.argmin(w) < len(w)
    T = tr.task.config.episode_length
    late = np.arange(T) >= np.argmin(w)
    act = tr.agent.buffer.action[:T]
    # executed arm offsets are zero once the window has closed; finger offsets are not confined
    assert np.all(act[late][:, 16:22] == 0)
    fingers = [d for d in tr.task.config.residual_dims if d < 16]
    assert np.any(act[late][:, fingers] != 0)
    with pytest.raises(ValueError, match="arm_offset_window"):
        _cfg(image_encoder, arm_offset_window="sometimes")


def test_training_never_exceeds_the_step_budget(image_encoder, tmp_path):
    """Whole episodes while the next fits: a budget of 2.5 episodes trains 2; less than one is a clear error."""
    T = 95  # peg insertion's episode length
    tr = train_tavi(_cfg(image_encoder, steps=2 * T + T // 2), tmp_path / "run", progress=False)
    assert tr.episode == 2 and tr.global_step == 2 * T
    with pytest.raises(ValueError, match="less than one peg_insertion episode"):
        train_tavi(_cfg(image_encoder, steps=T - 1), tmp_path / "short", progress=False)
    assert not (tmp_path / "short").exists()


def test_avi_with_the_held_offset_learner_is_refused():
    """The held-offset learner acts from the first image only: avi would equal tavi, so it is an error."""
    with pytest.raises(ValueError, match="held_offset learner uses no policy input"):
        TrainConfig(task="peg_insertion", method="avi", learner="held_offset")
    TrainConfig(task="peg_insertion", method="avi", learner="two_level")


@pytest.mark.slow
def test_training_episodes_meet_the_hidden_physics_of_the_regime(image_encoder, tmp_path):
    """Training draws whole conditions (placement and hidden physics), as evaluation does: a learner that must adapt
    its grip sees the masses it is evaluated on."""
    tr = train_tavi(_cfg(image_encoder), tmp_path / "run", progress=False, max_episodes=3)
    masses = [h["physics"]["mass"] for h in tr.history]
    assert len(set(masses)) == 3 and all(0.03 <= m <= 0.4 for m in masses)
    assert all(isinstance(h["broken"], bool) for h in tr.history)
