"""T-Dex (Guzey et al. 2023): nearest-neighbour imitation on frozen image and tactile features.

The database is every 10 Hz frame of the task's demonstrations. For a query observation:

1. per modality m, the L2 distance ``d_m[i] = ||f_m(query) − f_m(frame i)||`` to every database frame;
2. each ``d_m`` min-max normalised over the database (for this query) to [0, 1], times the modality's weight,
   summed over modalities;
3. the closest frame that was not chosen in the last ``k`` steps of the episode (a FIFO exclusion buffer; k = 20 in
   T-Dex) is the neighbour, and the policy executes the action the demonstrator sent after that frame
   (``AlignedDemo.action[i]``, the target for frame i + 1: the reference's ``nn_id + 1``, whose "actions" are
   recorded positions). No averaging over neighbours.

The reference's real-robot detail of replacing the thumb's command by its current state is not reproduced.
"""

from __future__ import annotations

import json
import logging
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..io import InputError, atomic_dir
from .features import ObservationFeatures, check_demos, check_modalities, read_policy_meta

log = logging.getLogger(__name__)

FORMAT = "tavi-tdex"
VERSION = 1


@dataclass
class TDexConfig:
    """T-Dex settings.

    Attributes:
        k: length of the exclusion buffer, in steps (T-Dex: 20).
        modalities: feature blocks used for the distance (T-Dex: image and tactile; ``proprio`` optional).
        weights: importance of each modality's normalised distance (T-Dex: 1 each); missing ones weigh 1.
    """

    k: int = 20
    modalities: tuple[str, ...] = ("image", "tactile")
    weights: dict[str, float] = field(default_factory=dict)

    def __post_init__(self):
        self.modalities = check_modalities(self.modalities)
        if not isinstance(self.k, int) or self.k < 0:
            raise InputError(f"T-Dex k (the exclusion buffer) must be an integer ≥ 0, got {self.k!r}")
        bad = sorted(set(self.weights) - set(self.modalities))
        if bad:
            raise InputError(f"T-Dex weights given for modalities not in use: {bad} (in use: {list(self.modalities)})")
        self.weights = {m: float(self.weights.get(m, 1.0)) for m in self.modalities}
        if any(not np.isfinite(w) or w < 0 for w in self.weights.values()) or not any(self.weights.values()):
            raise InputError(f"T-Dex weights must be finite, ≥ 0 and not all 0, got {self.weights}")


def normalised_distances(query: dict[str, np.ndarray], database: dict[str, np.ndarray],
                         weights: dict[str, float]) -> np.ndarray:
    """Weighted sum of per-modality L2 distances, each min-max normalised over the database.

    Args:
        query: per modality a ``(D_m,)`` or ``(1, D_m)`` feature vector.
        database: per modality ``(N, D_m)`` features of the database frames.
    Returns:
        (N,) float64 distances (0 = closest in every modality).
    """
    total = None
    for m, w in weights.items():
        d = np.linalg.norm(database[m].astype(np.float64) - np.asarray(query[m], np.float64).reshape(1, -1), axis=1)
        span = d.max() - d.min()
        d = (d - d.min()) / span if span > 0 else np.zeros_like(d)
        total = w * d if total is None else total + w * d
    return total


