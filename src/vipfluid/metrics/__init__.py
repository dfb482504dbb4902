"""Evaluation metrics, tables and figures for §5.2 (Tables 1-2, Figures 6-8).

Pure numpy / scikit-image / matplotlib (FLIP: flip-evaluator, imported when first used):
importing this package never starts Taichi.
"""
from .flip import camera_ppd, flip, flip_map, masked_mean, require_flip
from .image import (FOVEA_RADIUS_DEG, PSNR_CAP, PSNRResult, fovea_radius_px, foveal_mask, psnr, read_png, salient_mask,
                    ssim)
from .plots import image_grid, plot_series, ptpe_heatmap
from .tables import (DISPLAY_NAMES, METHOD_ORDER, TABLE1_FIELDS, TABLE2_FIELDS, display_name, format_count,
                     scene_name, write_table1, write_table2)

__all__ = ["camera_ppd", "flip", "flip_map", "masked_mean", "require_flip", "FOVEA_RADIUS_DEG", "PSNR_CAP", "PSNRResult", "fovea_radius_px", "foveal_mask", "psnr", "read_png",
           "salient_mask", "ssim", "image_grid", "plot_series", "ptpe_heatmap", "DISPLAY_NAMES", "METHOD_ORDER", "TABLE1_FIELDS",
           "TABLE2_FIELDS", "display_name", "format_count", "scene_name", "write_table1", "write_table2"]
