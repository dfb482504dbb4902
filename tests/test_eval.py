"""`vipfluid eval` (§5.2): the quick preset end to end, resumability, bad input, seeds and their
intervals, the old single-seed layout, the Dask executor against the local one."""
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vipfluid.cli import main
from vipfluid.config import ConfigError
from vipfluid.eval import eval_config
from vipfluid.eval.harness import run_eval
from vipfluid.eval.layout import job_dir

pytestmark = pytest.mark.slow   # the evaluation pipeline (one process per job): make test-all


def test_config_errors_are_one_line(tmp_path, capsys):
    for argv, field in [(["--preset", "fast"], "preset"), (["--methods", "lores,nope,hires"], "methods"),
                        (["--methods", "lores,vip"], "hires"), (["--frames", "10", "--checkpoint", "8"], "checkpoint"),
                        (["--scenes", "no-such-scene"], "scene"), (["--seeds", "0"], "seeds"),
                        (["--seeds", "2,2"], "seeds"), (["--seed", "3", "--seeds", "4,5"], "seed"),
                        (["--workers", "2"], "workers"), (["--executor", "dask", "--workers", "0"], "workers"),
                        (["--preset", "quick", "--frames", "8", "--checkpoint", "2"], "figure_every")]:
        assert main(["eval", "--out", str(tmp_path / "e"), "--quiet", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("vipfluid: error:") and field in err and "\n" not in err
    assert not (tmp_path / "e").exists()        # nothing written before the input was checked


def test_missing_extra_is_one_line(tmp_path, capsys, monkeypatch):
    """FLIP (always) and the dask executor need the eval extra: one line naming it, nothing written."""
    for module, argv in (("flip_evaluator", []), ("distributed", ["--executor", "dask"])):
        with monkeypatch.context() as mp:
            mp.setitem(sys.modules, module, None)            # import fails
            assert main(["eval", "--out", str(tmp_path / "e"), "--quiet", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert "vipfluid[eval]" in err and "\n" not in err, err
        assert not (tmp_path / "e").exists()


def test_seeds_config_and_jobs():
    from vipfluid.eval.harness import jobs
    assert eval_config("quick", seeds=3).seed_list == [0, 1, 2]
    assert eval_config("quick", seeds=3, seed=4).seed_list == [4, 5, 6]
    c = eval_config("quick", seeds=[7, 3])
    assert c.seed == 7 and c.seed_list == [7, 3]
    assert eval_config("quick", seeds=3).identity() == eval_config("quick", seeds=[0, 1, 2]).identity()
    assert eval_config("quick").seed_list == [0]                     # default: one seed, seed 0 (as before seeds)
    assert jobs(eval_config("quick", seeds=2, methods=["hires", "lores"])) == [
        ("single-dam", 500, 0, "hires"), ("single-dam", 500, 0, "lores"),
        ("single-dam", 500, 1, "hires"), ("single-dam", 500, 1, "lores")]
    assert job_dir("O", "single-dam", 500, 1, "vip").as_posix() == "O/runs/single-dam@500/seed1/vip"


def test_seeds_at_an_n_star_runs_the_first_seeds_only(tmp_path):
    """--seeds 3 --seeds-at 32000:1 (the paper rerun: 3 seeds at Table 2's n*, 1 at Table 1's):
    the jobs, the checks on it, and a stored evaluation that grows by an n* or a scene resumes."""
    from vipfluid.eval.harness import jobs, prepare
    c = eval_config("quick", n_stars=[500, 800], seeds=3, seeds_at={800: 1}, methods=["hires"])
    assert c.seeds_for(500) == [0, 1, 2] and c.seeds_for(800) == [0]
    assert jobs(c) == [("single-dam", 500, s, "hires") for s in (0, 1, 2)] + [("single-dam", 800, 0, "hires")]
    assert eval_config("quick", seeds=[5, 2], seeds_at={500: 1}).seeds_for(500) == [5]
    from vipfluid.eval.config import EvalConfig
    assert EvalConfig.model_validate(c.model_dump(mode="json")).seeds_for(800) == [0]     # eval.json round trip
    for bad, text in (({900: 1}, "not one of n_stars"), ({500: 4}, "has 3"), ({500: 0}, "seeds_at")):
        with pytest.raises(ConfigError, match=text):
            eval_config("quick", n_stars=[500, 800], seeds=3, seeds_at=bad)
    out = tmp_path / "e"
    prepare(eval_config("quick", seeds=1), out, force=False)
    (job_dir(out, "single-dam", 500, 0, "hires")).mkdir(parents=True)
    (job_dir(out, "single-dam", 500, 0, "hires") / "result.json").write_text("{}")
    prepare(eval_config("quick", n_stars=[500, 800], seeds=3, seeds_at={800: 1}), out, force=False)
    assert (job_dir(out, "single-dam", 500, 0, "hires") / "result.json").exists()
    prepare(eval_config("quick", methods=["hires", "lores"]), out, force=False)     # fewer methods: a subset
    assert (job_dir(out, "single-dam", 500, 0, "hires") / "result.json").exists()
    with pytest.raises(ConfigError, match="another configuration"):       # a setting of the runs themselves
        prepare(eval_config("quick", n_stars=[500, 800], width=200), out, force=False)
    with pytest.raises(SystemExit) as e:                                     # argparse: usage and one error line
        main(["eval", "--out", str(tmp_path / "f"), "--quiet", "--seeds-at", "32000"])
    assert e.value.code == 2 and not (tmp_path / "f").exists()


def test_old_single_seed_layout_is_moved_and_seeds_may_grow(tmp_path):
    """An evaluation made before seeds (runs/SCENE@N/METHOD/, eval.json without seeds or layout)
    resumes: its runs move to runs/SCENE@N/seedS/; a config that differs otherwise is refused;
    adding seeds to an evaluation keeps its runs."""
    from vipfluid.eval.harness import prepare
    cfg = eval_config("quick", seed=3)
    old = cfg.model_dump(mode="json")
    old.pop("seeds")
    out = tmp_path / "e"
    (out / "runs" / "single-dam@500" / "hires").mkdir(parents=True)
    (out / "runs" / "single-dam@500" / "hires" / "result.json").write_text("{}")
    (out / "runs" / "single-dam@500" / "hires.log").write_text("log")
    (out / "compare" / "single-dam@500").mkdir(parents=True)
    (out / "compare" / "single-dam@500" / "hires.png").write_bytes(b"")
    (out / "eval.json").write_text(json.dumps({"config": old}))
    with pytest.raises(ConfigError, match="another configuration"):
        prepare(eval_config("quick", seed=3, frames=50), out, force=False)
    prepare(cfg, out, force=False)
    assert (job_dir(out, "single-dam", 500, 3, "hires") / "result.json").exists()
    assert (out / "runs" / "single-dam@500" / "seed3" / "hires.log").exists()
    assert not (out / "runs" / "single-dam@500" / "hires").exists()
    assert not (out / "compare" / "single-dam@500" / "hires.png").exists()     # rewritten per seed by the report
    assert json.loads((out / "eval.json").read_text())["layout"] == "runs/SCENE@N/seedS/METHOD"
    prepare(eval_config("quick", seeds=[3, 4]), out, force=False)                # more seeds: the same runs
    assert (job_dir(out, "single-dam", 500, 3, "hires") / "result.json").exists()
    # --report on an old directory moves its runs too (then finds this one unfinished)
    old_dir = tmp_path / "old"
    (old_dir / "runs" / "single-dam@500" / "lores").mkdir(parents=True)
    (old_dir / "eval.json").write_text(json.dumps({"config": old}))
    with pytest.raises(ConfigError, match="no finished"):
        run_eval(cfg, old_dir, report_only=True)
    assert job_dir(old_dir, "single-dam", 500, 3, "lores").is_dir()


def test_mean_over_seeds_and_its_interval():
    from vipfluid.eval.report import over_seeds
    from vipfluid.metrics.stats import mean_ci
    assert mean_ci([2.0]) == (2.0, None, None)                        # one seed: no interval, never invented
    assert mean_ci([1.0, None]) == mean_ci([1.0, float("nan")]) == (None, None, None)
    m, lo, hi = mean_ci([1.0, 3.0])                                   # s = sqrt(2), t(0.975, 1) = 12.7062
    assert m == 2.0 and hi - m == pytest.approx(12.7062047 * 1.0, rel=1e-6) and m - lo == pytest.approx(hi - m)
    m, lo, hi = mean_ci([1.0, 2.0, 3.0])                              # s = 1, t(0.975, 2) = 4.3027
    assert m == 2.0 and hi - m == pytest.approx(4.30265273 / math.sqrt(3), rel=1e-6)
    assert mean_ci([5.0, 5.0, 5.0]) == (5.0, 5.0, 5.0)
    rows = {s: {"scene": "faucet", "n_star": 16000, "method": "vip", "psnr_overall": v, "capped": c}
            for s, v, c in ((0, 30.0, []), (1, 32.0, ["psnr_fovea"]))}
    r = over_seeds(rows, ("psnr_overall",))
    assert (r["n_seeds"], r["seeds"], r["psnr_overall"], r["capped"]) == (2, [0, 1], 31.0, ["psnr_fovea"])
    assert r["psnr_overall_ci_low"] < 30.0 and r["psnr_overall_ci_high"] > 32.0


def test_table2s_energy_is_the_last_quarters_mean_over_hiress_and_absent_where_not_recorded():
    from vipfluid.eval.report import energy_ratio, perf_row
    tc = {"clock": "model", "clock_c0_ms": 5.0, "clock_c1_us": 0.2, "clock_c2_us": 0.02, "ptpe_a": 4.0, "ptpe_b": 0.5}

    def run(ke):                 # 8 frames: the last quarter is frames 7 and 8
        rows = [{"frame": f, "particles": 1000, "wall_ms": 10.0, "tau": None, "active_fraction": 1.0,
                 **({} if ke is None else {"kinetic_energy": ke(f)})} for f in range(1, 9)]
        return {"scene": "single-dam", "n_star": 500, "method": "vip", "seed": 0, "temporal": tc, "rows": rows}
    ref, hot = perf_row(run(lambda f: 2.0)), perf_row(run(lambda f: float(f)))
    assert ref["_ke_mean"] == 2.0 and hot["_ke_mean"] == 7.5 and energy_ratio(hot, ref) == 3.75
    old = perf_row(run(None))                  # a run recorded before the eval kept the energy
    assert old["_ke_mean"] is None and energy_ratio(old, ref) is None and energy_ratio(ref, old) is None
    partial = run(lambda f: 2.0)
    del partial["rows"][-1]["kinetic_energy"]
    assert perf_row(partial)["_ke_mean"] is None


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
    # one seed: the value and no interval, never an invented one
    for r in list(t1.values()) + list(t2.values()):
        assert r["n_seeds"] == 1 and r["seeds"] == [0]
        assert r["psnr_overall" if "psnr_overall" in r else "ms_model"] is not None
        assert all(v is None for k, v in r.items() if k.endswith(("_ci_low", "_ci_high")))
    # FLIP from the kept PNGs: 0 for HiRes against itself, a positive error for every other method
    assert h["flip_fovea"] == h["flip_salient"] == h["flip_overall"] == 0.0
    for m, r in t1.items():
        if m != "hires":
            assert all(0 < r[f"flip_{k}"] < 1 for k in ("fovea", "salient", "overall")), m
    assert "FLIP@salient ↓" in (out / "table1.md").read_text() and "[" not in (out / "table1.md").read_text().split("## ")[1]
    for m, r in t1.items():
        for k in ("psnr_fovea", "psnr_salient", "psnr_overall", "ssim_static", "ssim_cumul"):
            assert r[k] is not None and math.isfinite(r[k]), (m, k)
        if m != "hires":
            assert not r["capped"] and 10 < r["psnr_overall"] < 60 and 0 < r["ssim_cumul"] < 1
    # The quick preset's salient region is ~700 px (n* = 500, 40 frames). vip led LoRes there on
    # an AMD EPYC; on an Intel Xeon LoRes led by 0.05 dB (22.24 against 22.19): the CPUs' float
    # results differ and the runs diverge. LoRes must not be clearly better; at the paper preset
    # vip leads LoRes by 1.9 dB on SingleDam (docs/results/eval-paper/, n* = 16k, seed 0). vip's spray
    # (docs/results/vip-adapt-energy.md) is why the lead is this small.
    assert t1["lores"]["psnr_salient"] < t1["vip"]["psnr_salient"] + 0.25
    assert t2["hires"]["particles_mean"] > t2["vip"]["particles_mean"] > t2["lores"]["particles_mean"]
    for m, r in t2.items():
        assert r["ms_wall"] > 0 and r["ms_model"] > 0 and r["tau_model"] is not None
        assert (r["speedup_wall"] is None) == (m == "hires")
    # kinetic energy over the last quarter of the frames against HiRes's, from every frame's record
    res = {m: json.loads((job_dir(out, "single-dam", cfg.n_stars[0], 0, m) / "result.json").read_text())
           for m in cfg.methods}
    ke = {m: np.mean([x["kinetic_energy"] for x in r["rows"][len(r["rows"]) * 3 // 4:]]) for m, r in res.items()}
    assert ke["hires"] > 0 and all(math.isfinite(x["kinetic_energy"]) for r in res.values() for x in r["rows"])
    for m, r in t2.items():
        assert r["ke_ratio"] == pytest.approx(ke[m] / ke["hires"]) and 0.2 < r["ke_ratio"] < 5, m
    assert "kinetic energy / HiRes's" in (out / "table2.md").read_text()
    # Figure 8's views of the compared frame: every method's levels, vip's saliency
    for m in cfg.methods:
        d = job_dir(out, "single-dam", cfg.n_stars[0], 0, m)
        assert (d / "compare-level.png").exists() == (m != "hires"), m
        assert (d / "compare-saliency.png").exists() == (m in ("vip", "vip-tsp")), m
    tag = f"single-dam@{cfg.n_stars[0]}"
    names = {p.name for p in (out / "compare" / tag / "seed0").iterdir()}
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
    rank = np.load(job_dir(out, "single-dam", cfg.n_stars[0], 0, "hires") / "saliency_rank.npy")
    mask = iio.imread(out / "compare" / tag / "seed0" / "mask-salient.png")[..., 0] > 127
    assert mask.shape == rank.shape and not mask[~np.isfinite(rank)].any()
    assert 0.25 <= mask.sum() / np.isfinite(rank).sum() < 0.27
    assert "ranked by the HiRes saliency F" in (out / "table1.md").read_text()
    assert "paper.md" in report and "in all (sum of their run_s)" in report
    paper = (out / "paper.md").read_text()
    assert "| PSNR@salient |" in paper and "| runtime num. |" not in paper     # the paper has no n* = 500 row


def test_every_group_carries_the_shift_check_and_paper_md_says_which_orderings_are_finer(quick):
    """The shift check (eval-shift-floor.md): HiRes's frames 2, 5, 10 after its reference scored
    against it in Table 1's regions, kept in the group file and set against each ordering."""
    from vipfluid.eval.groups import group_file
    from vipfluid.eval.report import SHIFT_FRAMES, shift_check
    cfg, out, _ = quick
    g = json.loads(group_file(out, "single-dam", cfg.n_stars[0], 0).read_text())
    fit = [str(k) for k in SHIFT_FRAMES if cfg.compare_frame + k <= cfg.frames]       # quick: 40 frames
    assert sorted(g["shift"], key=int) == fit and len(fit) >= 2
    for k, q in g["shift"].items():
        assert 10 < q["psnr_overall"] < 60 and 0 < q["flip_salient"] < 1 and 0 < q["ssim_static"] < 1, k
    # the same numbers from the kept frames; and none from frames that are not this reference's
    from vipfluid.eval.job import quality_masks, salient_rank
    from vipfluid.metrics import camera_ppd, fovea_radius_px, read_png
    from vipfluid.scenes import load_scene
    ref_dir = job_dir(out, "single-dam", cfg.n_stars[0], 0, "hires")
    ref = read_png(ref_dir / "reference.png")
    meta = json.loads((ref_dir / "reference.json").read_text())
    H, W = ref.shape[:2]
    gaze = (meta["gaze_uv"][0] * W, meta["gaze_uv"][1] * H)
    fov = load_scene("single-dam").camera.fov_y_deg
    fpx, ppd = fovea_radius_px(fov, H, cfg.fovea_deg), camera_ppd(fov, H)
    rank, _ = salient_rank(ref_dir)
    masks = quality_masks((H, W), rank, gaze, fpx)
    assert shift_check(cfg, ref_dir, ref, rank, gaze, fpx, ppd, masks) == g["shift"]
    other = ref.copy()
    other[0, 0] ^= 1
    assert shift_check(cfg, ref_dir, other, rank, gaze, fpx, ppd, masks) is None
    paper = (out / "paper.md").read_text()
    assert "## How fine the orderings are: the shift check" in paper
    assert "Shift check: HiRes k frames after its reference, against it (seeds 0)" in paper
    assert "| spread (a seed's largest - smallest, mean over seeds) |" in paper
    assert "finer than the shift check:" in paper


def test_an_ordering_is_finer_than_the_shift_check_where_its_gap_is_below_the_spread():
    from vipfluid.eval.paper import fineness, shift_markdown, shift_spread
    t1 = [{"scene": "faucet", "n_star": 16000, "method": m, "psnr_salient": v, "psnr_fovea": v}
          for m, v in (("lores", 20.0), ("fovfluid", 21.0), ("vip", 21.3))]
    from vipfluid.eval.report import shift_rows
    # two seeds whose k order differently: the spread is each seed's, averaged (0.8 and 0.6)
    per_seed = {1: {"2": {"psnr_salient": 23.0, "psnr_fovea": 23.0}, "5": {"psnr_salient": 22.5, "psnr_fovea": 22.5},
                    "10": {"psnr_salient": 22.2, "psnr_fovea": 22.2}},
                2: {"2": {"psnr_salient": 22.0, "psnr_fovea": 22.0}, "5": {"psnr_salient": 22.6, "psnr_fovea": 22.6},
                    "10": {"psnr_salient": 22.3, "psnr_fovea": 22.3}},
                0: None}                                                # a group made before the check
    shift = shift_rows("faucet", 16000, per_seed)
    assert [r["k"] for r in shift] == [2, 5, 10, "spread"] and shift[0]["seeds"] == [1, 2]
    assert shift[0]["psnr_salient"] == pytest.approx(22.5)
    assert shift_spread(shift, "faucet", 16000, "psnr_salient") == pytest.approx(0.7)   # not 22.5 - 22.4
    v = {(f["metric"], f["a"], f["b"]): f["verdict"] for f in fineness(t1, shift)}
    assert v[("psnr_salient", "vip", "fovfluid")] == "finer"            # 0.3 < 0.7
    assert v[("psnr_salient", "fovfluid", "lores")] == "coarser"        # 1.0 > 0.7
    assert v[("psnr_fovea", "vip", "fovfluid")] == "finer"
    assert {f["verdict"] for f in fineness(t1, [])} == {"–"}           # a group made before the check
    text = "\n".join(shift_markdown(t1, shift))
    assert "| Ours ≥ FovFluid, PSNR@salient | finer (gap 0.30, spread 0.70) |" in text
    assert "At n* = 16k, finer than the shift check: 2 of the 3 orderings with one." in text


def test_eval_resumes_and_refuses_another_configuration(quick):
    cfg, out, _ = quick
    before = (out / "table2.json").read_text()
    d = job_dir(out, cfg.scenes[0], cfg.n_stars[0], 0, "lores")
    stamp = (d / "result.json").stat().st_mtime_ns
    (job_dir(out, cfg.scenes[0], cfg.n_stars[0], 0, "fovfluid") / "result.json").unlink()   # an interrupted run
    run_eval(cfg, out, progress=False)
    assert (d / "result.json").stat().st_mtime_ns == stamp                             # finished: not recomputed
    assert (job_dir(out, cfg.scenes[0], cfg.n_stars[0], 0, "fovfluid") / "result.json").exists()
    assert json.loads((out / "table2.json").read_text())["rows"][0]["method"] == json.loads(before)["rows"][0]["method"]
    # a run with an older comparison (no compare_version) is compared again, its run kept; the
    # comparison has a Simulation of its own, so it gives the same Table 1 values again
    from vipfluid.eval.job import COMPARE_VERSION
    v = job_dir(out, cfg.scenes[0], cfg.n_stars[0], 0, "vip") / "result.json"
    old = json.loads(v.read_text())
    v.write_text(json.dumps({k: x for k, x in old.items() if k != "compare_version"}))
    run_eval(cfg, out, progress=False)
    new = json.loads(v.read_text())
    assert new["compare_version"] == COMPARE_VERSION and new["rows"] == old["rows"] and new["run_s"] == old["run_s"]
    assert new["quality"] == old["quality"]
    untimed = lambda rows: [{k: x for k, x in r.items() if k not in ("wall_ms", "adapt_ms")} for r in rows]  # noqa: E731
    assert untimed(new["compare_rows"]) == untimed(old["compare_rows"]) and len(new["compare_rows"]) == cfg.compare_after
    assert (v.parent.parent / "vip.recompare.log").exists()
    with pytest.raises(ConfigError, match="another configuration"):
        run_eval(eval_config("quick", frames=50), out, progress=False)


def test_a_saliency_override_in_the_job_spec_reaches_table1s_comparison(quick, tmp_path):
    """A ``saliency`` key in a job spec (job.make_spec) is the SaliencyConfig of the comparison's
    Simulation; the harness's specs have none (scripts/eval_reading_check.py uses the key)."""
    from vipfluid.eval import job
    cfg, out, _ = quick
    d = job_dir(out, cfg.scenes[0], cfg.n_stars[0], 0, "vip")
    spec = json.loads((d / "spec.json").read_text())
    assert "saliency" not in spec
    published = json.loads((d / "result.json").read_text())
    assert published["compare_saliency"]["term_balance"] == "fixed"          # the default (saliency-absolute.md)
    fov = json.loads((job_dir(out, cfg.scenes[0], cfg.n_stars[0], 0, "fovfluid") / "result.json").read_text())
    assert fov["compare_saliency"] is None                     # FovFluid's targets use no saliency
    assert "saliency" in job.make_spec(cfg, "single-dam", 500, 0, "vip", tmp_path, d, saliency={"alpha": 0.0})
    spec.update(dir=str(tmp_path), saliency={"term_balance": "raw", "alpha": 0.0})
    r = job.compare(spec, cfg, False)
    assert (r["compare_saliency"]["term_balance"], r["compare_saliency"]["alpha"]) == ("raw", 0.0)
    assert r["compare_rows"][-1]["particles_per_level"] != published["compare_rows"][-1]["particles_per_level"]
    assert (tmp_path / "compare.png").exists()


def test_paper_ordering_counts_a_pair_only_when_the_intervals_do_not_overlap():
    from vipfluid.eval.paper import comparison_markdown, order_compare, verdict
    paper = {"lores": 1.0, "fovfluid": 2.0, "vip": 3.0}
    ours = {"lores": (10.0, 9.0, 11.0), "fovfluid": (10.5, 10.0, 11.5), "vip": (12.5, 12.0, 13.0)}
    c = order_compare(ours, paper)
    assert c["tie"] == ["LoRes ~ FovFluid (paper <)"] and c["differ"] == []
    assert c["agree"] == ["LoRes < Ours", "FovFluid < Ours"]
    assert verdict(c) == "agrees; tie: LoRes ~ FovFluid (paper <)"
    ours["vip"] = (5.0, 4.0, 6.0)                                      # clearly below both, the paper has it above
    assert verdict(order_compare(ours, paper)) == ("differs: LoRes > Ours (paper <); FovFluid > Ours (paper <); "
                                                   "tie: LoRes ~ FovFluid (paper <)")
    assert verdict(order_compare({"lores": (1.0, None, None)}, paper)) == "–"      # nothing to compare
    # one seed (no interval): the single values are compared, equal ones tie
    assert verdict(order_compare({"lores": (1.0, None, None), "fovfluid": (1.0, None, None)}, paper)) == \
        "tie: LoRes ~ FovFluid (paper <)"
    t1 = [{"scene": "faucet", "n_star": 16000, "method": m, "psnr_fovea": v, "psnr_fovea_ci_low": v - 1,
           "psnr_fovea_ci_high": v + 1} for m, v in zip(("lores", "fovfluid", "vip", "vip-tsp"), (30.0, 29.5, 33.0, 33.5), strict=True)]
    line = next(ln for ln in comparison_markdown(t1, []).splitlines() if ln.startswith("| PSNR@fov"))
    assert line.startswith("| PSNR@fov | 30.00±1.00 / 29.50±1.00 / 33.00±1.00 / 33.50±1.00 |")
    # FovFluid 29.5±1 < Ours-TSp 33.5±1 against the paper's 32.86 > 32.72; the overlapping pairs tie
    assert line.endswith("| differs: FovFluid < Ours-TSp (paper >); tie: LoRes ~ FovFluid (paper <); "
                         "Ours ~ Ours-TSp (paper >) |")


def test_paper_ordering_lists_only_reversed_pairs():
    from vipfluid.eval.paper import TABLE1, TABLE2, comparison_markdown, order_diff
    paper = {"lores": 1.0, "fovfluid": 2.0, "vip": 3.0, "vip-tsp": 3.0}
    assert order_diff({"lores": 5.0, "fovfluid": 6.0, "vip": 7.0, "vip-tsp": 6.5}, paper) == []   # scale-free
    assert order_diff({"lores": 1.0, "fovfluid": 3.0, "vip": 2.0, "vip-tsp": 2.0}, paper) == [
        "FovFluid > Ours (paper <)", "FovFluid > Ours-TSp (paper <)"]
    assert order_diff({"lores": 1.0, "fovfluid": 1.0, "vip": None}, paper) == []         # ties, missing values
    # the transcription: Table 2's speed-up is HiRes time / the method's, to the paper's rounding
    for key, t in TABLE2.items():
        for ms, sp in zip(t["ms"][:4], t["speedup"][:4], strict=True):
            assert abs(t["ms"][4] / ms - sp) < 0.015, key
    assert set(TABLE1) == {s for s, _ in TABLE2}
    t1 = [{"scene": "faucet", "n_star": 16000, "method": m, "psnr_fovea": v, "psnr_salient": v, "psnr_overall": v,
           "ssim_static": 0.5, "ssim_cumul": 0.5} for m, v in zip(("lores", "fovfluid", "vip", "vip-tsp", "hires"),
                                                                 (30.0, 29.0, 31.0, 31.0, 100.0), strict=True)]
    md = comparison_markdown(t1, [])
    assert "## Faucet, n* = 16k" in md
    assert "| PSNR@fov | 30.00 / 29.00 / 31.00 / 31.00 | 31.89 / 32.86 / 32.90 / 32.72 | differs: LoRes > FovFluid" in md


def test_claims_are_checked_with_their_intervals():
    """paper.md's claims: Ours >= FovFluid >= LoRes (PSNR@salient, PSNR@overall; FLIP lower is
    better), Ours >= FovFluid in SSIM-static, Ours(-TSp) faster than HiRes; a claim holds or fails
    only where the intervals are apart, a tie otherwise."""
    from vipfluid.eval.paper import claims, claims_markdown, pair_verdict
    assert pair_verdict(2.0, 1.0) == "holds" and pair_verdict(1.0, 2.0) == "fails"
    assert pair_verdict((2.0, 1.5, 2.5), (1.8, 1.2, 1.9)) == "tie"            # intervals overlap
    assert pair_verdict((2.0, 1.95, 2.05), (1.8, 1.7, 1.9)) == "holds"
    assert pair_verdict(0.1, 0.2, higher_better=False) == "holds"            # FLIP: lower is better
    assert pair_verdict(None, 1.0) == "–"

    def r1(m, psnr, flip, ssim):
        return {"scene": "faucet", "n_star": 16000, "method": m, "psnr_salient": psnr, "psnr_overall": psnr,
                "flip_salient": flip, "ssim_static": ssim}

    t1 = [r1("lores", 20.0, 0.30, 0.70), r1("fovfluid", 21.0, 0.20, 0.80), r1("vip", 22.0, 0.25, 0.80)]
    t2 = [{"scene": "faucet", "n_star": 16000, "method": m, "speedup_wall": sw, "speedup_model": sm,
           "tau_neg_share": tn, "active_mean": am}
          for m, sw, sm, tn, am in (("vip", 1.5, 1.2, 0.0, 1.0), ("vip-tsp", 0.9, 1.3, 0.25, 0.8))]
    v = {(c["metric"], c["a"], c["b"]): c["verdict"] for c in claims(t1, t2)}
    assert v[("psnr_salient", "vip", "fovfluid")] == "holds" and v[("flip_salient", "vip", "fovfluid")] == "fails"
    assert v[("flip_salient", "fovfluid", "lores")] == "holds" and v[("ssim_static", "vip", "fovfluid")] == "tie"
    assert v[("speedup_wall", "vip-tsp", "hires")] == "fails" and v[("speedup_model", "vip", "hires")] == "holds"
    assert v[("tsp", "vip-tsp", "vip")] == "differs from Ours"
    from vipfluid.eval.paper import _tsp_verdict
    assert _tsp_verdict(0.0, 1.0) == "same as Ours: τ never < 0" and "did not act" in _tsp_verdict(0.1, 1.0)
    text = "\n".join(claims_markdown(t1, t2))
    assert "FLIP@salient: Ours ≤ FovFluid | fails (0.2500 vs 0.2000)" in text
    assert "8 claims hold, 2 fail, 1 tie" in text and "At n* = 16k: 8 claims hold, 2 fail, 1 tie." in text
    # beside an earlier rerun: its counts on the scenes run here, and on all it ran, per n*
    from vipfluid.eval.paper import previous_markdown
    flipped = [{**r, "psnr_salient": 42.0 - r["psnr_salient"]} for r in t1]     # Ours < FovFluid < LoRes now
    other = [{**r, "scene": "single-dam"} for r in t1] + [{**r, "n_star": 32000} for r in t1]
    text = "\n".join(previous_markdown(t1, t2, flipped + other, [], "docs/results/old"))
    assert "## Beside the previous rerun (docs/results/old)" in text
    assert "| 16k | Faucet | 8 / 2 / 1 | 3 / 3 / 1 | 8 / 4 / 2 |" in text     # old Table 2: no speed-up rows
    assert "| 32k | none yet | – | – | 5 / 1 / 1 |" in text
    assert previous_markdown([], [], t1, t2, "x") == []


def test_further_checks_read_the_fovea_against_fovfluids_interval_and_the_energy_against_its_band():
    """paper.md's further checks: Ours's PSNR@fovea holds at or above the low end of FovFluid's
    interval; SSIM-cumul and particles by pair_verdict; kinetic energy inside 0.8-1.1x HiRes's;
    Ours-TSp against Ours on the model clock only where Ours's τ was < 0."""
    from vipfluid.eval.paper import comparison_markdown, further_checks

    def row(m, fov, lo, hi, cumul):
        return {"scene": "faucet", "n_star": 16000, "method": m, "psnr_fovea": fov, "psnr_fovea_ci_low": lo,
                "psnr_fovea_ci_high": hi, "ssim_cumul": cumul, "ssim_cumul_ci_low": None, "ssim_cumul_ci_high": None}

    def row2(m, parts, ke, neg, sm):
        return {"scene": "faucet", "n_star": 16000, "method": m, "particles_mean": parts, "ke_ratio": ke,
                "ke_ratio_ci_low": None if ke is None else ke - 0.05, "ke_ratio_ci_high": None if ke is None else ke + 0.05,
                "tau_neg_share": neg, "speedup_model": sm}

    t1 = [row("fovfluid", 26.0, 25.0, 27.0, 0.90), row("vip", 25.5, 25.2, 25.8, 0.92)]
    t2 = [row2("fovfluid", 70e3, 0.9, 0.0, 1.4), row2("vip", 60e3, 0.98, 0.0, 1.3), row2("vip-tsp", 60e3, 0.98, 0.0, 1.3)]
    v = {c["metric"]: c["verdict"] for c in further_checks(t1, t2)}
    assert v == {"fovea": "holds", "ssim_cumul": "holds", "particles": "fails", "ke": "holds", "tsp_model": "n/a (τ ≥ 0)"}
    t1[1].update(psnr_fovea=24.9, psnr_fovea_ci_low=24.7, psnr_fovea_ci_high=25.1)    # below FovFluid's interval
    t2[1].update(ke_ratio=0.78, ke_ratio_ci_low=0.73, ke_ratio_ci_high=0.83, tau_neg_share=0.5)   # straddles 0.8
    t2[2].update(speedup_model=1.4)                                 # τ < 0 for Ours now: Ours-TSp ahead
    v = {c["metric"]: c["verdict"] for c in further_checks(t1, t2)}
    assert (v["fovea"], v["ke"], v["tsp_model"]) == ("fails", "tie", "holds")
    t2[1].update(ke_ratio=0.5, ke_ratio_ci_low=0.45, ke_ratio_ci_high=0.55)
    t2[2].update(speedup_model=1.2)
    v = {c["metric"]: c["verdict"] for c in further_checks(t1, t2)}
    assert (v["ke"], v["tsp_model"]) == ("fails", "fails")
    t2[1].update(ke_ratio=None)                                      # a seed without the energy: no value
    assert {c["metric"]: c["verdict"] for c in further_checks(t1, t2)}["ke"] == "–"
    # ... unless some seeds recorded it: the check reads those, and says which
    from vipfluid.eval.report import over_recorded
    rec = over_recorded({0: {"ke_ratio": None}, 1: {"ke_ratio": 0.92}, 2: {"ke_ratio": 0.96}}, "ke_ratio")
    assert rec["ke_ratio_recorded_seeds"] == [1, 2] and rec["ke_ratio_recorded"] == pytest.approx(0.94)
    assert over_recorded({0: {"ke_ratio": None}}, "ke_ratio") == {}
    t2[1].update(rec)
    assert {c["metric"]: c["verdict"] for c in further_checks(t1, t2)}["ke"] == "tie"   # 0.94 ± 0.25
    assert "seed(s) 1, 2, the others did not record it" in comparison_markdown(t1, t2)
    t2[1].update({k: None for k in rec})
    md = comparison_markdown(t1, t2)
    assert "## Further checks" in md
    assert "| Ours's PSNR@fovea within FovFluid's interval or above | fails (24.90±0.20 vs 26.00±1.00) |" in md
    assert "At n* = 16k: 1 checks hold, 3 fail, 0 tie." in md


def test_a_wall_clock_speed_up_is_a_ratio_within_one_machine():
    """report.machines: runs on two boots (or CPUs) of a VM are two machines; their
    wall-clock speed-up is left out, and paper.md's claim reads the seeds on one machine."""
    from vipfluid.eval.paper import claims, claims_markdown
    from vipfluid.eval.report import machines, over_recorded
    a = {"host": "vm", "cpu": "AMD EPYC (family 25 model 1)", "boot_id": "b1"}
    assert machines([a, dict(a)]) == 1
    assert machines([a, {**a, "boot_id": "b2"}]) == 2                      # another boot
    assert machines([a, {**a, "cpu": "AMD EPYC (family 26 model 2)"}]) == 2
    old = {"host": "vm", "cpu": "AMD EPYC"}                                # made before boot ids
    assert machines([old, dict(old)]) == 1 and machines([old, a]) == 2
    seeds = {0: {"speedup_wall": None}, 1: {"speedup_wall": 1.30}, 2: {"speedup_wall": 1.34}}
    t2 = [{"scene": "faucet", "n_star": 32000, "method": "vip", "speedup_wall": None, "speedup_model": 1.3,
           **over_recorded(seeds, "speedup_wall")}]
    c = next(c for c in claims([], t2) if c["metric"] == "speedup_wall")
    assert c["seeds"] == [1, 2] and c["verdict"] == "holds"
    assert "seed(s) 1, 2, the others' runs were on more than one machine" in "\n".join(claims_markdown([], t2))
    t2 = [{"scene": "faucet", "n_star": 32000, "method": "vip", "speedup_wall": None, "speedup_model": 1.3}]
    text = "\n".join(claims_markdown([], t2))
    assert "– (no seed's runs were on one machine)" in text
    assert "At n* = 32k: 1 claims hold, 0 fail, 0 tie; 1 without a value (–), not counted." in text


def test_runs_of_one_seed_on_two_machines_get_no_wall_clock_speed_up(quick, tmp_path):
    """An evaluation resumed on another machine (or after a reboot): the seed's wall-clock
    speed-ups are left out of Table 2 and said to be, its model clock kept; the group file keeps
    each run's boot id."""
    import shutil

    from vipfluid.eval.groups import group_file
    from vipfluid.eval.report import aggregate
    cfg, out, _ = quick
    two = tmp_path / "two"
    shutil.copytree(out, two)
    res = job_dir(two, cfg.scenes[0], cfg.n_stars[0], 0, "hires") / "result.json"
    r = json.loads(res.read_text())
    assert r["boot_id"]                                    # recorded (Linux)
    res.write_text(json.dumps({**r, "boot_id": "another-boot"}))
    aggregate(cfg, two)
    t2 = {r["method"]: r for r in json.loads((two / "table2.json").read_text())["rows"]}
    assert all(r["speedup_wall"] is None and (r["speedup_model"] is None) == (m == "hires") for m, r in t2.items())
    assert "No wall-clock speed-up for single-dam@" in (two / "table2.md").read_text()
    g = json.loads(group_file(two, cfg.scenes[0], cfg.n_stars[0], 0).read_text())
    assert g["runs"]["hires"]["boot_id"] == "another-boot" and g["runs"]["lores"]["boot_id"] == r["boot_id"]


def test_merged_figures_keep_the_first_sources_figure_whatever_its_suffix(tmp_path):
    """A published figure is the JPEG of an evaluation directory's PNG: a later source's PNG of
    the same figure (another seed) must not join the first source's JPEG."""
    from vipfluid.eval.groups import _copy_figures
    pub, run, out = tmp_path / "pub", tmp_path / "run", tmp_path / "out"
    for d in (pub, run):
        (d / "figures").mkdir(parents=True)
    (pub / "figures" / "faucet@16000-figure8.jpg").write_bytes(b"seed 0")
    (run / "figures" / "faucet@16000-figure8.png").write_bytes(b"seed 1")
    (run / "figures" / "faucet@16000-series.png").write_bytes(b"seed 1 series")
    _copy_figures(pub, out, "faucet@16000")
    _copy_figures(run, out, "faucet@16000")
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["faucet@16000-figure8.jpg", "faucet@16000-series.png"]
    assert (out / "figures" / "faucet@16000-figure8.jpg").read_bytes() == b"seed 0"


def test_a_pause_file_holds_a_run_between_frames_and_its_wait_is_in_no_timing(quick, tmp_path, monkeypatch):
    """``touch OUT/PAUSE`` (executors.run_job passes its path to every job): the job waits before
    its next frame, and the wait is left out of run_s and of every frame's wall_ms, recorded as
    paused_s with the frames it came before; nothing else in the run changes."""
    import threading
    from vipfluid.eval import job
    cfg, out, _ = quick
    d = job_dir(out, cfg.scenes[0], cfg.n_stars[0], 0, "lores")
    before = json.loads((d / "result.json").read_text())
    assert before["paused_s"] == 0.0 and before["paused_before_frames"] == []
    pause = tmp_path / "PAUSE"
    pause.touch()
    monkeypatch.setenv(job.PAUSE_ENV, str(pause))
    # remove the file 2 s after the job starts to wait on it, however long its set-up (compiling)
    # takes: a spy that hands every call to the real hold
    real_hold, holding, resumed = job.hold_while_paused, threading.Event(), []

    def spy(pause_file, *a, **kw):
        if pause_file is not None and pause_file.exists():
            holding.set()
        waited = real_hold(pause_file, *a, **kw)
        if waited:
            resumed.append(time.perf_counter())
        return waited

    def release():
        holding.wait(600)
        time.sleep(2.0)
        pause.unlink()

    monkeypatch.setattr(job, "hold_while_paused", spy)
    threading.Thread(target=release, daemon=True).start()
    spec = json.loads((d / "spec.json").read_text())
    spec["dir"] = str(tmp_path / "lores")
    job.run(spec)
    end = time.perf_counter()
    r = json.loads((tmp_path / "lores" / "result.json").read_text())
    assert 1.9 <= r["paused_s"] < 10.0 and r["paused_before_frames"] == [1]
    # the wait is in no frame: every frame ran after the wait ended (before frame 1), so their
    # own times fit in what was left of the call (a frame holding the 2 s wait would not), and
    # so does run_s
    assert len(resumed) == 1
    assert sum(row["wall_ms"] for row in r["rows"]) / 1000.0 <= end - resumed[0]
    assert r["run_s"] <= end - resumed[0]

    assert _untimed(r["rows"]) == _untimed(before["rows"]) and r["quality"] == before["quality"]
    assert job.hold_while_paused(pause) == 0.0 and job.hold_while_paused(None) == 0.0


def _untimed(rows):
    """A run's rows without what the wall clock drew (a frame's times; τ on the wall clock)."""
    timed = {"wall_ms", "adapt_ms"} | ({"clock_ms", "tau"} if rows[0]["clock"] == "wall" else set())
    return [{k: x for k, x in row.items() if k not in timed} for row in rows]


class _Killed(BaseException):
    """A kill between two frames (the spy below raises it where the job would hold for a pause)."""


@pytest.mark.parametrize("method,kill_before", [("hires", 33), ("vip-tsp", 23)])
def test_a_killed_job_resumes_from_its_last_resume_point_with_the_bits_of_the_run_that_never_stopped(
        quick, tmp_path, monkeypatch, method, kill_before):
    """A job killed between frames (a session's end, a pre-empted node) and run again goes on from
    its last resume point: the same rows, frames, checkpoint and Table 1 as the run that never
    stopped; result.json says where it resumed, the resume point is gone. HiRes is killed after
    its checkpoint frame (30), vip-tsp (every Alg. 3 state) before it."""
    from vipfluid.eval import job
    from vipfluid.state import State
    cfg, out, _ = quick
    d = job_dir(out, cfg.scenes[0], cfg.n_stars[0], 0, method)
    before = json.loads((d / "result.json").read_text())
    spec = json.loads((d / "spec.json").read_text())
    here = tmp_path / method
    spec["dir"], spec["resume_every_s"] = str(here), 0.0      # a resume point after every frame
    calls = []

    def kill(pause_file, *a, **kw):          # called before every frame
        calls.append(1)
        if len(calls) == kill_before:
            raise _Killed
        return 0.0
    monkeypatch.setattr(job, "hold_while_paused", kill)
    with pytest.raises(_Killed):
        job.run(spec)
    assert not (here / "result.json").exists() and job.has_resume_point(here)
    point = json.loads((here / job.RESUME_DIR / "resume.json").read_text())
    assert point["frame"] == kill_before - 1 and len(point["rows"]) == kill_before - 1 and point["resume_save_s"] > 0
    assert [f.name for f in (here / job.RESUME_DIR).glob("state-*.npz")] == [f"state-{kill_before - 1:05d}.npz"]
    monkeypatch.setattr(job, "hold_while_paused", lambda *a, **kw: 0.0)
    job.run(spec)
    r = json.loads((here / "result.json").read_text())
    assert r["resumed_before_frames"] == [kill_before] and [g["from_frame"] for g in r["segments"]] == [1, kill_before]
    assert r["boot_id"] == before["boot_id"] and r["run_s"] > 0 and r["resume_save_s"] > 0
    assert _untimed(r["rows"]) == _untimed(before["rows"]) and r["ssim_per_frame"] == before["ssim_per_frame"]
    assert r["quality"] == before["quality"] and r["conversion"] == before["conversion"]
    assert not (here / job.RESUME_DIR).exists()
    for png in sorted(d.glob("*.png")):
        assert (here / png.name).read_bytes() == png.read_bytes(), png.name
    if method == "hires":
        assert np.array_equal(np.load(here / "frames.npy"), np.load(d / "frames.npy"))
        a, b = State.load(here / "checkpoint.npz"), State.load(d / "checkpoint.npz")
        assert a.fields.keys() == b.fields.keys() and all(np.array_equal(a.fields[k], b.fields[k]) for k in a.fields)
        assert np.array_equal(np.load(here / "saliency_rank.npy"), np.load(d / "saliency_rank.npy"), equal_nan=True)
    # Table 2 leaves the resumed segment's first frame (compiled again) out of the wall time
    from vipfluid.eval.report import perf_row
    r["rows"][kill_before - 1]["wall_ms"] = 1e9
    assert perf_row(r)["ms_wall"] < 1e8


def test_an_interrupted_jobs_directory_is_kept_where_it_has_a_resume_point(tmp_path, monkeypatch):
    """executors.run_job starts a job with no resume point from an empty directory, and keeps one
    with a resume point (the job goes on from it), its log appended to."""
    import subprocess
    from vipfluid.eval import executors, job
    cfg = eval_config("quick", methods=["hires"])
    d = job_dir(tmp_path, cfg.scenes[0], cfg.n_stars[0], 0, "hires")
    (d / job.RESUME_DIR).mkdir(parents=True)
    (d / job.RESUME_DIR / "resume.json").write_text("{}")
    (d.parent / "hires.log").write_text("the first segment\n")
    seen = []

    def fake(argv, stdout, **kw):             # the job's process: sees its directory, writes a result
        seen.append(job.has_resume_point(d))
        stdout.write("the second segment\n")
        (d / "result.json").write_text("{}")
        return subprocess.CompletedProcess(argv, 0)
    monkeypatch.setattr(executors.subprocess, "run", fake)
    assert executors.run_job(cfg, tmp_path, cfg.scenes[0], cfg.n_stars[0], 0, "hires")
    assert seen == [True] and (d.parent / "hires.log").read_text() == "the first segment\nthe second segment\n"
    (d / "result.json").unlink()
    (d / "stale.png").write_text("x")
    import shutil
    shutil.rmtree(d / job.RESUME_DIR)
    assert executors.run_job(cfg, tmp_path, cfg.scenes[0], cfg.n_stars[0], 0, "hires")
    assert seen == [True, False] and not (d / "stale.png").exists()


def test_an_evaluation_may_be_queued_held_by_a_pause_file(tmp_path):
    """`mkdir OUT && touch OUT/PAUSE` before `vipfluid eval --out OUT`: it starts held (the
    machine busy with a timing); any other file in OUT still needs --force."""
    from vipfluid.eval.harness import prepare
    cfg = eval_config("quick")
    held = tmp_path / "held"
    held.mkdir()
    (held / "PAUSE").touch()
    prepare(cfg, held, force=False)
    assert (held / "eval.json").exists() and (held / "PAUSE").exists()
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="is not empty and holds no evaluation"):
        prepare(cfg, other, force=False)


def test_runs_md_says_which_runs_were_paused_or_resumed():
    from vipfluid.eval.publish import runs_table
    g = {"scene": "single-dam", "n_star": 500, "seed": 0,
         "runs": {"hires": {"run_s": 100.0, "host": "h", "code": "abc"},
                  "vip": {"run_s": 80.0, "paused_s": 12.4, "host": "h", "code": "abc"}}}
    row = [ln for ln in runs_table([g]).splitlines() if ln.startswith("| single-dam@500")][0]
    assert "| 100 |" in row and "| 80 (+12 paused) |" in row and "| 0.05 | h |" in row and row.endswith("| abc |")
    g["runs"]["vip"]["boot_id"] = "another"                      # resumed after a reboot
    row = [ln for ln in runs_table([g]).splitlines() if ln.startswith("| single-dam@500")][0]
    assert "| h (2 machines) |" in row
    # a job killed and gone on from its resume point, its segments at two commits
    g["runs"]["hires"].update(resumed_before_frames=[57, 120], code="abc+def")
    row = [ln for ln in runs_table([g]).splitlines() if ln.startswith("| single-dam@500")][0]
    assert "| 100 (resumed at frame 57, 120) |" in row and row.endswith("| abc, def |")


def test_a_published_group_without_the_shift_check_gets_a_reruns_once_its_rows_prove_it_is_the_same_run(quick, tmp_path, capsys):
    """scripts/eval_backfill_shift.py (groups.backfill_shift): the rerun's check goes into the
    published group only where every other method the rerun has gives the published Table 1 row."""
    from vipfluid.config import ConfigError
    from vipfluid.eval.groups import backfill_shift, group_file
    cfg, out, _ = quick
    key = (cfg.scenes[0], cfg.n_stars[0], 0)
    g = json.loads(group_file(out, *key).read_text())
    assert g["shift"]
    pub = tmp_path / "pub" / "groups" / f"{key[0]}@{key[1]}" / f"seed{key[2]}.json"
    pub.parent.mkdir(parents=True)
    old = {k: v for k, v in g.items() if k != "shift"}           # published before the check
    bad = json.loads(json.dumps(old))
    bad["table1"]["lores"]["psnr_salient"] += 1e-9                # another run: one digit differs
    pub.write_text(json.dumps(bad))
    with pytest.raises(ConfigError, match="lores's Table 1 row differs .* 'psnr_salient'"):
        backfill_shift(out, tmp_path / "pub")
    import importlib.util
    spec = importlib.util.spec_from_file_location("backfill", Path(__file__).parents[1] / "scripts" / "eval_backfill_shift.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.main(["--rerun", str(out), "--into", str(tmp_path / "pub")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --rerun:") and "\n" not in err
    assert "shift" not in json.loads(pub.read_text())            # nothing written
    with pytest.raises(ConfigError, match="beyond --rel-tol"):
        backfill_shift(out, tmp_path / "pub", rel_tol=1e-14)
    backfill_shift(out, tmp_path / "pub", rel_tol=1e-6)            # another CPU's rerun: within, and recorded
    near = json.loads(pub.read_text())
    assert near["shift"] == g["shift"] and 0 < near["shift_source"]["max_rel_diff"] < 1e-6
    pub.write_text(json.dumps(old))
    lines = backfill_shift(out, tmp_path / "pub")
    filled = json.loads(pub.read_text())
    assert filled["shift"] == g["shift"] and len(lines) == 1
    assert filled["shift_source"]["checked_against"] == sorted(m for m in cfg.methods if m != "hires")
    assert {k: v for k, v in filled.items() if k not in ("shift", "shift_source")} == old
    assert backfill_shift(out, tmp_path / "pub") == []            # has its check now: left as it is
