"""Evaluation building blocks (issue 6): image metrics and masks, Tables 1-2, figures."""
import csv
import json
import math

import imageio.v3 as iio
import numpy as np
import pytest
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from vipfluid.metrics import (fovea_radius_px, foveal_mask, format_count, image_grid, plot_series, psnr,
                              ptpe_heatmap, salient_mask, ssim, write_table1, write_table2)


@pytest.fixture
def pair():
    rng = np.random.default_rng(1)
    ref = rng.random((48, 64, 3))
    return ref, np.clip(ref + rng.normal(0, 0.05, ref.shape), 0, 1)


def test_psnr_masked_equals_skimage_with_full_mask(pair):
    ref, img = pair
    full = psnr(ref, img, mask=np.ones(ref.shape[:2], bool))
    assert full.value == pytest.approx(peak_signal_noise_ratio(ref, img, data_range=1.0), rel=1e-12)
    assert full.value == pytest.approx(psnr(ref, img).value, rel=1e-12)
    assert full.pixels == 48 * 64 and not full.capped


def test_psnr_mask_uses_only_masked_pixels(pair):
    ref, img = pair
    m = np.zeros(ref.shape[:2], bool)
    m[10:20, 5:30] = True
    img2 = img.copy()
    img2[~m] = 1.0 - ref[~m]          # outside the mask: no effect
    assert psnr(ref, img2, m).value == pytest.approx(psnr(ref[10:20, 5:30], img[10:20, 5:30]).value)
    assert psnr(ref, img2, m).pixels == 250
    with pytest.raises(ValueError, match="empty"):
        psnr(ref, img, np.zeros(ref.shape[:2], bool))


def test_psnr_identical_is_capped_and_uint8():
    ref = (np.arange(32 * 32 * 3) % 256).astype(np.uint8).reshape(32, 32, 3)
    r = psnr(ref, ref.copy())
    assert r.capped and r.value == 100.0
    assert psnr(ref, ref, mask=np.eye(32, dtype=bool), cap=60.0) == type(r)(60.0, True, 32)
    other = ref.copy()
    other[0, 0, 0] ^= 1
    assert psnr(ref, other).value == pytest.approx(peak_signal_noise_ratio(ref / 255, other / 255, data_range=1.0))


def test_psnr_decreases_with_noise():
    rng = np.random.default_rng(2)
    ref = rng.random((40, 40, 3))
    values = [psnr(ref, np.clip(ref + rng.normal(0, s, ref.shape), 0, 1)).value for s in (0.01, 0.03, 0.1, 0.3)]
    assert all(a > b for a, b in zip(values, values[1:], strict=False))


def test_ssim_wang_settings(pair):
    ref, img = pair
    direct = structural_similarity(ref, img, gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
                                   data_range=1.0, channel_axis=-1)
    assert ssim(ref, img) == pytest.approx(direct, rel=1e-12)
    assert ssim(ref, img, mask=np.ones(ref.shape[:2], bool)) == pytest.approx(direct, rel=1e-12)
    assert ssim(ref, ref) == pytest.approx(1.0)
    m = np.zeros(ref.shape[:2], bool)
    m[20:30, 20:40] = True
    assert ssim(ref, ref, mask=m) == pytest.approx(1.0)
    assert ssim(ref[..., 0], img[..., 0]) == pytest.approx(structural_similarity(
        ref[..., 0], img[..., 0], gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1.0))


def test_foveal_mask_area_and_radius():
    m = foveal_mask((400, 600), (300.0, 180.0), 50.0)
    assert m.sum() == pytest.approx(math.pi * 50 ** 2, rel=0.01)
    assert m[179, 299] and not m[179, 360]
    assert foveal_mask((100, 100), (0.0, 0.0), 20.0).sum() == pytest.approx(math.pi * 400 / 4, rel=0.05)
    # 7.5 deg radius (half the paper's 15 deg field); half the image height at fov_y / 2
    assert fovea_radius_px(50.0, 720) == pytest.approx(360 * math.tan(math.radians(7.5)) / math.tan(math.radians(25)))
    assert fovea_radius_px(30.0, 720, fovea_deg=15.0) == pytest.approx(360.0)


