"""Copy a finished (or partial) `vipfluid eval` directory into the repository, small enough to track.

    python scripts/publish_eval.py --src runs/eval --dst docs/results/eval-paper

Copies the tables (md, csv, json), paper.md, report.md and eval.json as they are; the figures as
128-colour PNG (plots: series, Figure 6) or JPEG (image grids: Figures 7 and 8, quality 72; Figure
7, a grid of thumbnails, at most 900 px wide; with --figure7-at N,... only at those n*: the
others are removed from DST and their links from report.md), with report.md's links rewritten to them; and writes runs.md: every run's machine time (run_s) and host, one row per (scene, n*, seed). The compared frames themselves (compare/, lossless PNG,
what Table 1 was computed on) are not copied: Figure 8 shows them side by side, and rerunning
`vipfluid eval --report` on the evaluation directory rewrites them. Every finished group's file
(eval/groups.py) goes to groups/SCENE@N/seedS.json: a later evaluation takes them in with
`vipfluid eval ... --merge DST` and runs only the groups still missing. Publishing refuses to drop a
group that DST holds and the source lacks (merge DST into the source first).
"""
from __future__ import annotations

import argparse
import filecmp
import json
import re
import shutil
from pathlib import Path

from ..io.atomic import write_json_atomic

TEXT = ("table1.md", "table1.csv", "table1.json", "table2.md", "table2.csv", "table2.json", "paper.md", "eval.json")
GRIDS = ("figure7", "figure8")          # photographs of the fluid: JPEG


def _convert(src: Path, dst_dir: Path, quality: int, thumbs_width: int) -> Path:
    """src as a JPEG (GRIDS; Figure 7 scaled down to at most thumbs_width px wide) or a 128-colour
    PNG in dst_dir. A JPEG source (a figure published already, merged in) that needs no scaling is
    copied as it is, and a file there already with the same pixels is left as it is: republishing
    does not rewrite figures that did not change."""
    import io

    import numpy as np
    from PIL import Image
    grid = any(src.stem.endswith(g) for g in GRIDS)
    out = dst_dir / (src.stem + ".jpg" if grid else src.name)
    with Image.open(src) as head:                  # the size from the header, nothing decoded yet
        scale = grid and _is_figure7(src.stem) and head.width > thumbs_width
    if src.suffix == ".jpg" and not scale:
        if src.resolve() != out.resolve() and not (out.exists() and filecmp.cmp(src, out, shallow=False)):
            shutil.copyfile(src, out)
        return out
    img = Image.open(src).convert("RGB")
    if scale:
        img = img.resize((thumbs_width, round(img.height * thumbs_width / img.width)), Image.Resampling.LANCZOS)
    buf = io.BytesIO()
    if grid:
        img.save(buf, format="JPEG", quality=quality, optimize=True)
    else:
        img.quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(buf, format="PNG", optimize=True)
    if out.exists():
        with Image.open(out) as old:
            new = Image.open(io.BytesIO(buf.getvalue()))
            if old.size == new.size and np.array_equal(np.asarray(old.convert("RGB")), np.asarray(new.convert("RGB"))):
                return out
    out.write_bytes(buf.getvalue())
    return out


def _is_figure7(stem: str) -> bool:
    return stem.endswith("-figure7")


def _published(stem: str, figure7_at: set[int] | None) -> bool:
    """Whether the figure SCENE@N-NAME is published: every one but a Figure 7 at an n* outside
    ``figure7_at`` (None: every n*)."""
    if figure7_at is None or not _is_figure7(stem):
        return True
    m = re.search(r"@(\d+)-figure7$", stem)
    return m is None or int(m.group(1)) in figure7_at


def relink(report: str, renamed: dict[str, str], left_out: set[str]) -> str:
    """report.md with its figure links pointing at the published names, and the image lines of
    the figures left out dropped."""
    report = "".join(ln for ln in report.splitlines(keepends=True)
                     if not any(f"](figures/{name})" in ln for name in left_out))
    return re.sub(r"\(figures/([^)]+\.png)\)", lambda m: f"(figures/{renamed.get(m.group(1), m.group(1))})", report)


def _same_group(path: Path, g: dict) -> bool:
    """path holds group g already (whatever either says of where it was merged from)."""
    if not path.exists():
        return False
    try:
        have = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return {k: v for k, v in have.items() if k != "merged_from"} == {k: v for k, v in g.items() if k != "merged_from"}


