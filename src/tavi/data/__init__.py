"""Demonstrations: the on-disk format, multi-rate recording in simulation, the paper's preprocessing, real-robot
import (Holo-Dex), LeRobot v3 export, inspection and validation, tactile normalisation, videos.

The heavier modules (``holodex``, ``lerobot``, ``inspection``, ``validate``) are imported on use.
"""

from .demo import (
    FORMAT_NAME,
    FORMAT_VERSION,
    Demo,
    DemoFile,
    DemoFormatError,
    Stream,
    demo_problems,
    load_demo,
    open_demo,
    save_demo,
)
from .normalize import TactileNormalizer, tactile_normalizer
from .preprocess import AlignedDemo, PreprocessConfig, align_demo, align_file, load_aligned, preprocess
from .record import RecordingRates, record_demo
from .video import write_video

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "AlignedDemo",
    "Demo",
    "DemoFile",
    "DemoFormatError",
    "PreprocessConfig",
    "RecordingRates",
    "Stream",
    "TactileNormalizer",
    "align_demo",
    "align_file",
    "demo_problems",
    "load_aligned",
    "load_demo",
    "open_demo",
    "preprocess",
    "record_demo",
    "save_demo",
    "tactile_normalizer",
    "write_video",
]
