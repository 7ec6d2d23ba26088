"""Representation learning: the TAVI image encoder, its baselines (Table II), and the tactile encoder.

Names are imported lazily so that ``tavi`` commands that do not need torch do not pay for importing it.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "encoder_demos": "data", "collect_task_demos": "data", "split_by_demo": "data", "time_contrastive_pairs": "data",
    "joint_change_target": "data",
    "Encoder": "encoder", "EncoderFileError": "encoder", "load_encoder": "encoder", "save_encoder": "encoder",
    "pretrained_resnet18_encoder": "encoder",
    "IMAGE_LOSSES": "train", "TrainConfig": "train", "train_image_encoder": "train",
    "train_tactile_encoder": "train",
    "info_nce": "losses", "BYOL": "losses",
    "ResNet18": "resnet", "load_resnet18_weights": "resnet",
    "collect_play_data": "tactile", "tactile_representation": "tactile",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
