"""Online TAVI training in simulation: residual DrQ-v2 on top of open-loop replay, rewarded by OT matching.

One episode:

1. reset at a placement drawn from the task's training distribution;
2. at step t the base policy replays the demonstration's action ``a_t`` (its last action past the end); the
   actor adds a masked, scaled offset (:mod:`tavi.learner.residual`);
3. at the end the episode's frames are encoded (the policy's image features are reused), the OT reward is computed
   against the expert demonstration (:mod:`tavi.reward`) and written to the transitions, and the episode enters the
   replay buffer;
4. the learner updates on the buffer every step once ``seed_steps`` env steps have been taken (DrQ-v2), or refits
   on the episodes so far after each episode (``learner="held_offset"``, :mod:`tavi.learner.held_offset`).

After each episode a checkpoint with everything needed to continue (networks, optimisers, replay buffer, every
RNG state, the reward scale, the history) is written atomically; ``resume=True`` continues from it exactly.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch

from ..io import atomic_file
from ..envs import TaviEnv
from ..envs.dexterous_env import _action_bounds
from ..evaluation import ExpertPolicy, run_episode
from ..reward import OTRewarder, RewardConfig
from ..tasks import DEFAULT_TASK, TASK_NAMES, make_task
from .drqv2 import DrQv2Agent, DrQv2Config
from .features import POLICY_INPUTS, FeatureExtractor
from .held_offset import ARM_XY_DIMS, HeldOffsetAgent, HeldOffsetConfig, image_change_moments
from .replay import ReplayBuffer
from .residual import compose_action, demo_reach_window, executed_offset

log = logging.getLogger(__name__)

REWARD_FEATURES = ("image", "tactile", "image+tactile")
ARM_OFFSET_WINDOWS = ("episode", "reach")
#: "drqv2": the paper's per-step learner; "held_offset": one offset per episode from the first frame, held
#: (tavi.learner.held_offset; beyond the paper).
LEARNERS = ("drqv2", "held_offset")
CHECKPOINT = "checkpoint.pt"


def check_learner_inputs(learner: str, held_offset: HeldOffsetConfig, policy_inputs) -> None:
    """The learner's needs from the policy inputs (a clear error otherwise)."""
    if learner not in LEARNERS:
        raise ValueError(f"learner must be one of {LEARNERS}, got {learner!r}")
    if learner == "held_offset" and held_offset.context == "features" and not {"image", "start"} & set(policy_inputs):
        raise ValueError("the held_offset learner with context 'features' picks its offset from the first frame's "
                         "image features: policy inputs must include image or start")


