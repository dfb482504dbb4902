"""What the evaluation publishes, checked without running one (fast, unlike test_eval.py): paper.md's
"In short" table (eval/paper.py) and the figures scripts/publish_eval.py writes (eval/publish.py)."""
import numpy as np
import pytest


def test_paper_md_opens_with_the_readmes_results_table_in_the_papers_scene_order():
    """paper.md's "In short": per scene and n*, the seeds, PSNR@salient of LoRes / FovFluid / Ours,
    Ours's speed-up on both clocks and the particle counts, the paper's values in brackets; scenes
    in the paper's order within each n*, the smaller n* first; a missing value is '–'."""
    from vipfluid.eval.paper import comparison_markdown, summary_markdown
    t1 = [{"scene": s, "n_star": n, "method": m, "n_seeds": k, "psnr_salient": v}
          for s, n, k in (("faucet", 16000, 3), ("single-dam", 16000, 3), ("single-dam", 32000, 1))
          for m, v in (("lores", 20.0), ("fovfluid", 21.5), ("vip", 22.25))]
    t2 = [{"scene": "single-dam", "n_star": 16000, "method": m, "n_seeds": 3, "particles_mean": p,
           "speedup_wall": w, "speedup_model": c} for m, p, w, c in (("fovfluid", 60e3, 1.5, 1.4), ("vip", 70e3, 1.1, 1.2))]
    lines = summary_markdown(t1, t2)
    rows = [ln for ln in lines if ln.startswith("| ") and not ln.startswith("| scene")]
    assert rows == ["| SingleDam 16k | 3 | 20.00 / 21.50 / 22.25 (28.07 / 29.45 / 30.16) | ×1.10 / ×1.20 (×1.17) "
                    "| 60.0k / 70.0k (53.2k / 72.6k) |",
                    "| Faucet 16k | 3 | 20.00 / 21.50 / 22.25 (29.19 / 29.24 / 29.37) | – / – (×1.41) | – / – (24.8k / 38.5k) |",
                    "| SingleDam 32k | 1 | 20.00 / 21.50 / 22.25 (28.07 / 29.45 / 30.16) | – / – (×1.31) | – / – (80.6k / 111.5k) |"]
    md = comparison_markdown(t1, t2)
    assert md.index("## In short") < md.index("## The method's claims")
    assert summary_markdown([], []) == []
    # a scene and an n* the paper lacks, a row without values: no brackets, '–'
    other = summary_markdown([{"scene": "my-scene", "n_star": 2000, "method": "vip", "psnr_salient": None}], [])
    assert other[-2] == "| MyScene 2k | – | – / – / – | – / – | – / – |"


def test_publishing_scales_figure7_down_once_leaves_a_published_jpeg_and_can_keep_figure7_to_one_n_star(tmp_path, capsys):
    """Figure 7 (a grid of thumbnails) is published at most --thumbs-width px wide, Figure 8 (side
    by side, difference images) at its size; publishing again rewrites no figure. With
    --figure7-at, Figure 7 is published at those n* only: the others leave DST and report.md."""
    from PIL import Image

    from vipfluid.eval.publish import main as publish
    src, dst = tmp_path / "src", tmp_path / "dst"
    (src / "figures").mkdir(parents=True)
    rng = np.random.default_rng(0)
    names = [f"faucet@{n}-{f}" for n in (16000, 32000) for f in ("series", "figure7", "figure8")]
    for name in names:
        Image.fromarray(rng.integers(0, 255, (120, 300, 3), dtype=np.uint8)).save(src / "figures" / f"{name}.png")
    (src / "report.md").write_text("# report\n" + "".join(f"![{n}](figures/{n}.png)\n" for n in names))
    assert publish(["--src", str(src), "--dst", str(dst), "--thumbs-width", "200"]) == 0
    figs = dst / "figures"
    assert sorted(p.name for p in figs.iterdir()) == sorted(
        f"{n}.png" if n.endswith("series") else f"{n}.jpg" for n in names)
    assert Image.open(figs / "faucet@16000-figure7.jpg").size == (200, 80)        # scaled down
    assert Image.open(figs / "faucet@16000-figure8.jpg").size == (300, 120)       # as it is
    assert "](figures/faucet@16000-figure8.jpg)" in (dst / "report.md").read_text()
    stamps = {p.name: p.stat().st_mtime_ns for p in figs.iterdir()}
    # the next source holds the published JPEGs (merged in, eval/groups.py): copied as they are
    later = tmp_path / "later"
    (later / "figures").mkdir(parents=True)
    for p in figs.iterdir():
        (later / "figures" / p.name).write_bytes(p.read_bytes())
    (later / "report.md").write_text((dst / "report.md").read_text())
    assert publish(["--src", str(later), "--dst", str(dst), "--thumbs-width", "200"]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in figs.iterdir()} == stamps      # nothing rewritten
    assert publish(["--src", str(later), "--dst", str(dst), "--figure7-at", "32000"]) == 0
    assert not (figs / "faucet@16000-figure7.jpg").exists() and (figs / "faucet@32000-figure7.jpg").exists()
    report = (dst / "report.md").read_text()
    assert "faucet@16000-figure7" not in report and "](figures/faucet@32000-figure7.jpg)" in report
    assert "Figure 7 at n* = 32000 only (1 left out)" in capsys.readouterr().out
    # a published Figure 7 whose source is gone goes too
    (figs / "faucet@2000-figure7.jpg").write_bytes(b"old")
    assert publish(["--src", str(later), "--dst", str(dst), "--figure7-at", "32000"]) == 0
    assert not (figs / "faucet@2000-figure7.jpg").exists()
    with pytest.raises(SystemExit) as e:
        publish(["--src", str(later), "--dst", str(dst), "--figure7-at", "32k"])
    assert e.value.code == 2 and "--figure7-at: expected n* values" in capsys.readouterr().err


