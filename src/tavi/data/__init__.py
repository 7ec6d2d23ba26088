"""Demonstrations: the on-disk format, recording in simulation, videos."""

from .demo import FORMAT_NAME, FORMAT_VERSION, Demo, DemoFormatError, Stream, load_demo, save_demo
from .record import record_demo
from .video import write_video

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "Demo",
    "DemoFormatError",
    "Stream",
    "load_demo",
    "record_demo",
    "save_demo",
    "write_video",
]