@dataclass
class TrainConfig:
    """Settings of one online training run (saved as ``config.json`` in the run directory)."""

    task: str = DEFAULT_TASK
    steps: int = 10_000
    seed: int = 0
    image_encoder: str | None = None
    tactile_encoder: str | None = None
    policy_inputs: tuple[str, ...] = POLICY_INPUTS
    reward_features: str = "image"
    episode_frames: int | None = 10
    expert_frames: int | None = 1
    reward_reg: float = 0.05
    image_size: int = 84
    video_every: int = 25
    residual_dims: tuple[int, ...] | None = None  # override of the task's offset mask (ablations)
    # The task ends with the episode (it is judged on its last frames), so the last transition is terminal: no
    # bootstrapping past it. False treats the time limit as a truncation, as DrQ-v2 does on DMC.
    finite_horizon: bool = False
    # Where the arm offsets apply: "episode" (every step, as in the paper) or "reach" (the demonstration's reach
    # and grasp, up to where it lifts what it touched, then fading out: see tavi.learner.residual.reach_window).
    arm_offset_window: str = "episode"
    torch_threads: int = 1
    learner: str = "drqv2"
    agent: DrQv2Config = field(default_factory=DrQv2Config)
    held_offset: HeldOffsetConfig = field(default_factory=HeldOffsetConfig)

    def __post_init__(self):
        if self.task not in TASK_NAMES:
            raise ValueError(f"unknown task {self.task!r}; known tasks: {', '.join(TASK_NAMES)}")
        if self.reward_features not in REWARD_FEATURES:
            raise ValueError(f"reward_features must be one of {REWARD_FEATURES}, got {self.reward_features!r}")
        if "image" in (set(self.policy_inputs) | set(self.reward_features.split("+"))) and not self.image_encoder:
            raise ValueError("an image encoder (path) is required for image policy inputs or an image reward")
        for p in (self.image_encoder, self.tactile_encoder):
            if p and not Path(p).is_file():
                raise ValueError(f"encoder file not found: {p}")
        if self.steps < 1:
            raise ValueError(f"steps must be positive, got {self.steps}")
        self.policy_inputs = tuple(self.policy_inputs)
        check_learner_inputs(self.learner, self.held_offset, self.policy_inputs)
        if self.arm_offset_window not in ARM_OFFSET_WINDOWS:
            raise ValueError(f"arm_offset_window must be one of {ARM_OFFSET_WINDOWS}, got {self.arm_offset_window!r}")
        if (self.agent.mc_target or self.agent.self_imitation > 0) and not self.finite_horizon:
            raise ValueError("agent.mc_target and agent.self_imitation need finite_horizon=True (Monte-Carlo "
                             "returns of truncated episodes are not returns of the task)")
        if self.residual_dims is not None:
            self.residual_dims = tuple(int(d) for d in self.residual_dims)
            if not self.residual_dims or any(not 0 <= d < 22 for d in self.residual_dims):
                raise ValueError(f"residual_dims must be action dims in [0, 22), got {self.residual_dims}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["policy_inputs"] = list(self.policy_inputs)
        d["residual_dims"] = None if self.residual_dims is None else list(self.residual_dims)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        d = dict(d)
        ho = dict(d.get("held_offset", {}))
        if "seed_relative" in ho:  # runs saved before relative_box replaced it (seeds only; off by default)
            if ho.pop("seed_relative"):
                raise ValueError("held_offset.seed_relative was replaced by held_offset.relative_box (which confines "
                                 "the chosen offsets too): set relative_box instead")
            ho.setdefault("relative_box", 0.0)  # they searched the whole box
            d["held_offset"] = ho
        for key, sub in (("agent", DrQv2Config), ("held_offset", HeldOffsetConfig)):
            unknown = set(d.get(key, {})) - {f.name for f in fields(sub)}
            if unknown:
                raise ValueError(f"unknown {key} settings: {sorted(unknown)}")
            d[key] = sub(**d.get(key, {}))
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown training settings: {sorted(unknown)}")
        return cls(**d)


def _load_encoder(path: str | None):
    if not path:
        return None
    from ..encoders.encoder import load_encoder

    return load_encoder(path)


def _atomic_torch_save(obj, path: Path) -> None:
    with atomic_file(path) as tmp:
        torch.save(obj, tmp)


def _l2(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-8)


class TaviTrainer:
    """Holds the environment, the frozen encoders, the expert demonstration, the learner and the buffer."""

    def __init__(self, config: TrainConfig, run_dir: str | os.PathLike):
        self.config = c = config
        # Small networks: intra-op threads only add overhead on CPU, and on a busy 2-core machine two threads were
        # measured 17x slower per update than one (87 ms vs 5 ms).
        if c.torch_threads > 0:
            torch.set_num_threads(c.torch_threads)
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.task = make_task(c.task)
        if c.steps < self.task.config.episode_length:
            raise ValueError(f"steps ({c.steps}) is less than one {c.task} episode "
                             f"({self.task.config.episode_length} env steps): nothing would be trained")
        self.env = TaviEnv(self.task, image_size=c.image_size, render_mode="rgb_array")
        self.low, self.high = _action_bounds()
        self.mask = self.task.config.offset_mask.astype(np.float64)
        if c.residual_dims is not None:
            self.mask = np.zeros(23)
            self.mask[list(c.residual_dims)] = 1.0
        elif c.learner == "held_offset":
            # A finger offset held for the whole episode is not what the fingers need: by default this learner
            # moves only the arm dims of the task's mask.
            self.mask[:16] = 0.0
            if not self.mask.any():
                raise ValueError(f"task {c.task} has no arm dims in its residual mask; give residual_dims for the "
                                 "held_offset learner")
        if c.learner == "held_offset" and c.held_offset.context == "table_change" \
                and not self.mask[list(ARM_XY_DIMS)].any():
            raise ValueError("the held_offset learner's table_change context moves the wrist's x and y (dims 16 and "
                             "17); the offset mask has neither")
        self.scale = self.task.config.offset_scale.astype(np.float64)
        self.pivot = self.task.config.rotation_pivot
        image_enc, tactile_enc = _load_encoder(c.image_encoder), _load_encoder(c.tactile_encoder)
        self.features = FeatureExtractor(image_enc, tactile_enc, c.policy_inputs)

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
        self.features.fit(demo_blocks, self.expert_image_feats)
        self.rewarder = OTRewarder(self.reward_features_of(obs, self.expert_image_feats),
                                   RewardConfig(c.episode_frames, c.expert_frames, c.reward_reg))
        obs_dim = self.features.vector(demo_blocks).shape[1]
        if c.learner == "held_offset":
            self.agent = HeldOffsetAgent(obs_dim, 23, c.held_offset, mask=self.mask, seed=c.seed)
            self._context_block = self.features.block_slice("start" if "start" in c.policy_inputs else "image")
            self.demo_first_image = obs[0]["image"]
        else:
            self.agent = DrQv2Agent(obs_dim, 23, c.agent, mask=self.mask, seed=c.seed)
        self.buffer = ReplayBuffer(obs_dim, 23, min(c.agent.buffer_size, c.steps + 1000), c.agent.nstep,
                                   c.agent.discount)
        self.rng = np.random.default_rng(c.seed + 1)  # replay sampling
        self.place_rng = np.random.default_rng(c.seed + 2)  # training placements
        self.episode, self.global_step, self.history = 0, 0, []
        self._start_feats = None
        self.examples: dict[str, dict] = {}
        self._writer = None

    # -------------------------------------------------------------------------------------------- features
    def base_action(self, t: int) -> np.ndarray:
        return self.demo_actions[min(t, len(self.demo_actions) - 1)]

    def action_scale(self, t: int) -> np.ndarray:
        """(23,) multiplier of the offset mask at step t: the arm dims follow ``arm_offset_window``."""
        s = np.ones(23)
        s[16:22] = self.arm_weight[min(t, len(self.arm_weight) - 1)]
        return s

    def _blocks_of(self, obs: list[dict], image_feats) -> dict[str, np.ndarray]:
        base = np.stack([self.base_action(t) for t in range(len(obs))])
        return self.features.blocks(
            np.stack([o["image"] for o in obs]) if image_feats is None and self.features.image_encoder else None,
            np.stack([o["tactile"] for o in obs]), np.stack([o["hand_joints"] for o in obs]),
            np.stack([o["arm_pose"] for o in obs]), base, image_feats)

    def reward_features_of(self, obs: list[dict], image_feats) -> np.ndarray:
        kinds = self.config.reward_features.split("+")
        parts = []
        if "image" in kinds:
            parts.append(_l2(image_feats))
        if "tactile" in kinds:
            parts.append(_l2(self.features.tactile_features(np.stack([o["tactile"] for o in obs]))))
        return np.concatenate(parts, axis=-1)

    def policy_vector(self, obs: dict, t: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Policy input for the observation at step ``t`` (step 0 starts an episode), and its image features."""
        img = self.features.image_features(obs["image"][None]) if self.features.image_encoder is not None else None
        if t == 0:
            self._start_feats = img
        blk = self.features.blocks(None, obs["tactile"][None], obs["hand_joints"][None], obs["arm_pose"][None],
                                   self.base_action(t)[None], img, self._start_feats)
        vec = self.features.vector(blk)[0]
        if t == 0 and isinstance(self.agent, HeldOffsetAgent):
            self.agent.set_context(self.episode_context(obs, vec))
        return vec, (img[0] if img is not None else None)

    def episode_context(self, obs: dict, vec: np.ndarray) -> np.ndarray:
        """The held-offset learner's context of an episode from its first observation and policy input."""
        ho = self.config.held_offset
        if ho.context == "image_change":
            return image_change_moments(obs["image"], self.demo_first_image, ho.change_threshold)[:ho.change_moments]
        if ho.context == "table_change":
            m = image_change_moments(obs["image"], self.demo_first_image, ho.change_threshold)
            if m[2] <= 0:  # nothing changed
                return np.full(2, np.nan)
            xy = self.env.camera.backproject(m[0], m[1], self.task.config.object_height)  # its calibration
            return 2.0 * xy / self.task.config.arm_offset_scale
        return vec[self._context_block]

    # -------------------------------------------------------------------------------------------- episodes
    def run_episode(self, train: bool = True, video: bool = False) -> dict:
        c, env = self.config, self.env
        placement = self.task.sample_placement(self.place_rng)
        obs, info = env.reset(seed=c.seed * 1_000_003 + self.episode, options={"placement": placement})
        self.agent.episode_start()
        vec, img = self.policy_vector(obs, 0)
        vecs, imgs, offsets, obs_list, frames = [vec], [img], [], [obs], []
        scales = [self.action_scale(0)]
        if video:
            frames.append(env.render())
        metrics: dict[str, float] = {}
        for t in range(self.task.config.episode_length):
            out = self.agent.act(vec, self.global_step, eval_mode=not train, scale=scales[-1])
            base = self.base_action(t)
            action = compose_action(base, out, self.scale, self.mask, self.low, self.high, self.pivot)
            offsets.append(executed_offset(base, action, out, self.scale, self.mask, self.pivot))
            obs, _, _, truncated, info = env.step(action)
            vec, img = self.policy_vector(obs, t + 1)
            vecs.append(vec)
            scales.append(self.action_scale(t + 1))
            imgs.append(img)
            obs_list.append(obs)
            if video:
                frames.append(env.render())
            if train:
                self.global_step += 1
                if self.agent.per_step_updates and self.global_step >= c.agent.seed_steps \
                        and len(self.buffer) >= c.agent.batch_size:
                    metrics = self.agent.update(self.buffer.sample(c.agent.batch_size, self.rng),
                                                self.global_step) or metrics
            if truncated:
                break
        image_feats = np.stack(imgs) if imgs[0] is not None else None
        rewards, rinfo = self.rewarder(self.reward_features_of(obs_list[1:], image_feats[1:] if image_feats is not None
                                                               else None))
        if train:
            self.buffer.add_episode(np.stack(vecs), np.stack(offsets), rewards, terminated=c.finite_horizon,
                                   act_scale=np.stack(scales))
            metrics.update(self.agent.end_episode(float(rewards.sum())))
        success = bool(info["success"])
        key = "success" if success else "failure"
        self.examples[key] = {"cost": rinfo["cost"].tolist(), "plan": rinfo["plan"].tolist(),
                              "episode": self.episode, "reward": float(rewards.sum())}
        return {"episode": self.episode, "step": self.global_step, "reward": float(rewards.sum()),
                "success": success, "placement": [placement.x, placement.y, placement.yaw],
                "frames": frames, **{k: float(v) for k, v in metrics.items()}}

    # -------------------------------------------------------------------------------------------- state
    def state_dict(self) -> dict:
        return {"agent": self.agent.state_dict(), "buffer": self.buffer.state_dict(),
                "rewarder": self.rewarder.state_dict(), "features": self.features.state_dict(),
                "rng": self.rng.bit_generator.state, "place_rng": self.place_rng.bit_generator.state,
                "episode": self.episode, "global_step": self.global_step, "history": self.history,
                "examples": self.examples, "config": self.config.to_dict()}

    def load_state_dict(self, s: dict) -> None:
        # settings added since the checkpoint was written take their defaults
        if TrainConfig.from_dict(s["config"]).to_dict() != self.config.to_dict():
            raise ValueError(f"{self.run_dir / CHECKPOINT}: the checkpoint was written with other settings; "
                             "resume with the run's own config.json")
        self.agent.load_state_dict(s["agent"])
        self.buffer.load_state_dict(s["buffer"])
        self.rewarder.load_state_dict(s["rewarder"])
        self.features.load_stats(s["features"])
        self.rng.bit_generator.state = s["rng"]
        self.place_rng.bit_generator.state = s["place_rng"]
        self.episode, self.global_step = s["episode"], s["global_step"]
        self.history, self.examples = s["history"], s["examples"]

    def save(self) -> None:
        _atomic_torch_save(self.state_dict(), self.run_dir / CHECKPOINT)

    def writer(self):
        if self._writer is None:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self._writer = SummaryWriter(str(self.run_dir / "tensorboard"))
            except ImportError:  # tensorboard not installed: scalars are still in history.json
                self._writer = False
        return self._writer or None

    # -------------------------------------------------------------------------------------------- loop
    def train(self, progress: bool = True, max_episodes: int | None = None) -> dict:
        """Train whole episodes while the next one fits in ``config.steps`` env steps (or ``max_episodes`` more
        episodes, for tests): the budget is never exceeded (10 000 steps: 105 episodes of 95 steps)."""
        from tqdm.auto import tqdm

        from ..data.video import write_video

        c = self.config
        t0 = time.perf_counter()
        bar = tqdm(total=c.steps, initial=self.global_step, disable=not progress, desc=f"TAVI {c.task}", unit="step")
        done_here = 0
        episode_steps = self.task.config.episode_length
        while self.global_step + episode_steps <= c.steps and (max_episodes is None or done_here < max_episodes):
            video = c.video_every > 0 and self.episode % c.video_every == 0
            ep = self.run_episode(train=True, video=video)
            frames = ep.pop("frames")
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
        bar.close()
        if self._writer:
            self._writer.flush()
        return {"episodes": self.episode, "env_steps": self.global_step, "wall_s": time.perf_counter() - t0}


def train_tavi(config: TrainConfig, run_dir: str | os.PathLike, resume: bool = False, progress: bool = True,
               max_episodes: int | None = None) -> TaviTrainer:
    """Train (or continue a run) and return the trainer; the run directory holds config, checkpoint, videos."""
    run_dir = Path(run_dir)
    ckpt = run_dir / CHECKPOINT
    if resume:
        if not ckpt.is_file():
            raise ValueError(f"cannot resume: {ckpt} does not exist")
        saved = json.loads((run_dir / "config.json").read_text())
        config = TrainConfig.from_dict(saved)
    trainer = TaviTrainer(config, run_dir)
    if resume:
        trainer.load_state_dict(torch.load(ckpt, weights_only=False))
        log.info("resumed %s at episode %d, step %d", run_dir, trainer.episode, trainer.global_step)
    else:
        from ..pipeline import write_json

        write_json(config.to_dict(), run_dir / "config.json")
    trainer.train(progress=progress, max_episodes=max_episodes)
    return trainer