def test_salient_mask_is_top_quarter_of_fluid():
    rng = np.random.default_rng(3)
    s = rng.random((120, 160))
    s[:40] = np.nan          # background as NaN
    s[:, :20] = 0.0          # and as 0
    m = salient_mask(s)
    fluid = np.isfinite(s) & (s > 0)
    assert not m[~fluid].any()
    assert m.sum() / fluid.sum() == pytest.approx(0.25, abs=0.01)
    assert s[m].min() >= s[fluid & ~m].max()
    explicit = salient_mask(np.nan_to_num(s), fluid_mask=fluid, quantile=0.5)
    assert explicit.sum() / fluid.sum() == pytest.approx(0.5, abs=0.01)
    with pytest.raises(ValueError, match="no fluid"):
        salient_mask(np.full((8, 8), np.nan))


T1 = [dict(scene="single-dam", n_star=32000, method="lores", psnr_fovea=27.91, psnr_salient=28.07,
           psnr_overall=33.44, ssim_static=0.72, ssim_cumul=0.62),
      dict(scene="single-dam", n_star=32000, method="vip", psnr_fovea=29.88, psnr_salient=30.16, psnr_overall=34.19,
           ssim_static=0.76, ssim_cumul=None),
      dict(scene="single-dam", n_star=32000, method="hires", psnr_fovea=100.0, psnr_salient=100.0,
           psnr_overall=100.0, ssim_static=1.0, ssim_cumul=1.0, capped={"psnr_fovea", "psnr_salient", "psnr_overall"}),
      dict(scene="faucet", n_star=32000, method="fovfluid", psnr_fovea=32.86)]
T2 = [dict(scene="jet-impact", n_star=n, method=m, particles_mean=p, particles_std=s, ms_wall=ms, ms_model=ms / 2,
           fps_std_wall=7.3, tau_wall=-6.83, speedup_wall=sp, speedup_model=None)
      for n in (16000, 32000)
      for m, p, s, ms, sp in (("lores", n, 0.0, 19.7, 3.03), ("vip", 159600.0, 38000.0, 48.6, 1.23),
                              ("hires", 8 * n, 0.0, 59.7, 1.0))]


def test_table1_files(tmp_path):
    paths = write_table1(T1, tmp_path, "machine: test, backend: cpu")
    md = paths["md"].read_text(encoding="utf-8")
    for s in ("LoRes", "FovFluid", "Ours", "Ours-TSp", "HiRes", "SingleDam", "Faucet", "PSNR@fov ↑",
              "SSIM-cumul ↑", "27.91", "30.16", "100.00†", "capped", "machine: test, backend: cpu"):
        assert s in md
    assert "| method | LoRes | FovFluid | Ours | Ours-TSp | HiRes |" in md
    assert md.index("SingleDam") < md.index("Faucet")
    ssim_cumul = next(line for line in md.splitlines() if line.startswith("| SSIM-cumul"))
    assert ssim_cumul.split("|")[2:7] == [" 0.620 ", " – ", " – ", " – ", " 1.000 "]
    rows = list(csv.DictReader(paths["csv"].open(encoding="utf-8")))
    assert [r["method"] for r in rows] == ["lores", "vip", "hires", "fovfluid"]
    assert float(rows[0]["psnr_salient"]) == 28.07 and rows[1]["ssim_cumul"] == ""
    assert rows[2]["capped"] == "psnr_fovea;psnr_overall;psnr_salient"
    js = json.loads(paths["json"].read_text(encoding="utf-8"))
    assert js["header"] == "machine: test, backend: cpu"
    assert {k: v for k, v in js["rows"][0].items() if v is not None} == {**T1[0], "capped": []}
    assert js["rows"][0]["psnr_fovea_ci_low"] is None and js["rows"][0]["n_seeds"] is None
    assert js["rows"][2]["capped"] == ["psnr_fovea", "psnr_overall", "psnr_salient"]
    assert not list(tmp_path.glob(".*tmp"))


