"""Copy a finished (or partial) `vipfluid eval` directory into the repository, small enough to track.

    python scripts/publish_eval.py --src runs/eval --dst docs/results/eval-paper

Copies the tables (md, csv, json), paper.md, report.md and eval.json as they are; the figures as
128-colour PNG (plots: series, Figure 6) or JPEG (image grids: Figures 7 and 8, quality 72), with
report.md's links rewritten to them; and writes runs.md: every run's machine time (run_s) and host, one row per (scene, n*, seed). The compared frames themselves (compare/, lossless PNG,
what Table 1 was computed on) are not copied: Figure 8 shows them side by side, and rerunning
`vipfluid eval --report` on the evaluation directory rewrites them.
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
from pathlib import Path

TEXT = ("table1.md", "table1.csv", "table1.json", "table2.md", "table2.csv", "table2.json", "paper.md", "eval.json")
GRIDS = ("figure7", "figure8")          # photographs of the fluid: JPEG


def _convert(src: Path, dst_dir: Path, quality: int) -> Path:
    from PIL import Image
    img = Image.open(src).convert("RGB")
    if any(src.stem.endswith(g) for g in GRIDS):
        out = dst_dir / (src.stem + ".jpg")
        img.save(out, quality=quality, optimize=True)
    else:
        out = dst_dir / src.name
        img.quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(out, optimize=True)
    return out


def runs_table(src: Path) -> str:
    """Markdown: run_s of every finished run, by (scene, n*, seed), methods in the paper's order."""
    methods = ("hires", "lores", "fovfluid", "vip", "vip-tsp")
    lines = ["# The runs behind the tables", "",
             "Machine time of each run (`run_s`: the 200 frames from the initial state, rendering and "
             "per-frame SSIM included; the 5 compared frames after the checkpoint not) and its host, from "
             "each run's result.json; the code version is eval.json's `machine.git_commit`; CPU: the model of the machine on "
             "which the run finished (cpu.txt beside it, written by the session that ran it; a (scene, n*, "
             "seed) whose runs name two CPUs mixes machines in its wall-clock speed-up).", "",
             "| scene@n* | seed | " + " | ".join(methods) + " | sum (h) | host | CPU |",
             "|---|---:|" + "---:|" * len(methods) + "---:|---|---|"]
    total = 0.0
    for g in sorted((src / "runs").glob("*@*/seed*")):
        res = {}
        for m in methods:
            p = g / m / "result.json"
            if p.exists():
                res[m] = json.loads(p.read_text())
        if not res:
            continue
        s = sum(r.get("run_s", 0.0) for r in res.values())
        total += s
        hosts = sorted({r.get("host", "?") for r in res.values()})
        cpus = sorted({(g / m / "cpu.txt").read_text().split(";")[0].strip() for m in res if (g / m / "cpu.txt").exists()})
        cells = [f"{res[m]['run_s']:.0f}" if m in res else "–" for m in methods]
        lines.append(f"| {g.parent.name} | {g.name.removeprefix('seed')} | " + " | ".join(cells)
                     + f" | {s / 3600:.2f} | {', '.join(hosts)} | {', '.join(cpus) or '?'} |")
    lines += ["", f"All finished runs: {total / 3600:.2f} h of machine time.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--src", required=True, type=Path, help="the evaluation directory (vipfluid eval --out)")
    ap.add_argument("--dst", required=True, type=Path, help="where in the repository")
    ap.add_argument("--jpeg-quality", type=int, default=72)
    a = ap.parse_args(argv)
    if not (a.src / "report.md").exists():
        ap.error(f"--src: {a.src} has no report.md (run vipfluid eval --report on it first)")
    a.dst.mkdir(parents=True, exist_ok=True)
    (a.dst / "figures").mkdir(exist_ok=True)
    for name in TEXT:
        if (a.src / name).exists():
            shutil.copyfile(a.src / name, a.dst / name)
    renamed = {}
    for f in sorted((a.src / "figures").glob("*.png")):
        out = _convert(f, a.dst / "figures", a.jpeg_quality)
        renamed[f.name] = out.name
    report = (a.src / "report.md").read_text()
    report = re.sub(r"\(figures/([^)]+\.png)\)", lambda m: f"(figures/{renamed.get(m.group(1), m.group(1))})", report)
    (a.dst / "report.md").write_text(report)
    (a.dst / "runs.md").write_text(runs_table(a.src))
    size = sum(p.stat().st_size for p in a.dst.rglob("*") if p.is_file())
    print(f"wrote {a.dst}: {len(renamed)} figures, {size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
