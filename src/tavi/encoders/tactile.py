"""Tactile representations and the tactile play-data collector.

Representations of one reading (15, 4, 4, 3) newtons (pad order of :mod:`tavi.robot.tactile`):

* ``image`` — the whole-hand tactile image (as in T-Dex): one all-zero pad is put in front of the 15, so that the
  16 pads fill a 4×4 grid; column c is finger c (thumb, index, middle, ring), row r the pad from the palm outwards
  (the thumb has no proximal pad, which is the padding). Each cell is the pad's 4×4 taxels (rows along the pad's x,
  palm → tip). Output (3, 16, 16), channels = force axes (x, y, z).
* ``stack`` — per-pad stack: (45, 4, 4), channel 3·p + a = pad p, axis a.
* ``raw`` — the flat 720-d vector.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

log = logging.getLogger(__name__)

TACTILE_REPRS = ("image", "stack", "raw")
REPR_SHAPES: dict[str, tuple[int, ...]] = {"image": (3, 16, 16), "stack": (45, 4, 4), "raw": (720,)}


def tactile_image(x: np.ndarray) -> np.ndarray:
    """(..., 15, 4, 4, 3) → (..., 3, 16, 16) whole-hand tactile image (see module docstring)."""
    x = np.asarray(x, dtype=np.float32)
    lead = x.shape[:-4]
    padded = np.concatenate([np.zeros(lead + (1, 4, 4, 3), np.float32), x], axis=-4)  # (..., 16, 4, 4, 3)
    grid = padded.reshape(lead + (4, 4, 4, 4, 3))  # (..., finger c, pad r, i, j, axis)
    # (..., c, r, i, j, axis) → (..., axis, r, i, c, j) → (..., 3, 16, 16)
    img = np.einsum("...crija->...aricj", grid)
    return np.ascontiguousarray(img.reshape(lead + (3, 16, 16)))


def pad_stack(x: np.ndarray) -> np.ndarray:
    """(..., 15, 4, 4, 3) → (..., 45, 4, 4): channel 3·pad + axis."""
    x = np.asarray(x, dtype=np.float32)
    lead = x.shape[:-4]
    return np.ascontiguousarray(np.moveaxis(x, -1, -3).reshape(lead + (45, 4, 4)))


def raw_vector(x: np.ndarray) -> np.ndarray:
    """(..., 15, 4, 4, 3) → (..., 720)."""
    x = np.asarray(x, dtype=np.float32)
    return x.reshape(x.shape[:-4] + (720,))


def tactile_representation(x: np.ndarray, kind: str) -> np.ndarray:
    """Apply the named representation (``image``, ``stack`` or ``raw``) to readings (..., 15, 4, 4, 3)."""
    x = np.asarray(x)
    if x.shape[-4:] != (15, 4, 4, 3):
        raise ValueError(f"tactile readings must end in (15, 4, 4, 3), got {x.shape}")
    if kind == "image":
        return tactile_image(x)
    if kind == "stack":
        return pad_stack(x)
    if kind == "raw":
        return raw_vector(x)
    raise ValueError(f"unknown tactile representation {kind!r}; known: {', '.join(TACTILE_REPRS)}")


def axis_scale(readings: np.ndarray, floor: float = 1e-3) -> np.ndarray:
    """Per-axis (x, y, z) RMS force (N) over the contact taxels of ``readings`` (N, 15, 4, 4, 3), used to normalise."""
    r = np.asarray(readings, dtype=np.float32).reshape(-1, 3)
    touched = r[np.abs(r).sum(1) > 1e-6]
    if len(touched) == 0:
        return np.ones(3, np.float32)
    return np.maximum(np.sqrt((touched ** 2).mean(0)), floor).astype(np.float32)


# ------------------------------------------------------------------------------------------------ play data
@dataclass
class PlayData:
    """Tactile play data: ``tactile`` (N, 15, 4, 4, 3) N, and ``episode`` (N,) index of the episode of each frame."""

    tactile: np.ndarray
    episode: np.ndarray

    @property
    def contact_fraction(self) -> float:
        """Fraction of frames in which any taxel reads more than 0.01 N."""
        return float((np.abs(self.tactile).reshape(len(self.tactile), -1).max(1) > 0.01).mean())


class PlayPolicy:
    """Scripted random play near the task objects: a sequence of primitives (grasp, poke, press).

    Each primitive picks a random time τ of the expert's plan for the episode's placement at which the plan's palm
    is within 1 cm of its lowest point (the hand is at the object), perturbs that target, moves 2 cm above it (1 step),
    descends (2 steps), then holds for 4 steps while closing the joints by 0–0.06 rad and pressing 0–3 mm more
    each step:

    * grasp: hand joints blended from the plan's towards random joint targets, palm moved by N(0, 1.5 cm) in x, y;
    * poke: one random finger flexed to a random closure, the others at home, palm lowered by 0–1 cm;
    * press: the plan's hand, palm lowered by 0.5–2 cm.
    """

    name = "play"

    def __init__(self, task, seed: int = 0):
        from ..robot import allegro

        self.task = task
        self.rng = np.random.default_rng(seed)
        self.low, self.high = allegro.JOINT_LOW, allegro.JOINT_HIGH
        self._queue: list[np.ndarray] = []
        self._last: np.ndarray | None = None

    def reset(self, placement) -> None:
        self.plan = self.task.expert(placement)
        times = np.linspace(0.0, float(self.plan.times[-1]), 80)
        z = np.array([self.plan.action(t)[18] for t in times])
        self._low_times = times[z <= z.min() + 0.01]  # the plan's palm is at the object: grasp/contact phase
        self._queue = []
        self._last = None

    def _primitive(self) -> list[np.ndarray]:
        rng, cfg = self.rng, self.task.config
        target = self.plan.action(float(rng.choice(self._low_times))).copy()
        kind = rng.choice(["grasp", "poke", "press"])
        rand_joints = rng.uniform(self.low, self.high)
        if kind == "grasp":
            w = rng.uniform(0.0, 0.6)
            target[:16] = (1 - w) * target[:16] + w * rand_joints
            target[16:18] += rng.normal(0, 0.015, 2)
        elif kind == "poke":
            f = int(rng.integers(4))
            target[:16] = np.asarray(cfg.home_joints)
            target[4 * f: 4 * f + 4] = rand_joints[4 * f: 4 * f + 4]
            target[18] -= rng.uniform(0.0, 0.01)
        else:
            target[18] -= rng.uniform(0.005, 0.02)
        above = target.copy()
        above[18] += 0.02
        steps = [above, 0.5 * (above + target), target]
        for _ in range(4):  # hold and squeeze / press a little more each step
            nxt = steps[-1].copy()
            nxt[:16] = np.clip(nxt[:16] + rng.uniform(0.0, 0.06, 16), self.low, self.high)
            nxt[18] -= rng.uniform(0.0, 0.003)
            steps.append(nxt)
        return steps

    def act(self, obs: dict, step: int) -> np.ndarray:
        if not self._queue:
            self._queue = self._primitive()
        a = self._queue.pop(0)
        a[19:] /= np.linalg.norm(a[19:])
        self._last = a
        return a.copy()


def collect_play_data(task: str, episodes: int = 40, steps_per_episode: int = 42, seed: int = 0,
                      progress: bool = True) -> PlayData:
    """Run ``episodes`` scripted play episodes of ``steps_per_episode`` steps at random training placements and
    keep every tactile reading (images are not rendered)."""
    from ..envs import TaviEnv

    if episodes < 1 or steps_per_episode < 1:
        raise ValueError("episodes and steps_per_episode must be at least 1")
    env = TaviEnv(task, render_image=False)
    policy = PlayPolicy(env.task, seed=seed)
    rng = np.random.default_rng(seed)
    out, ep_idx = [], []
    for e in tqdm(range(episodes), desc=f"{task} play", disable=not progress, leave=False):
        placement = env.config.train_placements.sample(env.config.nominal, rng)
        obs, info = env.reset(seed=seed * 100003 + e, options={"placement": placement})
        policy.reset(info["placement"])
        for t in range(steps_per_episode):
            obs, *_ = env.step(policy.act(obs, t))
            out.append(obs["tactile"])
            ep_idx.append(e)
    env.close()
    data = PlayData(np.stack(out).astype(np.float32), np.asarray(ep_idx, np.int64))
    log.info("play data %s: %d frames, %.0f%% with contact", task, len(data.tactile), 100 * data.contact_fraction)
    return data


def contact_probe(features: np.ndarray, play: PlayData, test_fraction: float = 0.3, k: int = 5,
                  threshold: float = 0.01) -> dict[str, float]:
    """How well ``features`` (N, D) of the play frames tell which pads are touched: k-NN (cosine) on whole held-out
    episodes (the last ``test_fraction`` of them), label = the set of pads whose largest normal force exceeds
    ``threshold`` N.

    Returns ``contact_set_acc`` (all 15 pads right), ``pad_acc`` (per pad), and ``majority_set_acc`` (always
    predicting "no contact").
    """
    f = np.asarray(features, dtype=np.float64)
    touched = np.abs(play.tactile[..., 2]).reshape(len(f), 15, -1).max(-1) > threshold  # (N, 15)
    eps = np.unique(play.episode)
    n_test = max(1, int(round(test_fraction * len(eps))))
    te = np.isin(play.episode, eps[-n_test:])
    tr = ~te
    if tr.sum() < k or te.sum() == 0:
        raise ValueError("contact_probe needs more play episodes")
    f = f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-8)
    nn_idx = np.argsort(-(f[te] @ f[tr].T), axis=1)[:, :k]
    pred = touched[tr][nn_idx].mean(1) > 0.5
    truth = touched[te]
    return {"contact_set_acc": float((pred == truth).all(1).mean()), "pad_acc": float((pred == truth).mean()),
            "majority_set_acc": float((~truth).all(1).mean())}
