"""NVIDIA's FLIP (Andersson et al. 2020, "FLIP: A Difference Evaluator for Alternating Images")
for Table 1, through the ``flip-evaluator`` package (BSD-3-Clause; the ``eval`` extra).

FLIP gives a per-pixel perceived error in [0, 1] for an LDR image pair; Table 1 reports its mean
over the fovea, the salient region and the whole image (the masks of the PSNR rows). The viewing
condition is the camera's: pixels per degree at the image centre, so that the image is seen at the
angle the renderer drew it (as the foveal disc of PSNR@fov assumes). Details and the choices made:
docs/decisions/eval-flip.md. Importing this module does not import flip-evaluator.
"""
from __future__ import annotations

import math

import numpy as np

MISSING_FLIP = ("FLIP (Table 1) needs the flip-evaluator package, which is not installed; "
                "install the eval extra: pip install 'vipfluid[eval]'")


def require_flip():
    """The flip_evaluator module, or a one-line ConfigError naming the extra to install."""
    from ..config import ConfigError
    try:
        import flip_evaluator
    except ImportError:
        raise ConfigError(MISSING_FLIP) from None
    return flip_evaluator


def camera_ppd(fov_y_deg: float, height_px: int) -> float:
    """Pixels per degree at the centre of a pinhole image ``height_px`` rows over a vertical field
    of view ``fov_y_deg``: the focal length in pixels times pi / 180 (the geometry of
    :func:`fovea_radius_px`)."""
    return height_px / 2 / math.tan(math.radians(fov_y_deg) / 2) * math.pi / 180


def _unit(img) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=-1)
    if a.ndim != 3 or a.shape[-1] < 3:
        raise ValueError(f"images: expected (H, W) or (H, W, 3), got shape {a.shape}")
    a = a[..., :3]
    a = a.astype(np.float32) / 255.0 if a.dtype == np.uint8 else a.astype(np.float32)
    if not np.isfinite(a).all() or a.min() < 0 or a.max() > 1:
        raise ValueError("images: FLIP (LDR) needs finite values in [0, 1] (or uint8)")
    return np.ascontiguousarray(a)


def flip_map(ref, img, ppd: float) -> np.ndarray:
    """FLIP's (H, W) error map of ``img`` against ``ref`` (sRGB, uint8 or float in [0, 1]), LDR,
    at ``ppd`` pixels per degree. Identical images give 0 everywhere."""
    a, b = _unit(ref), _unit(img)
    if a.shape != b.shape:
        raise ValueError(f"images: shapes differ, {a.shape} vs {b.shape}")
    if not ppd > 0:
        raise ValueError(f"ppd: expected a positive number, got {ppd}")
    fe = require_flip()
    err, _mean, _params = fe.evaluate(a, b, "LDR", inputsRGB=True, applyMagma=False, computeMeanError=False,
                                      parameters={"ppd": float(ppd)})
    return np.asarray(err, dtype=np.float64).reshape(a.shape[:2])


def masked_mean(err: np.ndarray, mask=None) -> float:
    """Mean of an (H, W) error map over the pixels of a boolean ``mask`` (None: all of them)."""
    err = np.asarray(err, dtype=np.float64)
    if mask is None:
        return float(err.mean())
    m = np.asarray(mask, dtype=bool)
    if m.shape != err.shape:
        raise ValueError(f"mask: expected shape {err.shape}, got {m.shape}")
    if not m.any():
        raise ValueError("mask: empty (no pixel selected); the metric is undefined")
    return float(err[m].mean())


def flip(ref, img, ppd: float, mask=None) -> float:
    """Mean FLIP error of ``img`` against ``ref`` over ``mask`` (None: the whole image). The error
    map is computed on the whole image (FLIP's filters see the neighbourhood of every masked
    pixel), then averaged over the mask only."""
    return masked_mean(flip_map(ref, img, ppd), mask)
