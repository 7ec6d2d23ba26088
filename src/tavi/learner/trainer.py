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

The env comes from :func:`tavi.envs.make_env`: the simulated robot in this process, or a robot server
(``config.robot``, ``tcp://HOST:PORT``), always through the safety layer; scene resets and success labels are
automatic or asked of the operator (``config.reset`` / ``config.success``). A robot that stops answering
(:class:`~tavi.envs.robot.RobotError`, e.g. :class:`~tavi.envs.robot.RobotTimeout`) stops the run with a
:class:`RobotStopped` error; the checkpoint holds every episode completed before it. Every training episode is also
saved as a tavi-demo file ``episodes/NNNNNN.h5`` (``config.save_episodes``).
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

from ..envs import make_env
from ..envs.dexterous_env import _action_bounds
from ..data.training import base_actions, config_path, observations
from ..envs.robot import RobotError
from ..io import InputError, atomic_file
from ..reward import RewardConfig
from ..reward.ot import ot_rewards
from ..tasks import make_task
from .agent import EpisodeStart, LearnerSetup, RewardScale
from .config import CONFIG_FILE, RUN_ONLY, TrainConfig, relative_to_run, resolve
from .features import FeatureExtractor, physical_std_floors
from .learners import make_agent, policy_state_of
from .residual import ACTION_DIM, ARM_DIMS, TOUCH_THRESHOLD, compose_action, demo_reach_window, executed_offset

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"
DEMO_FILE = "demo.h5"
POLICY = "policy.pt"
EPISODES = "episodes"
POLICY_FORMAT, POLICY_VERSION = "tavi-policy", 1


class RobotStopped(RobotError):
    """The robot failed during training (e.g. its server stopped answering); the run is checkpointed after its last
    complete episode and continues with ``tavi train --out DIR --resume``."""


def episode_path(run_dir: str | os.PathLike, episode: int) -> Path:
    """The tavi-demo file of training episode ``episode`` (0-based): ``run_dir/episodes/NNNNNN.h5``."""
    return Path(run_dir) / EPISODES / f"{episode:06d}.h5"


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
    """The task in the config's variation regime, with the config's object."""
    return make_task(config.task, variation=config.variation, object=config.object)


def check_settings(config: TrainConfig):
    """Checks of the settings against the task that need no demo and no encoder (done before any work), and that a
    ``robot`` server answers and fits; returns the task."""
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
    if config.robot is not None:  # a robot server that is not there, or serves another task, fails now
        from ..envs.robot import RobotTimeout

        try:
            make_env(task, image_size=config.image_size, robot=config.robot, reset=config.reset,
                     success=config.success, timeout=config.robot_timeout).close()
        except RobotTimeout as e:
            raise InputError(f"--robot {config.robot}: no robot answers there ({e})") from None
    return task


def demo_touch(observations: list[dict]) -> np.ndarray:
    """(T,) total normal force (N) of the pads in each observation."""
    return np.array([float(np.clip(np.asarray(o["tactile"])[..., 2], 0, None).sum()) for o in observations])


def first_touch(actions: np.ndarray, observations: list[dict], threshold: float = TOUCH_THRESHOLD) -> int | None:
    """The first control step whose action is followed by more than ``threshold`` N of total pad normal force (a
    touch, as :func:`~tavi.learner.residual.reach_window` counts one), or None if the pads never feel that much."""
    touched = np.flatnonzero(demo_touch(observations[1:len(actions) + 1]) > threshold)
    return int(touched[0]) if len(touched) else None


def demo_wrist_pairs(expert_actions: np.ndarray, expert_obs: list[dict], others, arm_offset_scale: float
                     ) -> tuple[np.ndarray, np.ndarray] | None:
    """(first images (N, H, W, 3), wrist offsets (N, 2) in actor units) of the demonstrations ``others`` (aligned
    demos): each one's wrist x, y target at its :func:`first_touch` less the expert demonstration's at its own.
    A demonstration that never touches is left out; None without any (or when the expert's never touches)."""
    k0 = first_touch(expert_actions, expert_obs)
    if not others or k0 is None:
        return None
    images, offsets = [], []
    for d in others:
        acts, obs = base_actions(d), observations(d)
        k = first_touch(acts, obs)
        if k is not None:
            images.append(obs[0]["image"])
            offsets.append((acts[k, 16:18] - expert_actions[k0, 16:18]) / arm_offset_scale)
    return (np.stack(images), np.stack(offsets)) if images else None


class TaviTrainer:
    """Holds the environment, the frozen encoders, the expert demonstration, the agent and the reward."""

    def __init__(self, config: TrainConfig, run_dir: str | os.PathLike):
        self.config = c = config
        if c.torch_threads > 0:  # small networks: intra-op threads only add overhead on a CPU
            torch.set_num_threads(c.torch_threads)
        self.run_dir = Path(run_dir)
        c.check_files(self.run_dir)
        self.task = check_settings(c)
        # The expert demonstration, from config.demo (its first demonstration), 10 Hz aligned and checked against
        # the task before anything else: the base actions, the reward's expert frames and the normalisation
        # statistics all come from it.
        demo, others = self._demos()
        self.env = make_env(self.task, image_size=c.image_size, robot=c.robot, reset=c.reset, success=c.success,
                            timeout=c.robot_timeout, camera_shift=c.camera_shift, camera_seed=c.seed)
        self.low, self.high = _action_bounds()
        self.mask = offset_mask(c, self.task)
        self.scale = self.task.config.offset_scale.astype(np.float64)
        self.pivot = self.task.config.rotation_pivot
        image_enc = _load_encoder(resolve(c.image_encoder, self.run_dir) if c.image_encoder else None)
        tactile_enc = _load_encoder(resolve(c.tactile_encoder, self.run_dir) if c.tactile_encoder else None)
        self.features = FeatureExtractor(image_enc, tactile_enc, c.inputs)

        self.demo_actions = base_actions(demo)
        obs = observations(demo)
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
                                  tactile_slice=self._raw_tactile_slice(tactile_enc),
                                  tactile_stats=self._raw_tactile_stats(tactile_enc),
                                  grip_direction=getattr(self.task, "grip_direction", None),
                                  demo_wrist=demo_wrist_pairs(self.demo_actions, obs, others,
                                                              self.task.config.arm_offset_scale))
        self.agent = make_agent(c, self.setup)
        self.place_rng = np.random.default_rng(c.seed + 2)  # training conditions (placement, hidden physics)
        self.episode, self.global_step, self.history = 0, 0, []
        self._start_feats = None
        self.examples: dict[str, dict] = {}
        self._writer = None

    def _demos(self):
        """(the expert demonstration, the others): the first demonstration of ``config.demo`` and the rest, each
        checked against the task; without ``config.demo``, the scripted expert's, recorded now exactly as ``tavi
        demo`` records it (kept in ``recorded_demo``, which :func:`train_tavi` saves as the run's ``demo.h5``), and
        no others."""
        from ..data.training import DemoRequirements, check_demo_fits, demo_from_memory, load_training_demos

        c = self.config
        req = DemoRequirements.of_task(self.task, c.image_size)
        self.recorded_demo = None
        if c.demo:
            demos = load_training_demos(resolve(c.demo, self.run_dir), req)
            return demos[0], demos[1:]
        from ..data.record import record_demo
        from ..envs import TaviEnv

        # on the task's original object, whatever object the run trains on (paper §IV-F)
        env = TaviEnv(make_task(c.task, variation=c.variation), image_size=c.image_size)
        try:
            self.recorded_demo, _ = record_demo(env, seed=c.seed)
        finally:
            env.close()
        demo = demo_from_memory(self.recorded_demo)
        check_demo_fits(demo, req)
        return demo, []

    # -------------------------------------------------------------------------------------------- features
    def _raw_tactile_slice(self, tactile_enc) -> tuple[int, int] | None:
        """Where the raw per-pad force sums lie in the policy input (None: no tactile input, or an encoder's)."""
        if "tactile" not in self.config.inputs or tactile_enc is not None:
            return None
        sl = self.features.block_slice("tactile")
        return sl.start, sl.stop

    def _raw_tactile_stats(self, tactile_enc) -> tuple[np.ndarray, np.ndarray] | None:
        """The (mean, std) normalisation of that raw tactile block, or None."""
        if self._raw_tactile_slice(tactile_enc) is None:
            return None
        mean, std = self.features.stats["tactile"]
        return np.asarray(mean, np.float64), np.asarray(std, np.float64)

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
        neither, at a condition drawn from the training distribution. Returns its summary, with ``frames`` (video),
        the composed ``actions`` (T, 23), and ``record``: the episode's ``observations`` (T + 1 dicts), the
        ``executed`` targets (T, 23, after the safety layer), the ``seed`` and the ``safety`` record."""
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
        imgs, obs_list, frames, actions, sent = [img], [obs], [], [], []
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
            sent.append(env.target)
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
                "frames": frames, "actions": np.stack(actions),
                "record": {"observations": obs_list, "executed": np.stack(sent), "seed": seed,
                           "requested_placement": env.requested_placement, "placement": env.placement,
                           "safety": info.get("safety"), "physics": physics},
                **{k: float(v) for k, v in metrics.items()}}

    # -------------------------------------------------------------------------------------------- state
    def state_dict(self) -> dict:
        return {"agent": self.agent.state_dict(), "reward_scale": self.reward_scale.state_dict(),
                "features": self.features.state_dict(), "place_rng": self.place_rng.bit_generator.state,
                "episode": self.episode, "global_step": self.global_step, "history": self.history,
                "examples": self.examples, "config": self.config.to_dict()}

    def load_state_dict(self, s: dict, source: str = CHECKPOINT) -> None:
        if TrainConfig.from_dict(s["config"], source).trained_settings() != self.config.trained_settings():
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
                "variation": c.variation, "object": c.object, "camera_shift": c.camera_shift, "method": c.method,
                "learner": c.learner,
                "policy_inputs": list(c.inputs), "image_encoder": c.image_encoder,
                "tactile_encoder": c.tactile_encoder, "features": self.features.state_dict(),
                "demo_actions": torch.as_tensor(self.demo_actions), "arm_weight": torch.as_tensor(self.arm_weight),
                "mask": torch.as_tensor(self.mask), "scale": torch.as_tensor(self.scale),
                "pivot": None if self.pivot is None else [float(v) for v in self.pivot],
                "agent": _to_torch(policy_state_of(self.agent))}

    def save(self) -> None:
        _atomic_torch_save(self.state_dict(), self.run_dir / CHECKPOINT)
        _atomic_torch_save(self.policy_state(), self.run_dir / POLICY)

    def episode_demo(self, ep: dict, record: dict):
        """A training episode as a :class:`tavi.data.Demo` (every stream at the control rate, on the episode's
        clock: observation k at k / control_hz s, action k sent then)."""
        from ..data.demo import Demo, Stream

        obs = record["observations"]
        hz = float(self.env.robot.info.control_hz)
        t_obs = np.arange(len(obs)) / hz
        acts = np.asarray(record["executed"], dtype=np.float32)
        t_act = t_obs[:len(acts)].copy()
        streams = {k: Stream(np.stack([o[k] for o in obs]), t_obs, units, desc, hz) for k, units, desc in (
            ("image", "rgb", "task camera"), ("tactile", "N", "taxel forces"),
            ("hand_joints", "rad", "measured joint angles"), ("arm_pose", "m, quaternion wxyz", "palm pose"))}
        streams["hand_commanded"] = Stream(acts[:, :16].copy(), t_act, "rad", "joint targets, when sent", hz)
        streams["arm_commanded"] = Stream(acts[:, 16:].copy(), t_act, "m, quaternion wxyz", "palm targets, when sent",
                                          hz)
        info = self.env.robot.info
        req, act = record["requested_placement"], record["placement"]
        meta = {"episode": ep["episode"], "step": ep["step"], "seed": record["seed"], "success": ep["success"],
                "broken": ep["broken"], "reward": ep["reward"], "placement": [act.x, act.y, act.yaw],
                "requested_placement": [req.x, req.y, req.yaw],
                "physics": None if record["physics"] is None else asdict(record["physics"]),
                "policy": f"tavi training ({self.config.method}, learner {self.config.learner})",
                "image_size": self.config.image_size, "safety": record["safety"],
                "actions": "executed targets (after the safety layer), sent at the control rate"}
        camera = {"name": "front", **(asdict(self.env.camera) if self.env.camera is not None else
                                      {"width": self.config.image_size, "height": self.config.image_size})}
        camera.update(width=self.config.image_size, height=self.config.image_size)
        return Demo(task=self.task.config.name, streams=streams, actions=acts, action_timestamps=t_act,
                    robot=info.name, source="sim" if info.name.startswith("sim:") else "real", control_hz=hz,
                    metadata=_plain(meta), camera=_plain(camera))

    def save_episode(self, ep: dict, record: dict) -> Path | None:
        """Write the episode's tavi-demo file (atomically); an episode that does not fit the format (e.g. a
        non-finite reading that stopped it) is logged and skipped."""
        from ..data.demo import DemoFormatError, save_demo

        path = episode_path(self.run_dir, ep["episode"])
        if path.exists():  # left by a run stopped between this file and its checkpoint: the episode is run again
            log.info("%s: replaced (the episode was not in the checkpoint)", path)
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            return save_demo(self.episode_demo(ep, record), path)
        except DemoFormatError as e:
            log.warning("episode %d not saved as a demo: %s", ep["episode"], e)
            return None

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
        interruption (Ctrl-C) loses at most the running episode. A robot failure (:class:`RobotError`, e.g. its
        server stopped answering) raises :class:`RobotStopped` after closing the env: the checkpoint then holds
        every completed episode, and nothing of the interrupted one."""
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
                step0 = self.global_step
                try:
                    ep = self.run_episode(train=True, video=video)
                except RobotError as e:
                    self.env.close()
                    if (self.run_dir / CHECKPOINT).exists():
                        then = (f"the run in {self.run_dir} is checkpointed after {self.episode} complete episodes "
                                f"({step0} env steps): continue with tavi train --out {self.run_dir} --resume")
                    else:
                        then = (f"no episode of the run in {self.run_dir} was completed, so nothing is lost: start "
                                "it again with --overwrite")
                    raise RobotStopped(f"{e}; training stopped in episode {self.episode}, {then}") from e
                frames = ep.pop("frames")
                ep.pop("actions")
                record = ep.pop("record")
                if c.save_episodes:
                    self.save_episode(ep, record)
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


