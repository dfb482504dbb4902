"""`vipfluid eval` (§5.2): the quick preset end to end, resumability, bad input."""
import json
import math

import numpy as np
import pytest

from vipfluid.cli import main
from vipfluid.config import ConfigError
from vipfluid.eval import eval_config
from vipfluid.eval.harness import run_eval
from vipfluid.eval.layout import job_dir


def test_config_errors_are_one_line(tmp_path, capsys):
    for argv, field in [(["--preset", "fast"], "preset"), (["--methods", "lores,nope,hires"], "methods"),
                        (["--methods", "lores,vip"], "hires"), (["--frames", "10", "--checkpoint", "8"], "checkpoint"),
                        (["--scenes", "no-such-scene"], "scene")]:
        assert main(["eval", "--out", str(tmp_path / "e"), "--quiet", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("vipfluid: error:") and field in err and "\n" not in err
    assert not (tmp_path / "e").exists()        # nothing written before the input was checked


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    cfg = eval_config("quick")
    return cfg, out, run_eval(cfg, out, progress=False)


def test_quick_preset_tables_are_complete_and_sane(quick):
    cfg, out, s = quick
    t1 = {r["method"]: r for r in json.loads((out / "table1.json").read_text())["rows"]}
    t2 = {r["method"]: r for r in json.loads((out / "table2.json").read_text())["rows"]}
    assert set(t1) == set(t2) == set(cfg.methods)
    h = t1["hires"]
    assert set(h["capped"]) == {"psnr_fovea", "psnr_salient", "psnr_overall"} and h["ssim_static"] == 1.0
    for m, r in t1.items():
        for k in ("psnr_fovea", "psnr_salient", "psnr_overall", "ssim_static", "ssim_cumul"):
            assert r[k] is not None and math.isfinite(r[k]), (m, k)
        if m != "hires":
            assert not r["capped"] and 10 < r["psnr_overall"] < 60 and 0 < r["ssim_cumul"] < 1
    # The quick preset's salient region is ~700 px (n* = 500, 40 frames). vip led LoRes there on
    # an AMD EPYC; on an Intel Xeon LoRes led by 0.05 dB (22.24 against 22.19): the CPUs' float
    # results differ and the runs diverge. LoRes must not be clearly better; at the paper preset
    # vip leads by 0.5 dB on SingleDam (docs/results/eval-paper-16000/). vip's spray
    # (docs/results/vip-adapt-energy.md) is why the lead is this small.
    assert t1["lores"]["psnr_salient"] < t1["vip"]["psnr_salient"] + 0.25
    assert t2["hires"]["particles_mean"] > t2["vip"]["particles_mean"] > t2["lores"]["particles_mean"]
    for m, r in t2.items():
        assert r["ms_wall"] > 0 and r["ms_model"] > 0 and r["tau_model"] is not None
        assert (r["speedup_wall"] is None) == (m == "hires")
    tag = f"single-dam@{cfg.n_stars[0]}"
    names = {p.name for p in (out / "compare" / tag).iterdir()}
    assert {"reference.png", *(f"{m}.png" for m in cfg.methods)} <= names
    report = (out / "report.md").read_text()
    for link in ("table1.md", "table2.md", f"figures/{tag}-figure7.png", f"figures/{tag}-figure8.png",
                 f"figures/{tag}-figure6.png", f"figures/{tag}-series.png"):
        assert link in report
        if link.startswith("figures"):
            assert (out / link).stat().st_size > 10_000
    assert "Ours-TSp" in (out / "table1.md").read_text() and "HiRes" in (out / "table2.md").read_text()
    # the salient region is the top quarter of the fluid by the reference's F, not the ties of s = 1
    import imageio.v3 as iio
    rank = np.load(job_dir(out, "single-dam", cfg.n_stars[0], "hires") / "saliency_rank.npy")
    mask = iio.imread(out / "compare" / tag / "mask-salient.png")[..., 0] > 127
    assert mask.shape == rank.shape and not mask[~np.isfinite(rank)].any()
    assert 0.25 <= mask.sum() / np.isfinite(rank).sum() < 0.27
    assert "ranked by the HiRes saliency F" in (out / "table1.md").read_text()
    assert "paper.md" in report and "in all (sum of their run_s)" in report
    paper = (out / "paper.md").read_text()
    assert "| PSNR@salient |" in paper and "| runtime num. |" not in paper     # the paper has no n* = 500 row


def test_eval_resumes_and_refuses_another_configuration(quick):
    cfg, out, _ = quick
    before = (out / "table2.json").read_text()
    d = job_dir(out, cfg.scenes[0], cfg.n_stars[0], "lores")
    stamp = (d / "result.json").stat().st_mtime_ns
    (job_dir(out, cfg.scenes[0], cfg.n_stars[0], "fovfluid") / "result.json").unlink()   # an interrupted run
    run_eval(cfg, out, progress=False)
    assert (d / "result.json").stat().st_mtime_ns == stamp                             # finished: not recomputed
    assert (job_dir(out, cfg.scenes[0], cfg.n_stars[0], "fovfluid") / "result.json").exists()
    assert json.loads((out / "table2.json").read_text())["rows"][0]["method"] == json.loads(before)["rows"][0]["method"]
    with pytest.raises(ConfigError, match="another configuration"):
        run_eval(eval_config("quick", frames=50), out, progress=False)


def test_paper_ordering_lists_only_reversed_pairs():
    from vipfluid.eval.paper import TABLE1, TABLE2, comparison_markdown, order_diff
    paper = {"lores": 1.0, "fovfluid": 2.0, "vip": 3.0, "vip-tsp": 3.0}
    assert order_diff({"lores": 5.0, "fovfluid": 6.0, "vip": 7.0, "vip-tsp": 6.5}, paper) == []   # scale-free
    assert order_diff({"lores": 1.0, "fovfluid": 3.0, "vip": 2.0, "vip-tsp": 2.0}, paper) == [
        "FovFluid > Ours (paper <)", "FovFluid > Ours-TSp (paper <)"]
    assert order_diff({"lores": 1.0, "fovfluid": 1.0, "vip": None}, paper) == []         # ties, missing values
    # the transcription: Table 2's speed-up is HiRes time / the method's, to the paper's rounding
    for key, t in TABLE2.items():
        for ms, sp in zip(t["ms"][:4], t["speedup"][:4]):
            assert abs(t["ms"][4] / ms - sp) < 0.015, key
    assert set(TABLE1) == {s for s, _ in TABLE2}
    t1 = [{"scene": "faucet", "n_star": 16000, "method": m, "psnr_fovea": v, "psnr_salient": v, "psnr_overall": v,
           "ssim_static": 0.5, "ssim_cumul": 0.5} for m, v in zip(("lores", "fovfluid", "vip", "vip-tsp", "hires"),
                                                                 (30.0, 29.0, 31.0, 31.0, 100.0))]
    md = comparison_markdown(t1, [])
    assert "## Faucet, n* = 16k" in md
    assert "| PSNR@fov | 30.00 / 29.00 / 31.00 / 31.00 | 31.89 / 32.86 / 32.90 / 32.72 | differs: LoRes > FovFluid" in md
