"""Per-source normalisation of tactile readings, for the encoders.

Tactile units depend on the source: the simulator gives newtons (``"N"``), a real XELA sensor raw ``"counts"``
(baseline-subtracted by the XELA server's calibration, as in T-Dex). A :class:`TactileNormalizer` maps readings of
either to a common range: ``n = clip((x - offset) / scale, -1, 1)``; :meth:`TactileNormalizer.to_unit_interval`
gives ``(n + 1) / 2`` in [0, 1]. With the default for counts (scale 1000) that is exactly T-Dex's preprocessing
(clamp to ±1000, then ``(x + 1000) / 2000``).

The default scale for newtons (:data:`DEFAULT_TACTILE_SCALE`) is chosen from the simulator's expert demonstrations:
per-taxel forces stay below about 12 N and 99.9 % of the non-zero readings below about 9 N (sponge flipping and peg
insertion, nominal placement), so 10 N maps to 1. :func:`fit_tactile_normalizer`
fits the scale (a quantile of |x|) and optionally a per-taxel no-contact baseline to data instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .demo import TACTILE_UNITS

#: Readings of this magnitude (in each unit) map to ±1.
DEFAULT_TACTILE_SCALE = {"N": 10.0, "counts": 1000.0}


def _check_units(units: str) -> None:
    if units not in TACTILE_UNITS:
        raise ValueError(f"unknown tactile units {units!r}; expected one of {', '.join(TACTILE_UNITS)}")


@dataclass(frozen=True)
class TactileNormalizer:
    """``n = clip((x - offset) / scale, -1, 1)`` for tactile readings ``x`` (..., 15, 4, 4, 3) in ``units``.

    ``offset`` is a scalar or a per-taxel baseline (15, 4, 4, 3); ``scale`` a scalar or per-axis (3,).
    """

    units: str
    scale: float | np.ndarray
    offset: float | np.ndarray = 0.0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        return np.clip((x - np.asarray(self.offset, np.float32)) / np.asarray(self.scale, np.float32), -1.0, 1.0)

    def to_unit_interval(self, x: np.ndarray) -> np.ndarray:
        """Normalised readings mapped to [0, 1] (T-Dex's tactile image convention)."""
        return (self(x) + 1.0) * 0.5

    def to_dict(self) -> dict:
        return {"units": self.units, "scale": np.asarray(self.scale).tolist(),
                "offset": np.asarray(self.offset).tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "TactileNormalizer":
        _check_units(d["units"])
        return cls(d["units"], np.asarray(d["scale"], np.float32), np.asarray(d.get("offset", 0.0), np.float32))


def tactile_normalizer(units: str) -> TactileNormalizer:
    """The default normaliser for a source's units (``"N"`` or ``"counts"``)."""
    _check_units(units)
    return TactileNormalizer(units, DEFAULT_TACTILE_SCALE[units])


def estimate_baseline(tactile: np.ndarray, samples: int = 10) -> np.ndarray:
    """Per-taxel no-contact baseline: the median of the first ``samples`` readings, (15, 4, 4, 3)."""
    t = np.asarray(tactile, dtype=np.float32)
    if t.ndim != 5 or len(t) == 0:
        raise ValueError(f"tactile must have shape (N, 15, 4, 4, 3) with N > 0, got {t.shape}")
    return np.median(t[:samples], axis=0)


def tactile_stats(tactile: np.ndarray, units: str) -> dict:
    """Summary statistics per axis (x, y, z) of readings (N, 15, 4, 4, 3): mean, std, min, max, |x| quantiles."""
    _check_units(units)
    t = np.asarray(tactile, dtype=np.float64).reshape(-1, 3)
    a = np.abs(t)
    return {
        "units": units,
        "count": int(len(t)),
        "mean": t.mean(0).tolist(), "std": t.std(0).tolist(), "min": t.min(0).tolist(), "max": t.max(0).tolist(),
        "abs_q99": np.quantile(a, 0.99, axis=0).tolist(), "abs_q999": np.quantile(a, 0.999, axis=0).tolist(),
    }


def fit_tactile_normalizer(tactile: np.ndarray, units: str, quantile: float = 0.999,
                           baseline_samples: int = 0) -> TactileNormalizer:
    """Fit a per-axis scale (the ``quantile`` of |x - baseline| over the non-zero readings) to data.

    ``baseline_samples > 0`` also subtracts a per-taxel baseline (:func:`estimate_baseline`), for sensors whose
    zero drifts.
    """
    _check_units(units)
    t = np.asarray(tactile, dtype=np.float32)
    offset = estimate_baseline(t, baseline_samples) if baseline_samples > 0 else np.float32(0.0)
    d = np.abs(t - offset).reshape(-1, 3)
    scale = np.empty(3, np.float32)
    for axis in range(3):
        nz = d[:, axis][d[:, axis] > 0]
        scale[axis] = np.quantile(nz, quantile) if len(nz) else DEFAULT_TACTILE_SCALE[units]
    scale = np.where(scale > 0, scale, DEFAULT_TACTILE_SCALE[units]).astype(np.float32)
    return TactileNormalizer(units, scale, offset)