def test_table2_files(tmp_path):
    paths = write_table2(T2, tmp_path, "machine: test, backend: cpu")
    md = paths["md"].read_text(encoding="utf-8")
    for s in ("JetImpact", "LoRes @16k", "HiRes @32k", "159.6±38.0k", "128k", "256k", "×3.03", "-6.83",
              "time (ms, wall) ↓", "time (ms, model) ↓", "PTPE@4.0 τ (wall) ↑", "speed-up (model) ↑"):
        assert s in md
    model_speedup = next(line for line in md.splitlines() if line.startswith("| speed-up (model)"))
    assert set(model_speedup.split("|")[2:-1]) == {" – "}
    rows = list(csv.DictReader(paths["csv"].open(encoding="utf-8")))
    assert len(rows) == 6 and rows[0]["n_star"] == "16000" and float(rows[1]["ms_model"]) == 24.3
    js = json.loads(paths["json"].read_text(encoding="utf-8"))
    assert js["rows"][1]["particles_mean"] == 159600.0 and js["rows"][1]["fps_std_model"] is None
    with pytest.raises(ValueError, match="unknown field"):
        write_table2([{**T2[0], "ms": 1.0}], tmp_path, "")
    with pytest.raises(ValueError, match="duplicate"):
        write_table2([T2[0], T2[0]], tmp_path, "")


def test_tables_carry_the_interval_over_seeds(tmp_path):
    """Mean, ci_low, ci_high and n_seeds in md, csv and json; a one-seed value beside several-seed
    ones shows n/a, a table of one seed shows no interval at all."""
    rows = [dict(scene="faucet", n_star=16000, method="vip", n_seeds=3, seeds=[0, 1, 2], psnr_overall=31.25,
                 psnr_overall_ci_low=30.5, psnr_overall_ci_high=32.0),
            dict(scene="faucet", n_star=16000, method="lores", n_seeds=1, seeds=[0], psnr_overall=29.0)]
    paths = write_table1(rows, tmp_path, "h")
    md = paths["md"].read_text(encoding="utf-8")
    line = next(ln for ln in md.splitlines() if ln.startswith("| PSNR@overall"))
    assert line.split("|")[2:4] == [" 29.00 [n/a] ", " – "] and " 31.25 [30.50, 32.00] " in line
    assert "## Faucet, n* = 16k (1-3 seeds)" in md and "[n/a]: one seed only, no interval." in md
    got = list(csv.DictReader(paths["csv"].open(encoding="utf-8")))
    assert got[1]["seeds"] == "0;1;2" and float(got[1]["psnr_overall_ci_high"]) == 32.0 and got[0]["psnr_overall_ci_low"] == ""
    js = json.loads(paths["json"].read_text(encoding="utf-8"))["rows"]
    assert js[1]["n_seeds"] == 3 and js[1]["psnr_overall_ci_low"] == 30.5 and js[0]["psnr_overall_ci_high"] is None
    md1 = write_table1([rows[1]], tmp_path, "h")["md"].read_text(encoding="utf-8")
    assert "29.00 |" in md1 and "[" not in md1.split("## ")[1] and "(1 seed)" in md1


def _image(h=72, w=96):
    y, x = np.mgrid[:h, :w]
    return np.stack([0.5 + 0.4 * np.sin(x / 7.0) * np.cos(y / 5.0), 0.3 + 0.2 * x / w, 0.6 - 0.3 * y / h], -1)


