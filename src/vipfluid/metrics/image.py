"""Image-quality metrics and evaluation masks for Table 1 (§5.2.1).

The reference is the HiRes rendering. PSNR is reported over the foveal region, the salient region
and the whole image; SSIM uses the settings of Wang et al. (2004): Gaussian weights with sigma 1.5,
population (not sample) covariance and an explicit data range. The mask definitions and the PSNR
cap are explained in docs/decisions/eval-masks.md.

Images are (H, W, 3) or (H, W) arrays, float in [0, data_range] or uint8. uint8 images are
converted to float in [0, 1] (divided by 255), so ``data_range`` always refers to float images.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

PSNR_CAP = 100.0           # dB; the value reported when the image equals the reference
FOVEA_RADIUS_DEG = 7.5     # §5.1: "FOV angle 15°" is the foveal field's diameter
SSIM_SIGMA = 1.5           # Wang et al. 2004


def read_png(path) -> np.ndarray:
    """An image file as an (H, W, 3) uint8 array (an alpha channel is dropped)."""
    import imageio.v3 as iio
    return np.asarray(iio.imread(path))[..., :3]


@dataclass(frozen=True)
class PSNRResult:
    value: float    # dB, at most the cap
    capped: bool    # True when the true PSNR is infinite (MSE 0) or above the cap
    pixels: int     # pixels the MSE was taken over


def _pair(ref, img) -> tuple[np.ndarray, np.ndarray]:
    a, b = (np.asarray(x) for x in (ref, img))
    if a.shape != b.shape:
        raise ValueError(f"images: shapes differ, {a.shape} vs {b.shape}")
    if a.ndim not in (2, 3):
        raise ValueError(f"images: expected (H, W) or (H, W, C), got shape {a.shape}")
    a, b = (x.astype(np.float64) / 255.0 if x.dtype == np.uint8 else x.astype(np.float64) for x in (a, b))
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("images: non-finite pixel values")
    return a, b


def _mask(mask, shape_hw) -> np.ndarray:
    m = np.asarray(mask, dtype=bool)
    if m.shape != tuple(shape_hw):
        raise ValueError(f"mask: expected shape {tuple(shape_hw)}, got {m.shape}")
    if not m.any():
        raise ValueError("mask: empty (no pixel selected); the metric is undefined")
    return m


def psnr(ref, img, mask=None, data_range: float = 1.0, cap: float = PSNR_CAP) -> PSNRResult:
    """PSNR of ``img`` against the reference ``ref`` (dB), optionally over the pixels of an (H, W)
    boolean ``mask`` only (MSE over the masked pixels and all their channels).

    Identical images (MSE 0, PSNR infinite; HiRes against itself) give ``value=cap, capped=True``;
    so does any PSNR above the cap. An empty mask raises ValueError.
    """
    a, b = _pair(ref, img)
    if mask is None:
        pixels = a.shape[0] * a.shape[1]
        mse = float(np.mean((a - b) ** 2))
        value = math.inf if mse == 0 else float(peak_signal_noise_ratio(a, b, data_range=data_range))
    else:
        m = _mask(mask, a.shape[:2])
        pixels = int(m.sum())
        mse = float(np.mean((a[m] - b[m]) ** 2))
        value = math.inf if mse == 0 else 10.0 * math.log10(data_range ** 2 / mse)
    return PSNRResult(min(value, cap), value >= cap, pixels)


def ssim(ref, img, data_range: float = 1.0, mask=None) -> float:
    """Mean SSIM with the Wang et al. settings (Gaussian window, sigma 1.5, population covariance,
    explicit ``data_range``), via skimage.metrics.structural_similarity.

    Like skimage, the mean leaves out the border of half a window (5 px) where the filter runs off
    the image; with an (H, W) boolean ``mask`` it is the mean of the full SSIM map (all channels)
    over the masked pixels of that interior, so an all-true mask gives the unmasked value.
    """
    a, b = _pair(ref, img)
    kw = dict(gaussian_weights=True, sigma=SSIM_SIGMA, use_sample_covariance=False,
              data_range=data_range, channel_axis=-1 if a.ndim == 3 else None)
    if mask is None:
        return float(structural_similarity(a, b, **kw))
    m = _mask(mask, a.shape[:2])
    _, smap = structural_similarity(a, b, full=True, **kw)
    pad = int(3.5 * SSIM_SIGMA + 0.5)     # half of skimage's window (truncate = 3.5 sigma)
    inner = np.zeros_like(m)
    inner[pad:-pad, pad:-pad] = True
    if not (m & inner).any():
        raise ValueError(f"mask: no pixel more than {pad} px inside the image border")
    return float(smap[m & inner].mean())


def fovea_radius_px(fov_y_deg: float, height_px: int, fovea_deg: float = FOVEA_RADIUS_DEG) -> float:
    """Radius in pixels of the fovea for a pinhole camera with vertical field of view ``fov_y_deg``
    and ``height_px`` rows: tan(fovea_deg) / tan(fov_y / 2) * height / 2.

    ``fovea_deg`` is the foveal *radius* (eccentricity), 7.5° by default: the paper's "FOV angle
    15°" (§5.1) is the diameter of the foveal field. Exact for a gaze on the optical axis; off axis
    the 7.5° cone images to a slightly larger ellipse (radially by sec²θ, 13 % at θ = 20°).
    """
    return math.tan(math.radians(fovea_deg)) / math.tan(math.radians(fov_y_deg) / 2) * height_px / 2


def foveal_mask(shape_hw, gaze_px, radius_px: float) -> np.ndarray:
    """(H, W) boolean disc of pixels whose centre (col + 0.5, row + 0.5) lies within ``radius_px``
    of the gaze point ``gaze_px = (x, y)`` (pixels, x right, y down, the convention of
    Camera.project). The disc may extend past the image; only its visible part is selected."""
    h, w = shape_hw
    gx, gy = gaze_px
    y, x = np.ogrid[:h, :w]
    return (x + 0.5 - gx) ** 2 + (y + 0.5 - gy) ** 2 <= radius_px ** 2


def salient_mask(saliency_img, fluid_mask=None, quantile: float = 0.75) -> np.ndarray:
    """(H, W) boolean mask of the salient region: the fluid pixels whose saliency is at least the
    ``quantile`` (0.75: the top quarter) of the saliency over the fluid pixels.

    ``saliency_img`` is the HiRes saliency map, (H, W) float in [0, 1] with NaN or 0 on the
    background; the same mask is then applied to every method's image. ``fluid_mask`` defaults to
    the finite pixels with saliency > 0. Ties at the threshold are all included, so the region holds
    at least (1 - quantile) of the fluid pixels. Raises ValueError if there are no fluid pixels.
    """
    s = np.asarray(saliency_img, dtype=np.float64)
    if s.ndim != 2:
        raise ValueError(f"saliency: expected an (H, W) map, got shape {s.shape}")
    if not 0.0 <= quantile < 1.0:
        raise ValueError(f"quantile: expected a value in [0, 1), got {quantile}")
    if fluid_mask is None:
        fluid = np.isfinite(s) & (s > 0)
    else:
        fluid = np.asarray(fluid_mask, dtype=bool)
        if fluid.shape != s.shape:
            raise ValueError(f"fluid_mask: expected shape {s.shape}, got {fluid.shape}")
        fluid = fluid & np.isfinite(s)
    if not fluid.any():
        raise ValueError("saliency: no fluid pixels, the salient region is undefined")
    threshold = np.quantile(s[fluid], quantile)
    return fluid & (np.where(fluid, s, -np.inf) >= threshold)
