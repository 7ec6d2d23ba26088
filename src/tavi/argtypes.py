"""Typed argparse validators: a setting out of range is an argparse error (``error: argument --seed: ...``, exit 2)
before any work starts, not a library error later or a silent acceptance.

Each factory returns a ``type=`` callable for :meth:`argparse.ArgumentParser.add_argument`; its name is what
argparse shows for a value that does not convert, so the messages read "expected an integer >= 0, got '-1'".
"""

from __future__ import annotations

import argparse
import math
from typing import Callable


def _number(kind: type, what: str, ok: Callable[[float], bool]) -> Callable[[str], float]:
    def convert(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if (kind is float and not math.isfinite(value)) or not ok(value):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value

    convert.__name__ = what
    return convert


def int_at_least(low: int) -> Callable[[str], int]:
    """An integer ``>= low``."""
    return _number(int, f"an integer >= {low}", lambda v: v >= low)


def int_in(low: int, high: int) -> Callable[[str], int]:
    """An integer in ``[low, high]``."""
    return _number(int, f"an integer in [{low}, {high}]", lambda v: low <= v <= high)


def float_at_least(low: float) -> Callable[[str], float]:
    """A finite number ``>= low``."""
    return _number(float, f"a finite number >= {low:g}", lambda v: v >= low)


def float_above(low: float) -> Callable[[str], float]:
    """A finite number ``> low``."""
    return _number(float, f"a finite number > {low:g}", lambda v: v > low)


def float_in(low: float, high: float, high_open: bool = False) -> Callable[[str], float]:
    """A number in ``[low, high]`` (``[low, high)`` with ``high_open``)."""
    if high_open:
        return _number(float, f"a number in [{low:g}, {high:g})", lambda v: low <= v < high)
    return _number(float, f"a number in [{low:g}, {high:g}]", lambda v: low <= v <= high)


#: Random seeds: numpy and torch take non-negative integers.
seed = int_at_least(0)
#: Counts of steps, episodes, frames, demos, repeats: at least one.
count = int_at_least(1)
#: Counts where zero means none (videos, threads = the library default).
count0 = int_at_least(0)
#: Image sides in pixels.
pixels = int_at_least(1)
#: The simulated camera's image side, px (what :class:`tavi.envs.TaviEnv` accepts).
camera_pixels = int_in(16, 1024)


def camera_shift(text: str) -> str:
    """A camera shift (:func:`tavi.tasks.camera.parse_camera_shift`), kept as its text."""
    from .tasks.camera import parse_camera_shift

    try:
        parse_camera_shift(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("camera_shift: ")) from None
    return text


#: Rates (Hz), durations (s, min), learning rates, temperatures.
positive = float_above(0.0)
#: Thresholds and weights that may be zero.
nonnegative = float_at_least(0.0)

__all__ = ["camera_pixels", "camera_shift", "count", "count0", "float_above", "float_at_least", "float_in",
           "int_at_least", "int_in", "nonnegative", "pixels", "positive", "seed"]
