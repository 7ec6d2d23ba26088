"""Record a demonstration in simulation by running the task's scripted expert, every stream at its own rate.

The recorder hooks into the env's physics loop (:meth:`tavi.envs.TaviEnv.set_substep_hook`, called after every
2 ms substep; the physics are identical with or without it) and uses ``env.data.time`` as the clock, like a real
robot's recorder stamping each sensor message. Default rates (:class:`RecordingRates`):

=============== ======== =============================================================================
stream          rate     source
=============== ======== =============================================================================
image           30 Hz    ``env.camera_image()`` (the observation camera at ``env.image_size``)
tactile         100 Hz   ``env.read_tactile()``, newtons
hand_joints     300 Hz   ``env.read_hand_joints()``
arm_pose        100 Hz   ``env.read_arm_pose()``
hand_commanded  10 Hz    joint part of each executed action, stamped when the action is sent
arm_commanded   10 Hz    palm part of each executed action, stamped when the action is sent
=============== ======== =============================================================================

Sampling rule: stream ticks are at ``k / rate`` from the episode start; each tick is served by the physics substep
nearest to it (ties go to the earlier substep), and the sample is stamped with that substep's actual time, so
timestamps sit on the 2 ms physics grid (e.g. 30 Hz camera frames at 0, 0.034, 0.066, 0.1, ... s). Every stream
samples once right after ``reset`` (t = 0). Rates must not exceed the physics rate (500 Hz).

As in the env's own observations, readings that MuJoCo computes in its forward pass (tactile, the palm pose from
body positions, the rendered camera) reflect the state at the start of the substep, one physics step (2 ms) before
the stamped time; joint angles reflect its end.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass

import numpy as np

from ..envs import TaviEnv
from ..envs.scene import CONTROL_HZ, TIMESTEP, CameraConfig
from ..evaluation.evaluate import run_episode
from ..evaluation.policies import ExpertPolicy, Policy
from ..tasks import ORIGINAL_OBJECT, Placement
from .demo import Demo, Stream

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RecordingRates:
    """Sampling rate of each recorded sensor stream (Hz); commands are recorded when sent (control rate)."""

    camera_hz: float = 30.0
    tactile_hz: float = 100.0
    hand_joints_hz: float = 300.0
    arm_hz: float = 100.0

    def validate(self, timestep: float = TIMESTEP) -> None:
        for name, r in asdict(self).items():
            if not (np.isfinite(r) and 0 < r <= 1.0 / timestep + 1e-9):
                raise ValueError(f"recording rate {name}={r!r} must be in (0, {1.0 / timestep:g}] Hz "
                                 f"(the physics rate)")


class _Sampler:
    """Samples one reading at ticks ``k / rate`` on the substep nearest each tick."""

    def __init__(self, read, rate_hz: float, timestep: float):
        self.read, self.period, self.half = read, 1.0 / rate_hz, 0.5 * timestep
        self.t0 = 0.0
        self.k = 0
        self.data: list[np.ndarray] = []
        self.times: list[float] = []

    def start(self, env: TaviEnv) -> None:
        self.t0 = round(float(env.data.time), 9)
        self.data, self.times, self.k = [self.read(env)], [self.t0], 1

    def maybe_sample(self, env: TaviEnv, t: float) -> None:
        # Nearest substep to the tick: the first substep at or past (tick - half a step), so a tie goes to the
        # earlier substep; 1e-9 s absorbs float error.
        if t >= self.t0 + self.k * self.period - self.half - 1e-9:
            self.data.append(self.read(env))
            self.times.append(t)
            self.k += 1

    def stream(self, units: str, description: str, rate_hz: float) -> Stream:
        return Stream(np.stack(self.data), np.asarray(self.times, dtype=np.float64), units, description, rate_hz)


class _TimedPolicy:
    """Wraps a policy to stamp each action with the env clock at the moment it is sent."""

    def __init__(self, policy: Policy, env: TaviEnv, on_first_act=None, on_act=None):
        self.policy, self.env, self.on_first_act, self.on_act = policy, env, on_first_act, on_act
        self.send_times: list[float] = []

    def reset(self, placement) -> None:
        self.send_times = []
        self.policy.reset(placement)

    def act(self, obs, step: int):
        if not self.send_times and self.on_first_act is not None:
            # after reset, before the first physics substep: the t = 0 samples of every stream
            self.on_first_act(self.env)
        self.send_times.append(round(float(self.env.data.time), 9))
        if self.on_act is not None:
            self.on_act()
        return self.policy.act(obs, step)


def _samplers(rates: RecordingRates, timestep: float) -> dict[str, _Sampler]:
    return {
        "image": _Sampler(lambda e: e.camera_image(), rates.camera_hz, timestep),
        "tactile": _Sampler(lambda e: e.read_tactile(), rates.tactile_hz, timestep),
        "hand_joints": _Sampler(lambda e: e.read_hand_joints(), rates.hand_joints_hz, timestep),
        "arm_pose": _Sampler(lambda e: e.read_arm_pose(), rates.arm_hz, timestep),
    }


_DESCRIPTIONS = {
    "image": ("rgb", "front camera"),
    "tactile": ("N", "15 pads x 4x4 taxels x (x, y, z) force"),
    "hand_joints": ("rad", "measured joint angles"),
    "arm_pose": ("m, quaternion wxyz", "palm pose, world frame"),
}


def record_demo(
    env: TaviEnv,
    placement: Placement | None = None,
    seed: int = 0,
    video: bool = False,
    rates: RecordingRates | None = None,
    policy: Policy | None = None,
    progress: bool = False,
) -> tuple[Demo, list[np.ndarray]]:
    """Run the expert (or ``policy``) once, at the task's nominal placement by default, recording every stream at
    its own rate, and package it as a :class:`Demo`.

    Returns the demonstration and, if ``video``, frames rendered at the control rate for an mp4 (``env`` needs
    ``render_mode="rgb_array"``). ``demo.actions`` are the executed (clipped) targets, (T, 23) float32, sent at
    ``demo.action_timestamps``. ``progress`` shows a bar of the control steps on stderr.
    """
    from .._progress import progress_bar

    rates = rates or RecordingRates()
    timestep = float(env.model.opt.timestep)
    rates.validate(timestep)
    placement = placement or env.config.nominal
    samplers = _samplers(rates, timestep)
    bar = progress_bar(total=env.config.episode_length, desc=f"demo {env.config.name}", unit="step",
                       enabled=progress)
    timed = _TimedPolicy(policy or ExpertPolicy(env.task), env, on_first_act=lambda e: [s.start(e) for s in
                                                                                    samplers.values()],
                         on_act=bar.update)

    def hook(e: TaviEnv) -> None:
        t = round(float(e.data.time), 9)  # a nanosecond clock, free of the float drift of summed substeps
        for s in samplers.values():
            s.maybe_sample(e, t)

    t_wall = time.perf_counter()
    env.set_substep_hook(hook)
    try:
        ep = run_episode(env, timed, placement=placement, seed=seed, record=True, video=video)
    finally:
        env.set_substep_hook(None)
        bar.close()
    actions = np.asarray(ep.actions, dtype=np.float32)
    send_times = np.asarray(timed.send_times, dtype=np.float64)
    streams = {name: s.stream(*_DESCRIPTIONS[name], rate) for (name, s), rate in
               zip(samplers.items(), (rates.camera_hz, rates.tactile_hz, rates.hand_joints_hz, rates.arm_hz))}
    streams["hand_commanded"] = Stream(actions[:, :16].copy(), send_times, "rad", "joint targets, when sent",
                                       float(CONTROL_HZ))
    streams["arm_commanded"] = Stream(actions[:, 16:].copy(), send_times, "m, quaternion wxyz",
                                      "palm targets, when sent", float(CONTROL_HZ))
    actual = env.placement
    cam = CameraConfig()
    demo = Demo(
        task=env.config.name,
        streams=streams,
        actions=actions,
        action_timestamps=send_times.copy(),
        control_hz=float(CONTROL_HZ),
        metadata={
            "placement": [actual.x, actual.y, actual.yaw],
            "requested_placement": [placement.x, placement.y, placement.yaw],
            "seed": seed,
            "success": ep.success,
            "policy": "expert" if policy is None else type(policy).__name__,
            "object": env.task.object_name,
            "image_size": env.image_size,
            "rates_hz": asdict(rates),
            "physics_timestep": timestep,
            "actions": "executed targets (clipped, unit quaternion), sent at the control rate",
        },
        camera={"name": "front", "width": env.image_size, "height": env.image_size, "fovy": cam.fovy,
                "pos": list(cam.pos), "target": list(cam.target)},
    )
    log.info("recorded %s: %d actions, %s samples in %.2f s", demo.task, len(actions),
             {k: len(s) for k, s in streams.items()}, time.perf_counter() - t_wall)
    return demo, ep.frames


#: File names of :func:`record_task_demos`: the expert demonstration first in natural order, then the extras.
EXPERT_FILE, EXTRA_FILE = "demo.h5", "extra_{:02d}.h5"


def task_demo_placements(config, extra: int, seed: int) -> list[Placement]:
    """The nominal placement, then ``extra`` placements drawn from the task's training distribution (generator
    seeded ``seed + 7919``)."""
    rng = np.random.default_rng(seed + 7919)
    return [config.nominal] + [config.train_placements.sample(config.nominal, rng) for _ in range(extra)]


def record_task_demos(task: str, out, extra: int = 0, seed: int = 0, image_size: int = 84, video: bool = True,
                      overwrite: bool = False, progress: bool = False, object: str = ORIGINAL_OBJECT) -> dict:
    """``tavi demo``: the scripted expert's demonstration at the task's nominal placement (``out/demo.h5``, and
    ``out/demo.mp4`` with ``video``), plus ``extra`` demonstrations at placements of the training distribution
    (``out/extra_01.h5`` ...; the image encoder trains on all of them). Episode ``i`` uses seed ``seed + i``; all
    at the task's nominal physics. A non-empty ``out`` needs ``overwrite`` (which replaces these files, not the
    directory). ``object``: which of the task's objects the scene holds (the expert adapted to it; ``tavi run``
    always records on the original). Returns a summary (paths, steps, success, placement, object)."""
    from ..io import check_output_dir, check_output_file
    from .demo import save_demo
    from .video import write_video
    from ..tasks import make_task

    task_obj = make_task(task, object=object)  # an unknown object is refused before anything is checked or written
    out = check_output_dir(out, existing_ok=overwrite)
    names = [EXPERT_FILE] + [EXTRA_FILE.format(i) for i in range(1, extra + 1)]
    for name in names + (["demo.mp4"] if video else []):
        check_output_file(out / name, overwrite=overwrite)
    env = TaviEnv(task_obj, image_size=image_size, render_mode="rgb_array" if video else None)
    rows = []
    try:
        for i, (name, placement) in enumerate(zip(names, task_demo_placements(env.config, extra, seed))):
            demo, frames = record_demo(env, placement=placement, seed=seed + i, video=video and i == 0,
                                       progress=progress and i == 0)
            rows.append({"path": str(save_demo(demo, out / name)), "steps": len(demo),
                         "success": demo.metadata["success"], "placement": demo.metadata["placement"]})
            if i == 0 and video:
                rows[0]["video"] = str(write_video(frames, out / "demo.mp4"))
    finally:
        env.close()
    return {"task": task, "object": object, **rows[0], "demos": rows}
