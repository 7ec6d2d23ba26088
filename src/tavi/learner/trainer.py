"""Online TAVI training in simulation: a residual learner on top of open-loop replay, rewarded by OT matching.

One episode:

1. reset at a condition (placement and hidden physics) drawn from the task's training distribution in the
   run's variation regime;
2. at step t the base policy replays the demonstration's action ``a_t`` (its last action past the end); the
   agent adds a masked, scaled offset (:mod:`tavi.learner.residual`);
3. at the end the episode's frames are encoded (the policy's image features are reused), the OT reward is computed
   against the expert demonstration (:mod:`tavi.reward`) and handed to the agent.

The trainer knows nothing of the learner beyond :class:`tavi.learner.agent.Agent`: the agent of ``config.learner``
comes from :mod:`tavi.learner.learners`, and owns its context, buffer and updates.

After each episode a checkpoint with everything needed to continue (the agent's state, every RNG state, the reward
scale, the history) is written atomically, and ``policy.pt`` with what acting needs; ``resume=True`` continues
from the checkpoint exactly.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from ..envs import TaviEnv
from ..envs.dexterous_env import _action_bounds
from ..envs.rollout import ExpertPolicy, run_episode
from ..io import InputError, atomic_file
from ..reward import RewardConfig
from ..reward.ot import ot_rewards
from ..tasks import make_task
from .agent import EpisodeStart, LearnerSetup, RewardScale
from .config import CONFIG_FILE, TrainConfig, relative_to_run, resolve
from .features import FeatureExtractor, physical_std_floors
from .learners import make_agent, policy_state_of
from .residual import ACTION_DIM, ARM_DIMS, compose_action, demo_reach_window, executed_offset

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"
POLICY = "policy.pt"
POLICY_FORMAT, POLICY_VERSION = "tavi-policy", 1


def _load_encoder(path):
    if not path:
        return None
    from ..encoders.encoder import load_encoder

    return load_encoder(path)


def _atomic_torch_save(obj, path: Path) -> None:
    with atomic_file(path) as tmp:
        torch.save(obj, tmp)


def l2_normalise(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-8)


def offset_mask(config: TrainConfig, task) -> np.ndarray:
    """(23,) the run's offset mask: ``residual_dims`` if given, else the task's."""
    if config.residual_dims is not None:
        m = np.zeros(ACTION_DIM)
        m[list(config.residual_dims)] = 1.0
        return m
    return task.config.offset_mask.astype(np.float64)


def action_scale_of(arm_weight: np.ndarray, t: int) -> np.ndarray:
    """(23,) multiplier of the offset mask at step t: the arm dims follow the arm offset window."""
    s = np.ones(ACTION_DIM)
    s[ARM_DIMS] = arm_weight[min(t, len(arm_weight) - 1)]
    return s


def _make_task(config: TrainConfig):
    """The task in the config's variation regime."""
    return make_task(config.task, variation=config.variation)


def check_settings(config: TrainConfig):
    """Checks of the settings against the task that need no env, no demo and no encoder (done before any work);
    returns the task."""
    from .config import OFFLINE_METHODS
    from .learners import check_learner

    if config.method in OFFLINE_METHODS:
        raise InputError(f"method {config.method} is an offline baseline, fitted on the demonstrations with no online "
                         f"training: run it with tavi run --method {config.method}")
    task = _make_task(config)
    if config.steps < task.config.episode_length:
        raise ValueError(f"steps ({config.steps}) is less than one {config.task} episode "
                         f"({task.config.episode_length} env steps): nothing would be trained")
    check_learner(config, offset_mask(config, task))
    return task


def demo_touch(observations: list[dict]) -> np.ndarray:
    """(T,) total normal force (N) of the pads in each observation."""
    return np.array([float(np.clip(np.asarray(o["tactile"])[..., 2], 0, None).sum()) for o in observations])


