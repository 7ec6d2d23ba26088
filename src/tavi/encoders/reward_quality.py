"""Offline reward-quality report: how well an encoder's reward ranks trajectories.

Reward of frame t: cos(z_t, z_goal), z_goal the encoder's features of the last frame of the expert demonstration
(what the paper's OT matching against a demonstration whose last frame is repeated reduces to).

Trajectories: the expert demonstration's plan (the scripted expert at the nominal placement, i.e. what the
residual policy starts from) with controlled perturbations — the object shifted by ``shift`` metres in a random
direction from the nominal placement (the plan does not follow it), and a constant offset on the task's residual
action dims (N(0, σ) × the task's offset scale, plus per-step noise of 0.3σ). Both are graded, so rollouts span
successes and failures of graded progress. The hand follows nearly the demonstration's path in every rollout, so
the reward has to see the object, not the hand, to rank them — which is what TAVI's residual RL needs from it.

Task progress per frame (privileged simulator state, never given to an encoder) is the task's own
:meth:`tavi.tasks.Task.progress` (e.g. sponge flipping: how far the sponge stands on its side; peg insertion: how
far the peg has come from its start to its place in the cup).

Metrics per encoder: ``spearman`` — Spearman correlation of per-frame reward with per-frame progress over all
frames of all rollouts; ``spearman_final`` — the same between final reward and final progress (one value per
rollout); ``auroc`` — AUROC of the final reward for success vs failure.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

log = logging.getLogger(__name__)

SHIFTS = (0.0, 0.005, 0.01, 0.02, 0.035)  # m
NOISES = (0.0, 0.15, 0.3, 0.6)  # × offset scale


# ------------------------------------------------------------------------------------------------ statistics
def rankdata(x: np.ndarray) -> np.ndarray:
    """Ranks 1…n, ties get their average rank."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, kind="mergesort")
    ranks = np.empty(len(x))
    xs = x[order]
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and xs[j + 1] == xs[i]:
            j += 1
        ranks[order[i: j + 1]] = 0.5 * (i + j) + 1
        i = j + 1
    return ranks


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation (NaN if either input is constant or has fewer than 3 values)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) != len(b):
        raise ValueError("spearman: inputs differ in length")
    if len(a) < 3:
        return float("nan")
    ra, rb = rankdata(a), rankdata(b)
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve of ``scores`` for boolean ``labels`` (Mann–Whitney; NaN if one class is empty)."""
    s, y = np.asarray(scores, float), np.asarray(labels, bool)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    r = rankdata(s)
    return float((r[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def cosine_reward(features: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """(N, D) features, (D,) goal features → (N,) cosine similarity."""
    f = features / np.maximum(np.linalg.norm(features, axis=1, keepdims=True), 1e-8)
    g = goal / max(float(np.linalg.norm(goal)), 1e-8)
    return f @ g


# ------------------------------------------------------------------------------------------------ rollouts
class PerturbedExpert:
    """The scripted expert planning for the placement ``belief`` (whatever the object's real placement), plus a
    constant residual offset ``offset`` (23,) and per-step Gaussian noise of std ``step_noise`` (23,)."""

    name = "perturbed_expert"

    def __init__(self, task, belief, offset: np.ndarray, step_noise: np.ndarray, seed: int):
        from ..evaluation import ExpertPolicy

        self.inner = ExpertPolicy(task)
        self.belief = belief
        self.offset, self.step_noise = offset, step_noise
        self.rng = np.random.default_rng(seed)

    def reset(self, placement) -> None:
        self.inner.reset(self.belief)

    def act(self, obs: dict, step: int) -> np.ndarray:
        a = self.inner.act(obs, step) + self.offset + self.step_noise * self.rng.standard_normal(23)
        return a


@dataclass
class Rollouts:
    """Perturbed expert rollouts: frames of all rollouts concatenated.

    images (N, H, W, 3) uint8; progress (N,); rollout (N,) index of each frame's rollout; success (R,) bool;
    shift (R,) m; noise (R,) × offset scale; goal_image (H, W, 3) the expert demo's last frame.
    """

    images: np.ndarray
    progress: np.ndarray
    rollout: np.ndarray
    success: np.ndarray
    shift: np.ndarray
    noise: np.ndarray
    goal_image: np.ndarray

    def save(self, path: str | Path) -> Path:
        from ..io import atomic_file

        path = Path(path)
        with atomic_file(path) as tmp, open(tmp, "wb") as fh:  # a killed run leaves no half-written cache
            np.savez_compressed(fh, **self.__dict__)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "Rollouts":
        try:
            with np.load(path) as z:
                return cls(**{k: z[k] for k in cls.__dataclass_fields__})
        except (OSError, ValueError, KeyError, EOFError) as e:
            raise ValueError(f"{path}: not a readable rollouts file ({type(e).__name__}: {e})") from None

    def final_index(self) -> np.ndarray:
        """(R,) index of each rollout's last frame."""
        return np.array([np.flatnonzero(self.rollout == r)[-1] for r in range(len(self.success))])


def collect_rollouts(task: str, n_rollouts: int = 30, seed: int = 1000, image_size: int = 84,
                     progress: bool = True) -> Rollouts:
    """Roll out the perturbed demonstration plan ``n_rollouts`` times: one rollout per cell of the shift × noise
    grid (20 cells) first, then cells drawn at random."""
    from ..envs import TaviEnv
    from ..evaluation import ExpertPolicy, run_episode
    from ..tasks import Placement

    env = TaviEnv(task, image_size=image_size)
    cfg = env.config
    goal = run_episode(env, ExpertPolicy(env.task), placement=cfg.nominal, seed=0, record=True).observations[-1]["image"]
    rng = np.random.default_rng(seed)
    grid = [(s, n) for s in SHIFTS for n in NOISES]
    mask, scale = cfg.offset_mask, cfg.offset_scale
    imgs, prog, roll, succ, shifts, noises = [], [], [], [], [], []
    for r in tqdm(range(n_rollouts), desc=f"{task} rollouts", disable=not progress, leave=False):
        shift, noise = grid[(r + int(rng.integers(len(grid)))) % len(grid)] if r >= len(grid) else grid[r]
        offset = mask * scale * noise * rng.standard_normal(23)
        pol = PerturbedExpert(env.task, cfg.nominal, offset, 0.3 * noise * mask * scale, seed=seed + r)
        angle = rng.uniform(0, 2 * np.pi)
        placement = Placement(cfg.nominal.x + shift * np.cos(angle), cfg.nominal.y + shift * np.sin(angle),
                              cfg.nominal.yaw)
        obs, info = env.reset(seed=seed + r, options={"placement": placement})
        pol.reset(info["placement"])
        prog_fn = env.task.progress(env.model, env.data)
        frames, p = [obs["image"]], [prog_fn()]
        for t in range(cfg.episode_length):
            obs, _, _, truncated, info = env.step(pol.act(obs, t))
            frames.append(obs["image"])
            p.append(prog_fn())
            if truncated:
                break
        imgs += frames
        prog += p
        roll += [r] * len(frames)
        succ.append(bool(info["success"]))
        shifts.append(shift)
        noises.append(noise)
    env.close()
    out = Rollouts(np.stack(imgs), np.asarray(prog, np.float32), np.asarray(roll, np.int64), np.asarray(succ),
                   np.asarray(shifts), np.asarray(noises), goal)
    log.info("%s: %d rollouts, %d successes", task, n_rollouts, int(out.success.sum()))
    return out


# ------------------------------------------------------------------------------------------------ features
def file_digest(path: str | Path) -> str:
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


def array_digest(x: np.ndarray) -> str:
    return hashlib.sha1(np.ascontiguousarray(x).tobytes()).hexdigest()[:16]


def cached_features(encoder, key: str, x: np.ndarray, cache_dir: str | Path | None) -> np.ndarray:
    """``encoder.encode(x)``, computed once per (``key``, data) and cached as ``cache_dir/<key>_<data hash>.npy``.

    ``key`` must identify the encoder's weights (e.g. :func:`file_digest` of its file).
    """
    if cache_dir is None:
        return encoder.encode(x)
    from ..io import atomic_file

    path = Path(cache_dir) / f"{key}_{array_digest(x)}.npy"
    if path.is_file():
        try:
            return np.load(path)
        except (OSError, ValueError, EOFError):
            log.warning("%s: unreadable feature cache, recomputing", path)
    f = encoder.encode(x)
    with atomic_file(path) as tmp, open(tmp, "wb") as fh:
        np.save(fh, f)
    return f


def reward_quality(encoder, rollouts: Rollouts, key: str | None = None,
                   cache_dir: str | Path | None = None) -> dict[str, float]:
    """Metrics of one encoder on the rollouts (see module docstring)."""
    if key is None:
        cache_dir = None
    feats = cached_features(encoder, key or "", rollouts.images, cache_dir)
    goal = encoder.encode(rollouts.goal_image[None])[0]
    reward = cosine_reward(feats, goal)
    fin = rollouts.final_index()
    return {
        "spearman": spearman(reward, rollouts.progress),
        "spearman_final": spearman(reward[fin], rollouts.progress[fin]),
        "auroc": auroc(reward[fin], rollouts.success),
        "rollouts": int(len(fin)),
        "successes": int(rollouts.success.sum()),
    }


class PixelEncoder:
    """Reference row: the raw image as the feature vector, (N, H, W, 3) uint8 → (N, 3HW) in [0, 1]."""

    modality = "image"
    config = {"loss": "pixels"}

    def encode(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        return x.reshape(len(x), -1).astype(np.float32) / 255.0


def plot_report(rows: list[dict], path: str | Path, title: str = "") -> Path | None:
    """Bar chart of spearman / spearman_final / auroc per encoder. Returns None if matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.warning("matplotlib not installed: no plot written")
        return None
    names = [r["encoder"] for r in rows]
    keys = ("spearman", "spearman_final", "auroc")
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(rows) + 2), 3.5))
    w = 0.8 / len(keys)
    for i, k in enumerate(keys):
        ax.bar(np.arange(len(rows)) + (i - 1) * w, [r[k] for r in rows], w, label=k)
    ax.set_xticks(np.arange(len(rows)), names, rotation=20)
    ax.axhline(0.5, color="grey", lw=0.5, ls="--")
    ax.set_ylim(-0.2, 1.0)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
