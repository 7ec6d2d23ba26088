"""The paper's offline policy baselines (§IV-B): T-Dex nearest-neighbour imitation and BC-BeT.

Both learn from the task's demonstrations with frozen encoders (the same image encoder as TAVI) and no online
learning; :func:`run_baseline` fits one and evaluates it at the task's 10 evaluation placements.

Names are imported lazily so that importing ``tavi.baselines`` does not import torch.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "TDexConfig": "tdex", "TDexPolicy": "tdex", "fit_tdex": "tdex", "normalised_distances": "tdex",
    "BeTConfig": "bet", "BeTModel": "bet", "BeTPolicy": "bet", "fit_bet": "bet", "fit_bet_arrays": "bet",
    "ObservationFeatures": "features", "pad_force_sums": "features", "MODALITIES": "features",
    "METHODS": "run", "run_baseline": "run",
}
__all__ = sorted([*_EXPORTS, "load_policy"])


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def load_policy(path):
    """Load a saved baseline policy directory (T-Dex or BeT, told apart by its metadata file)."""
    from pathlib import Path

    from ..io import InputError

    path = Path(path)
    if (path / "tdex.json").is_file():
        return importlib.import_module(".tdex", __name__).TDexPolicy.load(path)
    if (path / "bet.json").is_file():
        return importlib.import_module(".bet", __name__).BeTPolicy.load(path)
    raise InputError(f"{path}: not a baseline policy directory (no tdex.json or bet.json)")