class TaviTrainer:
    """Holds the environment, the frozen encoders, the expert demonstration, the agent and the reward."""

    def __init__(self, config: TrainConfig, run_dir: str | os.PathLike):
        self.config = c = config
        if c.torch_threads > 0:  # small networks: intra-op threads only add overhead on a CPU
            torch.set_num_threads(c.torch_threads)
        self.run_dir = Path(run_dir)
        c.check_files(self.run_dir)
        self.task = check_settings(c)
        self.env = TaviEnv(self.task, image_size=c.image_size, render_mode="rgb_array")
        self.low, self.high = _action_bounds()
        self.mask = offset_mask(c, self.task)
        self.scale = self.task.config.offset_scale.astype(np.float64)
        self.pivot = self.task.config.rotation_pivot
        image_enc = _load_encoder(resolve(c.image_encoder, self.run_dir) if c.image_encoder else None)
        tactile_enc = _load_encoder(resolve(c.tactile_encoder, self.run_dir) if c.tactile_encoder else None)
        self.features = FeatureExtractor(image_enc, tactile_enc, c.inputs)

        # The expert demonstration: the scripted expert at the nominal placement, recorded at 10 Hz.
        demo = run_episode(self.env, ExpertPolicy(self.task), placement=self.task.config.nominal, seed=c.seed,
                           record=True)
        self.demo_actions = np.asarray(demo.actions)
        obs = demo.observations
        self.arm_weight = demo_reach_window(self.demo_actions, obs) if c.arm_offset_window == "reach" \
            else np.ones(len(self.demo_actions))
        self.expert_image_feats = self.features.image_features(np.stack([o["image"] for o in obs])) \
            if image_enc is not None else None
        demo_blocks = self._blocks_of(obs, self.expert_image_feats)
        self.features.fit(demo_blocks, self.expert_image_feats,
                          floors=physical_std_floors(self.task.config, tactile_encoded=tactile_enc is not None))
        self.expert_reward_feats = self.reward_features_of(obs, self.expert_image_feats)
        self.reward_config = RewardConfig(c.episode_frames, c.expert_frames, c.reward_reg)
        self.reward_scale = RewardScale(c.reward_scale_episodes, self.reward_config.target_sum)
        obs_dim = self.features.vector(demo_blocks).shape[1]
        self.setup = LearnerSetup(obs_dim=obs_dim, mask=self.mask, seed=c.seed, steps=c.steps,
                                  demo_first_image=obs[0]["image"], camera=asdict(self.env.camera),
                                  object_height=self.task.config.object_height,
                                  arm_offset_scale=self.task.config.arm_offset_scale, reward_scale=self.reward_scale,
                                  demo_touch=demo_touch(obs[:len(self.demo_actions)]),
                                  tactile_slice=self._raw_tactile_slice(tactile_enc))
        self.agent = make_agent(c, self.setup)
        self.place_rng = np.random.default_rng(c.seed + 2)  # training conditions (placement, hidden physics)
        self.episode, self.global_step, self.history = 0, 0, []
        self._start_feats = None
        self.examples: dict[str, dict] = {}
        self._writer = None

    # -------------------------------------------------------------------------------------------- features
    def _raw_tactile_slice(self, tactile_enc) -> tuple[int, int] | None:
        """Where the raw per-pad force sums lie in the policy input (None: no tactile input, or an encoder's)."""
        if "tactile" not in self.config.inputs or tactile_enc is not None:
            return None
        sl = self.features.block_slice("tactile")
        return sl.start, sl.stop

    def base_action(self, t: int) -> np.ndarray:
        return self.demo_actions[min(t, len(self.demo_actions) - 1)]

    def action_scale(self, t: int) -> np.ndarray:
        return action_scale_of(self.arm_weight, t)

    def _blocks_of(self, obs: list[dict], image_feats) -> dict[str, np.ndarray]:
        base = np.stack([self.base_action(t) for t in range(len(obs))])
        return self.features.blocks(
            np.stack([o["image"] for o in obs]) if image_feats is None and self.features.image_encoder else None,
            np.stack([o["tactile"] for o in obs]), np.stack([o["hand_joints"] for o in obs]),
            np.stack([o["arm_pose"] for o in obs]), base, image_feats)

    def reward_features_of(self, obs: list[dict], image_feats) -> np.ndarray:
        """(T, D) per-step reward features: L2-normalised image and/or tactile features, concatenated."""
        kinds = self.config.reward.split("+")
        parts = []
        if "image" in kinds:
            parts.append(l2_normalise(image_feats))
        if "tactile" in kinds:
            parts.append(l2_normalise(self.features.tactile_features(np.stack([o["tactile"] for o in obs]))))
        return np.concatenate(parts, axis=-1)

    def policy_vector(self, obs: dict, t: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Policy input for the observation at step ``t`` (step 0 starts an episode), and its image features."""
        vec, img, self._start_feats = self.features.step_vector(obs, self.base_action(t), t, self._start_feats)
        return vec, img

    # -------------------------------------------------------------------------------------------- episodes
    def run_episode(self, train: bool = True, video: bool = False, placement=None, seed: int | None = None,
                    condition=None) -> dict:
        """One episode (training, or evaluation with the agent's mean action when ``train`` is False), at
        ``condition`` (placement and hidden physics), or at ``placement`` with the task's nominal physics, or, with
        neither, at a condition drawn from the training distribution. Returns its summary, with ``frames`` (video)
        and the executed ``actions`` (T, 23)."""
        c, env = self.config, self.env
        if condition is None and placement is None:
            condition = self.task.sample_condition(self.place_rng)
        if seed is None:
            seed = c.seed * 1_000_003 + self.episode
        options = {"condition": condition} if condition is not None else {"placement": placement}
        obs, info = env.reset(seed=seed, options=options)
        placement = env.condition.placement if condition is not None else placement
        physics = env.condition.physics
        vec, img = self.policy_vector(obs, 0)
        self.agent.episode_start(EpisodeStart(obs, vec), train)
        imgs, obs_list, frames, actions = [img], [obs], [], []
        if video:
            frames.append(env.render())
        metrics: dict[str, float] = {}
        for t in range(self.task.config.episode_length):
            scale = self.action_scale(t)
            out = self.agent.act(vec, self.global_step, eval_mode=not train, scale=scale)
            base = self.base_action(t)
            action = compose_action(base, out, self.scale, self.mask, self.low, self.high, self.pivot)
            actions.append(action)
            obs, _, _, truncated, info = env.step(action)
            next_vec, img = self.policy_vector(obs, t + 1)
            imgs.append(img)
            obs_list.append(obs)
            if video:
                frames.append(env.render())
            if train:
                executed = executed_offset(base, action, out, self.scale, self.mask, self.pivot)
                self.agent.observe(vec, executed, next_vec, scale, self.action_scale(t + 1))
                self.global_step += 1
                metrics = self.agent.update(self.global_step) or metrics
            vec = next_vec
            if truncated:
                break
        image_feats = np.stack(imgs) if imgs[0] is not None else None
        raw, rinfo = ot_rewards(self.reward_features_of(obs_list[1:], None if image_feats is None
                                                        else image_feats[1:]),
                                self.expert_reward_feats, self.reward_config, 1.0)
        if train:
            self.reward_scale.observe(float(raw.sum()))
            metrics.update(self.agent.end_episode(raw))
        reward = float(raw.sum()) * self.reward_scale.value
        success = bool(info["success"])
        self.examples["success" if success else "failure"] = {
            "cost": rinfo["cost"].tolist(), "plan": rinfo["plan"].tolist(), "episode": self.episode, "reward": reward}
        return {"episode": self.episode, "step": self.global_step, "reward": reward,
                "success": success, "broken": bool(info.get("broken", False)),
                "placement": [placement.x, placement.y, placement.yaw],
                "physics": None if physics is None else {"mass": float(physics.mass), "friction": float(physics.friction)},
                "frames": frames,
                "actions": np.stack(actions), **{k: float(v) for k, v in metrics.items()}}

    # -------------------------------------------------------------------------------------------- state
    def state_dict(self) -> dict:
        return {"agent": self.agent.state_dict(), "reward_scale": self.reward_scale.state_dict(),
                "features": self.features.state_dict(), "place_rng": self.place_rng.bit_generator.state,
                "episode": self.episode, "global_step": self.global_step, "history": self.history,
                "examples": self.examples, "config": self.config.to_dict()}

    def load_state_dict(self, s: dict, source: str = CHECKPOINT) -> None:
        saved = {k: v for k, v in TrainConfig.from_dict(s["config"], source).to_dict().items() if k != "steps"}
        if saved != {k: v for k, v in self.config.to_dict().items() if k != "steps"}:
            raise ValueError(f"{source}: the checkpoint was written with other settings than config.json")
        self.agent.load_state_dict(s["agent"])
        self.reward_scale.load_state_dict(s["reward_scale"])
        self.features.load_stats(s["features"])
        self.place_rng.bit_generator.state = s["place_rng"]
        self.episode, self.global_step = s["episode"], s["global_step"]
        self.history, self.examples = s["history"], s["examples"]

    def policy_state(self) -> dict:
        """What :func:`tavi.learner.policy.load_policy` needs to act: no env, no buffer, no optimiser."""
        c = self.config
        return {"format": POLICY_FORMAT, "version": POLICY_VERSION, "task": c.task, "image_size": c.image_size,
                "variation": c.variation, "method": c.method, "learner": c.learner,
                "policy_inputs": list(c.inputs), "image_encoder": c.image_encoder,
                "tactile_encoder": c.tactile_encoder, "features": self.features.state_dict(),
                "demo_actions": torch.as_tensor(self.demo_actions), "arm_weight": torch.as_tensor(self.arm_weight),
                "mask": torch.as_tensor(self.mask), "scale": torch.as_tensor(self.scale),
                "pivot": None if self.pivot is None else [float(v) for v in self.pivot],
                "agent": _to_torch(policy_state_of(self.agent))}

    def save(self) -> None:
        _atomic_torch_save(self.state_dict(), self.run_dir / CHECKPOINT)
        _atomic_torch_save(self.policy_state(), self.run_dir / POLICY)

    def writer(self):
        if self._writer is None:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self._writer = SummaryWriter(str(self.run_dir / "tensorboard"))
            except ImportError:  # tensorboard not installed: scalars are still in the checkpoint's history
                self._writer = False
        return self._writer or None

    # -------------------------------------------------------------------------------------------- loop
    def train(self, progress: bool = True, max_episodes: int | None = None) -> dict:
        """Train whole episodes while the next one fits in ``config.steps`` env steps (or ``max_episodes`` more
        episodes, for tests): the budget is never exceeded. A checkpoint is written after every episode, so an
        interruption (Ctrl-C) loses at most the running episode."""
        from tqdm.auto import tqdm

        from ..data.video import write_video

        c = self.config
        t0 = time.perf_counter()
        bar = tqdm(total=c.steps, initial=self.global_step, disable=not progress, desc=f"TAVI {c.task}", unit="step")
        done_here = 0
        episode_steps = self.task.config.episode_length
        try:
            while self.global_step + episode_steps <= c.steps and (max_episodes is None or done_here < max_episodes):
                video = c.video_every > 0 and self.episode % c.video_every == 0
                ep = self.run_episode(train=True, video=video)
                frames = ep.pop("frames")
                ep.pop("actions")
                if video:
                    write_video(frames, self.run_dir / "videos" / f"episode_{self.episode:04d}.mp4")
                self.history.append(ep)
                bar.update(ep["step"] - bar.n)
                bar.set_postfix(episode=self.episode, reward=f"{ep['reward']:.2f}", success=ep["success"])
                w = self.writer()
                if w:
                    for k, v in ep.items():
                        if isinstance(v, (int, float, bool)) and k not in ("episode", "step"):
                            w.add_scalar(f"train/{k}", float(v), ep["step"])
                log.info("episode %d step %d reward %.3f success %s", self.episode, ep["step"], ep["reward"],
                         ep["success"])
                self.episode += 1
                done_here += 1
                self.save()
        finally:
            bar.close()
            if self._writer:
                self._writer.flush()
        return {"episodes": self.episode, "env_steps": self.global_step, "wall_s": time.perf_counter() - t0}


def _to_torch(x):
    """numpy arrays -> tensors, recursively (so that policy.pt loads with ``weights_only=True``)."""
    if isinstance(x, np.ndarray):
        return torch.as_tensor(x)
    if isinstance(x, dict):
        return {k: _to_torch(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(_to_torch(v) for v in x)
    if isinstance(x, np.generic):
        return x.item()
    return x


def read_config(run_dir: str | os.PathLike) -> TrainConfig:
    """The run's ``config.json`` (one-line errors naming the file)."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise InputError(f"{path}: missing (not a TAVI training run directory)")
    try:
        d = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{path}: not valid JSON ({e})") from None
    try:
        return TrainConfig.from_dict(d, str(path))
    except ValueError as e:
        raise InputError(str(e)) from None


def read_checkpoint(path: str | os.PathLike) -> dict:
    """A training checkpoint (one-line errors naming the file: missing, empty, truncated or not a checkpoint)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: missing")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file (not a checkpoint)")
    try:
        s = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001  (a truncated zip, a pickle of garbage, ...)
        raise InputError(f"{path}: not a readable checkpoint ({type(e).__name__})") from None
    need = ("agent", "reward_scale", "features", "place_rng", "episode", "global_step", "history", "config")
    if not isinstance(s, dict) or any(k not in s for k in need):
        raise InputError(f"{path}: not a TAVI training checkpoint (fields missing)")
    return s


def train_tavi(config: TrainConfig | None, run_dir: str | os.PathLike, resume: bool = False, progress: bool = True,
               max_episodes: int | None = None, overwrite: bool = False, steps: int | None = None) -> TaviTrainer:
    """Train (or continue a run) and return the trainer; the run directory holds config.json, checkpoint.pt,
    policy.pt, videos.

    Args:
        config: the settings (None with ``resume``: the run's own config.json).
        resume: continue the run in ``run_dir``; ``steps`` then extends its budget (never below what was trained).
        overwrite: replace an existing run in ``run_dir`` (without it, an existing run is an error).
    """
    from ..io import check_output_dir

    run_dir = Path(run_dir)
    if resume:
        saved = read_config(run_dir)
        ckpt = read_checkpoint(run_dir / CHECKPOINT)
        if config is not None and {k: v for k, v in config.to_dict().items() if k != "steps"} != \
                {k: v for k, v in saved.to_dict().items() if k != "steps"}:
            raise InputError(f"{run_dir / CONFIG_FILE}: --resume continues the run with its own settings; give "
                             "only --steps to extend it")
        config = saved
        if steps is not None:
            if steps < ckpt["global_step"]:
                raise InputError(f"--steps {steps} is less than the {ckpt['global_step']} steps the run in "
                                 f"{run_dir} has already trained")
            config.steps = steps
        trainer = TaviTrainer(config, run_dir)
        trainer.load_state_dict(ckpt, str(run_dir / CHECKPOINT))
        log.info("resumed %s at episode %d, step %d", run_dir, trainer.episode, trainer.global_step)
    else:
        if config is None:
            raise ValueError("train_tavi needs a config unless resume=True")
        if steps is not None:
            config.steps = steps
        config.check_files()
        check_output_dir(run_dir, overwrite=overwrite, flag="--resume to continue it or --overwrite")
        is_run = (run_dir / CONFIG_FILE).exists() or (run_dir / CHECKPOINT).exists()
        if overwrite and run_dir.is_dir() and any(run_dir.iterdir()) and not is_run:
            raise InputError(f"{run_dir}: not a training run directory; --overwrite replaces only a run")
        for name in ("image_encoder", "tactile_encoder"):  # portable: relative to the run directory
            setattr(config, name, relative_to_run(getattr(config, name), run_dir))
        trainer = TaviTrainer(config, run_dir)  # writes nothing: a bad setting leaves the old run in place
        if overwrite and run_dir.exists():
            shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
    with atomic_file(run_dir / CONFIG_FILE) as tmp:
        tmp.write_text(json.dumps(config.to_dict(), indent=2) + "\n")
    trainer.train(progress=progress, max_episodes=max_episodes)
    return trainer
