"""Write a list of RGB frames to an mp4 file.

H.264 through imageio-ffmpeg (a bundled ffmpeg binary) is preferred: browsers and the
wandb UI play it. Without imageio-ffmpeg, OpenCV's built-in MPEG-4 Part 2 ('mp4v')
encoder is used; such files play in VLC/ffplay but not in most browsers.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Sequence

import numpy as np


def _check_frames(frames: Sequence[np.ndarray]) -> list[np.ndarray]:
    if len(frames) == 0:
        raise ValueError("write_mp4 needs at least one frame")
    frames = [np.asarray(frame) for frame in frames]
    shape = frames[0].shape
    if len(shape) != 3 or shape[2] != 3:
        raise ValueError(f"frames must be (H, W, 3) RGB arrays, got shape {shape}")
    for frame in frames:
        if frame.shape != shape:
            raise ValueError(f"all frames must have the same shape; got {shape} and {frame.shape}")
    return [frame if frame.dtype == np.uint8 else np.clip(frame, 0, 255).astype(np.uint8) for frame in frames]


def _even(frame: np.ndarray) -> np.ndarray:
    # yuv420p (needed for browser playback) takes even widths and heights only.
    h, w = frame.shape[:2]
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def write_mp4(path: str | Path, frames: Sequence[np.ndarray], fps: int = 10) -> Path:
    """Encode `frames` ((H, W, 3) uint8 RGB) to `path`; returns the path."""
    frames = [_even(frame) for frame in _check_frames(frames)]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        import imageio_ffmpeg  # noqa: F401  (imageio's ffmpeg plugin needs it)
    except ImportError:
        warnings.warn("imageio-ffmpeg is not installed; writing MPEG-4 Part 2 with OpenCV (not playable in browsers)")
        _write_cv2(path, frames, fps)
    else:
        _write_imageio(path, frames, fps)
    return path


def _write_imageio(path: Path, frames: list[np.ndarray], fps: int) -> None:
    import imageio.v2 as imageio

    writer = imageio.get_writer(
        str(path),
        format="FFMPEG",
        fps=fps,
        codec="libx264",
        pixelformat="yuv420p",
        macro_block_size=1,  # keep the frame size as is (already even)
        ffmpeg_log_level="error",
    )
    try:
        for frame in frames:
            writer.append_data(frame)
    finally:
        writer.close()


def _write_cv2(path: Path, frames: list[np.ndarray], fps: int) -> None:
    import cv2

    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV could not open an mp4 writer for {path}")
    try:
        for frame in frames:
            writer.write(frame[:, :, ::-1])  # OpenCV wants BGR
    finally:
        writer.release()
