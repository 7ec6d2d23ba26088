"""Writing mp4 videos (imageio with the ffmpeg binary shipped in imageio-ffmpeg)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from ..io import atomic_file


def write_video(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 10.0) -> Path:
    """Write RGB frames (H, W, 3) uint8 to an H.264 mp4, atomically."""
    import imageio.v2 as imageio

    path = Path(path)
    if len(frames) == 0:
        raise ValueError(f"{path}: no frames to write")
    with atomic_file(path, suffix=".mp4") as tmp:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=8,
                                ffmpeg_log_level="error") as w:
            for f in frames:
                w.append_data(np.asarray(f, dtype=np.uint8))
    return path


_FFMPEG_HINTS = (
    ("Invalid data found when processing input", "invalid data, not a video container ffmpeg can parse"),
    ("does not contain any stream", "no video stream found"),
    ("header parsing", "corrupt header"),
    ("moov atom not found", "truncated file (no index)"),
)


def _short_error(e: BaseException) -> str:
    """The gist of an imageio/ffmpeg error (its message embeds ffmpeg's whole banner)."""
    text = str(e)
    hints = [hint for key, hint in _FFMPEG_HINTS if key in text]
    if hints:
        return "; ".join(hints)
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    useful = [ln for ln in lines if "rror" in ln or "nvalid" in ln or "ould not" in ln]
    return (useful[-1] if useful else (lines[0] if lines else type(e).__name__))[:300]


def iter_video_frames(path: str | os.PathLike) -> Iterator[np.ndarray]:
    """Decode a video file frame by frame as RGB (H, W, 3) uint8 (ffmpeg decodes to RGB whatever the codec).

    Raises ``ValueError`` naming the file if it cannot be opened or decoded.
    """
    import imageio.v2 as imageio

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such video file")
    try:
        reader = imageio.get_reader(path, format="FFMPEG")
    except Exception as e:  # imageio raises OSError/RuntimeError/IndexError depending on the failure
        raise ValueError(f"{path}: not a readable video ({_short_error(e)})") from None
    try:
        while True:
            try:
                frame = reader.get_next_data()
            except IndexError:  # end of stream
                return
            except Exception as e:
                raise ValueError(f"{path}: video cannot be decoded ({_short_error(e)})") from None
            yield np.asarray(frame, dtype=np.uint8)
    finally:
        reader.close()


def read_video(path: str | os.PathLike) -> np.ndarray:
    """All frames of a video, (N, H, W, 3) uint8 RGB."""
    frames = list(iter_video_frames(path))
    if not frames:
        raise ValueError(f"{path}: video has no frames")
    return np.stack(frames)