def test_publishing_beside_a_previous_rerun_names_it_as_asked(tmp_path, capsys):
    """--previous PATH adds paper.md's counts beside an earlier evaluation, named by its path, or by
    --previous-label (where it lies in git history once the directory is replaced); an empty label,
    or a label without --previous, is refused in one line before anything is written."""
    import shutil
    from pathlib import Path

    from vipfluid.eval.publish import main as publish
    here = Path(__file__).resolve().parents[1] / "docs" / "results" / "eval-paper"       # any published tables
    src, old, dst = tmp_path / "src", tmp_path / "old", tmp_path / "dst"
    for d in (src, old):
        d.mkdir()
        for name in ("table1.json", "table2.json"):
            shutil.copyfile(here / name, d / name)
    (src / "paper.md").write_text("# paper\n")
    (src / "report.md").write_text("# report\n")
    assert publish(["--src", str(src), "--dst", str(dst), "--previous", str(old),
                    "--previous-label", " docs/results/eval-paper at 9b82412 "]) == 0
    paper = (dst / "paper.md").read_text()
    assert "## Beside the previous rerun (docs/results/eval-paper at 9b82412)" in paper
    assert paper.count("| 16k |") == 1 and paper.count("| 32k |") == 1     # a row per n*
    assert publish(["--src", str(src), "--dst", str(dst), "--previous", str(old)]) == 0
    assert f"## Beside the previous rerun ({Path(*old.parts[-4:])})" in (dst / "paper.md").read_text()
    for bad in (["--previous", str(old), "--previous-label", " "], ["--previous-label", "x"]):
        (dst / "paper.md").unlink(missing_ok=True)
        with pytest.raises(SystemExit) as e:
            publish(["--src", str(src), "--dst", str(dst), *bad])
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and err[-1].endswith("--previous-label: expected a non-empty name, given with --previous")
        assert not (dst / "paper.md").exists()


def test_table2_says_when_its_runs_were_on_several_machines():
    """Table 2's heading names how many machines (host, CPU, boot id) and CPU models the runs it
    averages were on, and nothing where they were on one; every VM here has the same host name, so
    the boot id and the CPU tell machines apart."""
    from vipfluid.eval.report import machines_note
    a = {"host": "vm", "cpu": "AMD EPYC (family 26)", "boot_id": "b1"}
    assert machines_note([a, dict(a)]) == ""
    assert machines_note([]) == ""
    note = machines_note([a, {**a, "boot_id": "b2"}, {**a, "cpu": "AMD EPYC (family 25)", "boot_id": "b3"}])
    assert note.startswith(" Runs on 3 machines (host, CPU and boot id as recorded; machines()), CPUs as recorded: "
                           "AMD EPYC (family 25); AMD EPYC (family 26).")
    assert "ms, fps and τ columns average over them" in note
    assert "CPU not recorded" in machines_note([a, {"host": "vm"}])     # a run from before CPUs were recorded
