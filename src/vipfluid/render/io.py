"""Image and video output: PNG frames and an MP4 written atomically (imageio + imageio-ffmpeg)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def _as_rgb8(img: np.ndarray) -> np.ndarray:
    img = np.asarray(img)
    if img.ndim != 3 or img.shape[2] not in (3, 4) or img.dtype != np.uint8:
        raise ValueError(f"img: expected uint8 (H, W, 3|4), got {img.dtype} {img.shape}")
    return np.ascontiguousarray(img[..., :3])


def write_png(path, img: np.ndarray) -> Path:
    """Write uint8 (H, W, 3) as PNG; written to a temporary name and renamed, so a reader never sees
    a partial file. Returns the path."""
    import imageio.v3 as iio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    iio.imwrite(tmp, _as_rgb8(img), extension=".png")
    os.replace(tmp, path)
    return path


class VideoWriter:
    """MP4 (H.264, yuv420p) writer; a context manager. Frames go to ``.NAME.partial.mp4`` beside
    ``path`` and are renamed to ``path`` on a clean :meth:`close`; when the ``with`` block raises,
    the partial file is deleted, so no half-written video is left.

    Odd frame sizes are padded by one edge pixel (yuv420p needs even sizes); every frame must have
    the size of the first."""

    def __init__(self, path, fps: float = 60.0, quality: float = 8.0):
        self.path = Path(path)
        self.fps = float(fps)
        self.quality = float(quality)
        self._tmp = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix or '.mp4'}")
        self._writer = None
        self._shape = None
        self.frames = 0

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def append(self, img: np.ndarray) -> None:
        """Add one uint8 (H, W, 3) frame."""
        img = _as_rgb8(img)
        if self._writer is None:
            import imageio.v2 as iio

            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._shape = img.shape
            self._writer = iio.get_writer(self._tmp, format="FFMPEG", mode="I", fps=self.fps,
                                          codec="libx264", quality=self.quality, pixelformat="yuv420p",
                                          macro_block_size=1, ffmpeg_log_level="error")
        elif img.shape != self._shape:
            raise ValueError(f"img: frame {self.frames} has shape {img.shape}, first was {self._shape}")
        ph, pw = img.shape[0] % 2, img.shape[1] % 2
        if ph or pw:
            img = np.pad(img, ((0, ph), (0, pw), (0, 0)), mode="edge")
        self._writer.append_data(img)
        self.frames += 1

    def close(self) -> Path | None:
        """Finish the file and move it into place; returns the path (None if no frame was added)."""
        if self._writer is None:
            return None
        self._writer.close()
        self._writer = None
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the partial file."""
        if self._writer is not None:
            try:
                self._writer.close()
            finally:
                self._writer = None
        if self._tmp.exists():
            self._tmp.unlink()