def runs_table(groups: list[dict]) -> str:
    """Markdown: run_s of every finished run, by (scene, n*, seed), methods in the paper's order,
    from the group files (merged groups included)."""
    from .report import machines
    methods = ("hires", "lores", "fovfluid", "vip", "vip-tsp")
    lines = ["# The runs behind the tables", "",
             "Machine time of each run (`run_s`: the 200 frames from the initial state, rendering and "
             "per-frame SSIM included; the 5 compared frames after the checkpoint not; '+P paused': P s held between two frames by `OUT/PAUSE`, not in run_s nor in any frame's time; 'resumed at frame F': killed and gone on from its resume point, the frames it redid not counted twice), its host and CPU, from "
             "each group file (groups/SCENE@N/seedS.json); code: the commits its runs ran at ('?': a run "
             "made before runs recorded it; each run's `compare_version` in the group file says which comparison Table 1 took, eval/job.py). "
             "A wall-clock speed-up is a ratio within one machine: a (scene, n*, seed) whose runs were on more than "
             "one ('N machines': another boot id or CPU, eval/report.py `machines`) has none.", "",
             "| scene@n* | seed | " + " | ".join(methods) + " | sum (h) | host | CPU | code |",
             "|---|---:|" + "---:|" * len(methods) + "---:|---|---|---|"]
    total = 0.0
    for g in sorted(groups, key=lambda g: (g["scene"], g["n_star"], g["seed"])):
        runs = g.get("runs") or {}
        s = sum(r.get("run_s") or 0.0 for r in runs.values())
        total += s
        hosts = sorted({r["host"] for r in runs.values() if r.get("host")})
        apart = machines(runs.values())
        host = (", ".join(hosts) or "?") + (f" ({apart} machines)" if apart > 1 else "")
        cpus = sorted({r["cpu"] for r in runs.values() if r.get("cpu")})
        cells = [_run_cell(runs.get(m) or {}) for m in methods]
        lines.append(f"| {g['scene']}@{g['n_star']} | {g['seed']} | " + " | ".join(cells)
                     + f" | {s / 3600:.2f} | {host} | {', '.join(cpus) or '?'} | {_codes(g)} |")
    lines += ["", f"All finished runs: {total / 3600:.2f} h of machine time.", ""]
    return "\n".join(lines)


def _run_cell(r: dict) -> str:
    """A run's run_s, the time it was held by OUT/PAUSE (between frames, not in run_s) if any, and
    the frames it resumed before (a killed job gone on from its resume point)."""
    if r.get("run_s") is None:
        return "–"
    return (f"{r['run_s']:.0f}" + (f" (+{r['paused_s']:.0f} paused)" if r.get("paused_s") else "")
            + (" (resumed at frame " + ", ".join(str(f) for f in r["resumed_before_frames"]) + ")"
               if r.get("resumed_before_frames") else ""))


def _codes(g: dict) -> str:
    """The commits the group's runs ran at (short; '?' for runs that did not record one; a resumed
    run's segments may name two, joined by '+')."""
    codes = sorted({(c or "?")[:9] for r in (g.get("runs") or {}).values() for c in (r.get("code") or "?").split("+")})
    return ", ".join(codes) if codes else (g.get("code") or "?")[:9]