def _plain(x):
    """JSON-ready values (numpy scalars and arrays, tuples, infinities as None)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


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
               max_episodes: int | None = None, overwrite: bool = False, steps: int | None = None,
               run_options: dict | None = None) -> TaviTrainer:
    """Train (or continue a run) and return the trainer; the run directory holds config.json, checkpoint.pt,
    policy.pt, episodes/, videos.

    Args:
        config: the settings (None with ``resume``: the run's own config.json).
        resume: continue the run in ``run_dir``; ``steps`` then extends its budget (never below what was trained).
        overwrite: replace an existing run in ``run_dir`` (without it, an existing run is an error).
        run_options: with ``resume``, new values of the :data:`~tavi.learner.config.RUN_ONLY` settings other than
            ``steps`` (``robot``, ``reset``, ``success``, ``robot_timeout``, ``save_episodes``), e.g. the address
            of a robot server started again elsewhere.
    Raises:
        RobotStopped: the robot failed; the run is checkpointed after its last complete episode.
    """
    from ..io import check_output_dir

    run_dir = Path(run_dir)
    if resume:
        saved = read_config(run_dir)
        ckpt = read_checkpoint(run_dir / CHECKPOINT)
        if config is not None and config.trained_settings() != saved.trained_settings():
            raise InputError(f"{run_dir / CONFIG_FILE}: --resume continues the run with its own settings; give "
                             f"only --steps to extend it (or {', '.join(RUN_ONLY[1:])})")
        config = saved
        bad = set(run_options or {}) - set(RUN_ONLY[1:])
        if bad:
            raise ValueError(f"run_options: not settings that --resume may change: {sorted(bad)}")
        if run_options:
            try:
                config = TrainConfig.from_dict({**config.to_dict(), **run_options}, "--resume")
            except ValueError as e:
                raise InputError(str(e)) from None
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
        if config.demo:
            if overwrite:  # replacing the run must not delete its input
                from ..io import check_not_input

                check_not_input(run_dir, [config.demo], "run directory")
            config.demo = config_path(config.demo, run_dir)
        trainer = TaviTrainer(config, run_dir)  # writes nothing: a bad setting leaves the old run in place
        if overwrite and run_dir.exists():
            shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        if trainer.recorded_demo is not None:  # the run's own demonstration: from now on the file is the source
            from ..data.demo import save_demo

            save_demo(trainer.recorded_demo, run_dir / DEMO_FILE)
            config.demo = DEMO_FILE
    with atomic_file(run_dir / CONFIG_FILE) as tmp:
        tmp.write_text(json.dumps(config.to_dict(), indent=2) + "\n")
    trainer.train(progress=progress, max_episodes=max_episodes)
    return trainer