def test_flip_orders_distortions_and_masks():
    pytest.importorskip("flip_evaluator", reason="flip-evaluator is in the test extra; install .[test]")
    from scipy.ndimage import gaussian_filter
    from vipfluid.metrics import camera_ppd, flip, flip_map
    ref = _image()
    rng = np.random.default_rng(3)
    ppd = camera_ppd(50.0, ref.shape[0])
    assert ppd == pytest.approx(36 / math.tan(math.radians(25)) * math.pi / 180)
    assert flip(ref, ref, ppd) == 0.0 and flip((ref * 255).astype(np.uint8), (ref * 255).astype(np.uint8), ppd) == 0.0
    noise = [flip(ref, np.clip(ref + s * rng.standard_normal(ref.shape), 0, 1), ppd) for s in (0.01, 0.05, 0.2)]
    blur = [flip(ref, gaussian_filter(ref, (s, s, 0)), ppd) for s in (0.7, 1.5, 4.0)]
    assert 0 < noise[0] < noise[1] < noise[2] <= 1 and 0 < blur[0] < blur[1] < blur[2] <= 1
    # a distortion in the left half only: the right half's mean is ~0, the left half's carries it all
    test = ref.copy()
    test[:, :40] = np.clip(test[:, :40] + 0.2 * rng.standard_normal(test[:, :40].shape), 0, 1)
    err = flip_map(ref, test, ppd)
    left = np.zeros(ref.shape[:2], bool)
    left[:, :40] = True
    right = np.zeros_like(left)
    right[:, 60:] = True                         # away from the filters' reach across the edge
    assert flip(ref, test, ppd, mask=left) == pytest.approx(err[left].mean())
    assert flip(ref, test, ppd, mask=right) < 1e-3 < flip(ref, test, ppd, mask=left)
    assert flip(ref, test, ppd, mask=left) > flip(ref, test, ppd) > flip(ref, test, ppd, mask=right)
    with pytest.raises(ValueError, match="empty"):
        flip(ref, test, ppd, mask=np.zeros_like(left))
    with pytest.raises(ValueError, match="shapes differ"):
        flip(ref, test[:, :50], ppd)


def test_format_count():
    assert format_count(53200, 18100) == "53.2±18.1k"
    assert format_count(16000, 0) == "16k"
    assert format_count(512, 40.2) == "512±40"
    assert format_count(None, None) == format_count(float("nan")) == "–"


def test_plots_write_pngs(tmp_path):
    rng = np.random.default_rng(4)
    series = {m: {"particles": rng.random(30) * 1e4, "ms": rng.random(30) * 40, "tau": rng.normal(0, 5, 30)}
              for m in ("vip", "lores", "hires")}
    p = plot_series(series, tmp_path / "series.png", title="SingleDam")
    assert iio.imread(p).shape[:2] == (80 + 220 * 3, 900)

    img, sal = rng.random((30, 40, 3)), rng.random((30, 40))
    sal[:10] = np.nan
    p = image_grid({"vip": {"0": img, "50": img}, "saliency": {"0": sal}}, tmp_path / "grid.png",
                   title="Figure 7", cell_width=80)
    assert iio.imread(p).shape[:2] == (48 + 2 * (60 + 4) + 4, 120 + 2 * (80 + 4) + 4)
    # a row label longer than the 120 px margin widens it instead of being cut at the left edge
    p = image_grid([[img], [img]], tmp_path / "long.png", row_labels=["Ours-TSp saliency", "a much longer row label"],
                   cell_width=40)
    a = iio.imread(p)[..., :3]
    assert a.shape[1] > 120 + 44 + 4 and (a[:, :3] > 250).all()
    p = image_grid([[img, (img * 255).astype(np.uint8)]], tmp_path / "rows.png", cell_width=40)
    assert iio.imread(p).shape[:2] == (30 + 8, 2 * 44 + 4)

    p = ptpe_heatmap(tmp_path / "ptpe.png", points={"Ours": (33.4, 9.6), "HiRes": (5.0, 1.0)})
    a = iio.imread(p)
    assert a.shape[:2] == (560, 760) and a[..., :3].std() > 10
    assert (tmp_path / "series.png").stat().st_size > 5000