def _groups(src: Path) -> dict[str, tuple[Path, dict]]:
    """The group files of an evaluation directory or a published one (groups.find_groups), by
    SCENE@N/seedS; an evaluation directory's own runs/ file before a published copy of it."""
    from .groups import find_groups
    out = {}
    for p, g in find_groups(src, required=False):
        out.setdefault(f"{g['scene']}@{g['n_star']}/seed{g['seed']}", (p, g))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--src", required=True, type=Path, help="the evaluation directory (vipfluid eval --out)")
    ap.add_argument("--dst", required=True, type=Path, help="where in the repository")
    ap.add_argument("--jpeg-quality", type=int, default=72)
    ap.add_argument("--thumbs-width", type=int, default=900, help="Figure 7's grid at most this wide (px)")
    ap.add_argument("--figure7-at", default=None, metavar="N,...",
                    help="publish Figure 7 only at these n* (the paper's is at 32000); default: every n*")
    ap.add_argument("--previous", type=Path, help="an earlier published evaluation: paper.md counts the claims "
                                                  "that hold, fail and tie beside its counts")
    ap.add_argument("--previous-label", metavar="TEXT",
                    help="how paper.md names --previous (default: its path), e.g. where it lies in git history "
                         "once the directory is replaced")
    a = ap.parse_args(argv)
    try:
        figure7_at = None if a.figure7_at is None else {int(v) for v in a.figure7_at.split(",") if v.strip()}
    except ValueError:
        figure7_at = set()
    if figure7_at is not None and not figure7_at:
        ap.error(f"--figure7-at: expected n* values separated by commas (like 32000), got {a.figure7_at!r}")
    if not (a.src / "report.md").exists():
        ap.error(f"--src: {a.src} has no report.md (run vipfluid eval --report on it first)")
    if a.previous_label is not None and (not a.previous or not a.previous_label.strip()):
        ap.error("--previous-label: expected a non-empty name, given with --previous")
    beside = _previous(ap, a.src, a.previous, a.previous_label) if a.previous else []
    from ..config import ConfigError
    try:
        groups = _groups(a.src)
        dropped = sorted(set(_groups(a.dst)) - set(groups)) if a.dst.exists() else []
    except ConfigError as err:
        ap.error(str(err).removeprefix("--merge: "))
    if dropped:
        ap.error(f"--dst: {a.dst} holds group(s) that {a.src} lacks ({', '.join(dropped)}); take them in first: "
                 f"vipfluid eval ... --merge {a.dst} --out {a.src}")
    a.dst.mkdir(parents=True, exist_ok=True)
    (a.dst / "figures").mkdir(exist_ok=True)
    for name in TEXT:
        if (a.src / name).exists():
            shutil.copyfile(a.src / name, a.dst / name)
    if beside:
        paper = a.dst / "paper.md"
        paper.write_text(paper.read_text().rstrip("\n") + "\n\n" + "\n".join(beside))
    for key, (p, g) in groups.items():
        q = a.dst / "groups" / f"{key}.json"
        q.parent.mkdir(parents=True, exist_ok=True)
        if p.resolve() != q.resolve() and not _same_group(q, g):
            g = {k: v for k, v in g.items() if k != "merged_from"} | (
                {"merged_from": _rel(g["merged_from"])} if g.get("merged_from") else {})
            write_json_atomic(q, g)   # as groups.py writes them: the same format, never half-written
    renamed, left_out = {}, set()
    for f in sorted((a.src / "figures").glob("*.jpg")) + sorted((a.src / "figures").glob("*.png")):
        if not _published(f.stem, figure7_at):
            left_out.add(f.name)                    # its published copy goes below
            continue
        out = _convert(f, a.dst / "figures", a.jpeg_quality, a.thumbs_width)     # a .jpg: merged in, published already
        renamed[f.name] = out.name
    for old in (a.dst / "figures").glob("*-figure7.jpg"):   # published before at an n* left out
        if not _published(old.stem, figure7_at):
            old.unlink()
    report = relink((a.src / "report.md").read_text(), renamed, left_out)
    (a.dst / "report.md").write_text(report)
    (a.dst / "runs.md").write_text(runs_table([g for _, g in groups.values()]))
    size = sum(p.stat().st_size for p in a.dst.rglob("*") if p.is_file())
    print(f"wrote {a.dst}: {len(renamed)} figures, {size / 1e6:.2f} MB"
          + (f"; Figure 7 at n* = {', '.join(map(str, sorted(figure7_at)))} only"
             f" ({len(left_out)} left out)" if figure7_at is not None else ""))
    return 0


def _previous(ap, src: Path, prev: Path, label: str | None = None) -> list[str]:
    """paper.md's section beside the earlier evaluation ``prev`` (its table1.json, table2.json), named
    ``label`` (default: its path)."""
    from .paper import previous_markdown

    def rows(d: Path, name: str) -> list[dict]:
        try:
            return json.loads((d / name).read_text())["rows"]
        except (OSError, ValueError, KeyError, TypeError):
            ap.error(f"--previous: {d} has no readable {name} (a directory vipfluid eval or this script wrote)")
    if not (src / "paper.md").exists():
        ap.error(f"--src: {src} has no paper.md (run vipfluid eval --report on it first)")
    return previous_markdown(rows(src, "table1.json"), rows(src, "table2.json"),
                             rows(prev, "table1.json"), rows(prev, "table2.json"),
                             label.strip() if label else _rel(str(prev.resolve())))


def _rel(path: str) -> str:
    """A merged group's source, relative to the working directory where it lies below it (the
    repository), so that a published file names no one's home directory."""
    p = Path(path)
    try:
        return str(p.relative_to(Path.cwd()))
    except ValueError:
        return str(Path(*p.parts[-4:])) if p.is_absolute() else path


if __name__ == "__main__":
    raise SystemExit(main())
