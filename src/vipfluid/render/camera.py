"""Pinhole camera and stereo eye poses for the SSF renderer.

Conventions (used by every render kernel and by :meth:`Camera.project`):

- World space: metres, y up (the floor is the plane y = ``floor_y``).
- Eye space: (right, up, forward) with the camera at the origin; *eye-space depth* is the forward
  coordinate in metres (positive in front of the camera). The public normal buffer uses the OpenGL
  eye convention instead (x right, y up, z towards the viewer) so that a surface facing the camera
  has normal (0, 0, 1).
- Pixels: x to the right, y downwards, origin at the top-left corner of the eye's image; pixel
  (i, j) covers [i, i+1) x [j, j+1) and its centre is (i + 0.5, j + 0.5).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

Vec3 = tuple[float, float, float]


class Projection(NamedTuple):
    """Particles projected by a camera: ``pixels`` (n, 2) float32 pixel coordinates (x, y) in the
    eye's image; ``depth`` (n,) float32 eye-space depth in metres; ``visible`` (n,) bool: in front
    of the near plane and inside the image (occlusion is not tested; compare ``depth`` with the
    G-buffer for that)."""

    pixels: np.ndarray
    depth: np.ndarray
    visible: np.ndarray


class Camera(BaseModel):
    """Pinhole camera: eye and look-at points (m), up vector, vertical field of view (degrees),
    image size in pixels (per eye), near plane (m)."""

    model_config = ConfigDict(frozen=True)

    eye: Vec3 = (0.0, 1.0, 3.0)
    look_at: Vec3 = (0.0, 0.5, 0.0)
    up: Vec3 = (0.0, 1.0, 0.0)
    fov_y_deg: float = Field(50.0, gt=1.0, lt=179.0)
    width: int = Field(640, ge=8, le=8192)
    height: int = Field(360, ge=8, le=8192)
    near: float = Field(0.01, gt=0.0, le=10.0)

    @model_validator(mode="after")
    def _check_basis(self) -> Camera:
        fwd = np.subtract(self.look_at, self.eye)
        if np.linalg.norm(fwd) < 1e-9:
            raise ValueError("look_at: must differ from eye")
        if np.linalg.norm(np.cross(fwd, self.up)) < 1e-9 * np.linalg.norm(fwd) * max(np.linalg.norm(self.up), 1e-30):
            raise ValueError("up: must not be parallel to look_at - eye (or zero)")
        return self

    @property
    def focal_px(self) -> float:
        """Focal length in pixels: (height / 2) / tan(fov_y / 2)."""
        return 0.5 * self.height / math.tan(math.radians(self.fov_y_deg) * 0.5)

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Orthonormal (right, up, forward) world-space unit vectors, float64 (3,) each."""
        f = np.subtract(self.look_at, self.eye).astype(np.float64)
        f /= np.linalg.norm(f)
        r = np.cross(f, np.asarray(self.up, np.float64))
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        return r, u, f

    def eye_positions(self, stereo: bool = False, ipd: float = 0.064) -> list[np.ndarray]:
        """World positions of the rendered eyes: [eye] mono, or [left, right] offset by -/+ ipd/2
        along the camera's right vector (parallel optical axes, as in an HMD)."""
        e = np.asarray(self.eye, np.float64)
        if not stereo:
            return [e]
        r = self.basis()[0]
        return [e - 0.5 * ipd * r, e + 0.5 * ipd * r]

    def uniforms(self, eye_pos: np.ndarray | None = None) -> np.ndarray:
        """(6, 3) float32 rows: eye, right, up, forward, (f_px, cx, cy), (width, height, near);
        the layout the render kernels read (``kernels.cam_*``)."""
        r, u, f = self.basis()
        e = np.asarray(self.eye if eye_pos is None else eye_pos, np.float64)
        return np.array([e, r, u, f,
                         [self.focal_px, 0.5 * self.width, 0.5 * self.height],
                         [self.width, self.height, self.near]], dtype=np.float32)

    def project(self, x: np.ndarray, eye_pos: np.ndarray | None = None) -> Projection:
        """Project world points ``x`` (n, 3) (m) to pixel coordinates of this camera (or of the eye
        at ``eye_pos`` with the same orientation). Same formulas as the kernels: the pixel centre
        (i + 0.5, j + 0.5) maps to the ray right*(px - cx)/f - up*(py - cy)/f + forward."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        r, u, f = self.basis()
        e = np.asarray(self.eye if eye_pos is None else eye_pos, np.float64)
        d = x - e
        z = d @ f
        safe = np.where(np.abs(z) > 1e-12, z, 1e-12)
        fp = self.focal_px
        px = 0.5 * self.width + fp * (d @ r) / safe
        py = 0.5 * self.height - fp * (d @ u) / safe
        vis = (z > self.near) & (px >= 0) & (px < self.width) & (py >= 0) & (py < self.height)
        return Projection(np.stack([px, py], axis=1).astype(np.float32), z.astype(np.float32), vis)