class TDexPolicy:
    """Nearest-neighbour policy (:mod:`tavi.evaluation` interface: ``reset(placement)``, ``act(obs, step)``).

    Args:
        features: the frozen encoders and the modalities.
        database: per modality ``(N, D_m)`` features of the demo frames.
        actions: ``(N, 23)`` the action the demonstrator sent after each frame (absolute targets).
        config: :class:`TDexConfig`.
    """

    name = "tdex"

    def __init__(self, features: ObservationFeatures, database: dict[str, np.ndarray], actions: np.ndarray,
                 config: TDexConfig | None = None):
        self.config = config or TDexConfig(modalities=features.modalities)
        if tuple(self.config.modalities) != tuple(features.modalities):
            raise ValueError(f"T-Dex config modalities {self.config.modalities} differ from the features' "
                             f"{features.modalities}")
        self.features = features
        self.actions = np.asarray(actions, dtype=np.float64)
        n = len(self.actions)
        if self.actions.ndim != 2 or n == 0:
            raise ValueError(f"actions must have shape (N, A) with N > 0, got {self.actions.shape}")
        for m in self.config.modalities:
            if m not in database or database[m].ndim != 2 or len(database[m]) != n:
                raise ValueError(f"database block {m!r} must have shape ({n}, D)")
        self.database = {m: np.asarray(database[m], np.float32) for m in self.config.modalities}
        self._recent: deque[int] = deque(maxlen=max(self.config.k, 1))
        self.last_neighbour: int | None = None

    def __len__(self) -> int:
        return len(self.actions)

    def reset(self, placement=None) -> None:
        self._recent.clear()
        self.last_neighbour = None

    def neighbour(self, query: dict[str, np.ndarray]) -> int:
        """Index of the closest database frame not chosen in the last ``k`` calls; it joins the buffer."""
        d = normalised_distances(query, self.database, self.config.weights)
        order = np.argsort(d, kind="stable")
        i = int(order[0])
        if self.config.k > 0:
            recent = set(self._recent)
            # with fewer than k + 1 frames every frame can be in the buffer: then the oldest choice is reused
            free = [int(j) for j in order if int(j) not in recent][:1]
            i = free[0] if free else self._recent[0]
            self._recent.append(i)
        self.last_neighbour = i
        return i

    def act_features(self, query: dict[str, np.ndarray]) -> np.ndarray:
        """The action for already computed query features (per modality ``(D_m,)`` or ``(1, D_m)``)."""
        return self.actions[self.neighbour(query)].copy()

    def act(self, obs: dict, step: int) -> np.ndarray:
        """(23,) absolute action for one env observation."""
        return self.act_features(self.features.obs_blocks(obs))

    # ------------------------------------------------------------------------------------------- files
    def save(self, path: str | Path, overwrite: bool = False) -> Path:
        """Write the policy directory ``path``: ``tdex.json`` (config), ``database.npz`` (features, actions) and the
        encoders; atomically."""
        with atomic_dir(path, overwrite=overwrite) as tmp:
            enc = self.features.save(tmp)
            np.savez(tmp / "database.npz", actions=self.actions,
                     **{f"feat_{m}": v for m, v in self.database.items()})
            meta = {"format": FORMAT, "version": VERSION, "config": {**asdict(self.config),
                                                                     "modalities": list(self.config.modalities)},
                    "features": enc, "frames": len(self)}
            (tmp / "tdex.json").write_text(json.dumps(meta, indent=2) + "\n")
        return Path(path)

    @classmethod
    def load(cls, path: str | Path, device=None) -> "TDexPolicy":
        """Load a directory written by :meth:`save` (a clear :class:`~tavi.io.InputError` if it is not one)."""
        path = Path(path)
        meta = read_policy_meta(path, "tdex.json", FORMAT, VERSION, "T-Dex")
        try:
            cfg = TDexConfig(**{**meta["config"], "modalities": tuple(meta["config"]["modalities"])})
            with np.load(path / "database.npz", allow_pickle=False) as z:
                actions = z["actions"]
                database = {m: z[f"feat_{m}"] for m in cfg.modalities}
        except (KeyError, TypeError, OSError, ValueError) as e:
            raise InputError(f"{path}: broken T-Dex policy ({type(e).__name__}: {e})") from None
        features = ObservationFeatures.load(path, meta["features"], device=device)
        return cls(features, database, actions, cfg)


def fit_tdex(demos, image_encoder=None, tactile_encoder=None, config: TDexConfig | None = None) -> TDexPolicy:
    """Build the T-Dex database from demonstrations.

    Args:
        demos: list of :class:`tavi.data.AlignedDemo` (images, tactile, proprio and actions per frame).
        image_encoder: frozen image encoder (``encode(uint8 (N, H, W, 3)) -> (N, D)``), needed for ``image``.
        tactile_encoder: frozen tactile encoder; None uses the per-pad force sums.
        config: :class:`TDexConfig` (default: T-Dex's, image + tactile, k = 20).
    """
    config = config or TDexConfig()
    check_demos(demos, "tactile" in config.modalities)
    features = ObservationFeatures(image_encoder, tactile_encoder, config.modalities)
    database = features.demo_blocks(demos)
    actions = np.concatenate([np.asarray(d.action, np.float64) for d in demos])
    log.info("T-Dex database: %d frames of %d demos, modalities %s", len(actions), len(demos), config.modalities)
    return TDexPolicy(features, database, actions, config)
