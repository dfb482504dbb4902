"""Writing a run directory.

Layout::

    DIR/manifest.json            resolved config, versions, machine, seed, status, summary
    DIR/frames.csv               one row per frame (streamed; every row complete)
    DIR/particles/frame_NNNNN.npz  x (n,3), v (n,3), m, r, h, level, pid (n), the registry's snapshot fields
    DIR/state/frame_NNNNN.npz      with --state-every: the whole state (vipfluid/state.py), for --resume
    DIR/vtk/frame_NNNNN.vtu + DIR/vtk/particles.pvd   with --export vtk (ParaView)

Every file but the streamed CSV is written to a temporary name and renamed into place, so an
interrupted run never leaves a half-written file. The manifest says ``running`` until the end,
then ``complete``, ``failed`` (with ``error``: the exception, its message, the frame and the
traceback) or ``interrupted`` (Ctrl-C); a failed or interrupted run keeps everything it wrote.
"""
from __future__ import annotations

import csv
import os
import platform
import socket
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ..config import ConfigError
from .atomic import _atomic, _jsonable, write_atomic, write_json_atomic  # noqa: F401 (re-exported)

# frames.csv: one column per FrameStats field (the one definition, vipfluid/simulation.py), in its
# order, then the columns `vipfluid run` adds beside the simulation's own
EXTRA_FRAME_COLUMNS = ("render_ms",      # ms to render the frame's first view (--render), else empty
                       "diffuse",        # diffuse particles (spray, foam, bubbles) after the frame (--render, shaded)
                       "diffuse_ms")     # ms to advect and emit them


def frame_columns() -> list[str]:
    """The columns of frames.csv, derived from :class:`vipfluid.simulation.FrameStats`."""
    from dataclasses import fields

    from ..simulation import FrameStats
    return [f.name for f in fields(FrameStats)] + list(EXTRA_FRAME_COLUMNS)


RUN_STATUSES = ("running", "complete", "failed", "interrupted")


def machine_info() -> dict:
    import importlib.metadata as md

    def ver(p):
        try:
            return md.version(p)
        except md.PackageNotFoundError:
            return None
    info = {
        "hostname": socket.gethostname(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor() or None,
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "versions": {p: ver(p) for p in ("vipfluid", "taichi", "numpy", "pydantic", "meshio", "imageio", "scikit-image")},
    }
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    detail = cpu_detail()
    if detail:
        info["cpu_detail"] = detail
    boot = boot_id()
    if boot:
        info["boot_id"] = boot
    try:
        here = Path(__file__).resolve().parent
        rev = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if rev.returncode == 0:
            dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=5).stdout.strip()
            info["git_commit"] = rev.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return info


def boot_id(path: str = "/proc/sys/kernel/random/boot_id") -> str | None:
    """The running kernel's boot id (Linux; None elsewhere): one machine, from one boot to the next.
    A VM's host name and CPU model may be the same on two machines; two runs with one boot id ran
    on one machine, so their wall-clock times may be compared (eval/report.py)."""
    try:
        return Path(path).read_text().strip() or None
    except OSError:
        return None


def cpu_detail(cpuinfo: str = "/proc/cpuinfo", cache: str = "/sys/devices/system/cpu/cpu0/cache") -> str | None:
    """What tells two CPUs of one model name apart (a VM's "AMD EPYC" may be any generation): family,
    model and stepping, and the first core's caches, e.g. "family 26 model 2 stepping 1; L1d 48K
    L1i 32K L2 1024K L3 32768K". None where Linux does not say."""
    parts = []
    try:
        with open(cpuinfo) as f:
            fields = {}
            for line in f:
                if not line.strip():
                    break                                   # the first processor's block
                k, _, v = line.partition(":")
                fields[k.strip()] = v.strip()
        ids = [f"{name} {fields[k]}" for k, name in (("cpu family", "family"), ("model", "model"),
                                                       ("stepping", "stepping")) if fields.get(k)]
        if ids:
            parts.append(" ".join(ids))
    except OSError:
        pass
    caches = []
    for d in sorted(Path(cache).glob("index*")):
        try:
            level, kind, size = ((d / n).read_text().strip() for n in ("level", "type", "size"))
        except OSError:
            continue
        suffix = {"Data": "d", "Instruction": "i"}.get(kind, "")
        caches.append(f"L{level}{suffix} {size}")
    if caches:
        parts.append(" ".join(caches))
    return "; ".join(parts) or None


class RunWriter:
    """Owns one run directory. Refuses a non-empty directory unless ``force``."""

    def __init__(self, out: str | Path, force: bool = False, export_vtk: bool = False):
        self.out = Path(out)
        if self.out.exists() and not self.out.is_dir():
            raise ConfigError(f"out: {str(self.out)!r} exists and is not a directory")
        if self.out.is_dir() and any(self.out.iterdir()) and not force:
            raise ConfigError(f"out: directory {str(self.out)!r} is not empty; choose another or pass --force to overwrite")
        self.export_vtk = export_vtk
        self._csv = None
        self._vtk_frames: list[tuple[float, str]] = []

    @staticmethod
    def check_writable(out: str | Path) -> None:
        p = Path(out).resolve()
        parent = p if p.exists() else next((a for a in p.parents if a.exists()), None)
        if parent is None or not os.access(parent, os.W_OK):
            raise ConfigError(f"out: cannot write to {str(out)!r} (permission denied)")

    def begin(self, manifest: dict) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        for stale in ("frames.csv",):
            (self.out / stale).unlink(missing_ok=True)
        self.manifest = {**manifest, "status": "running",
                         "started": datetime.now(UTC).isoformat(timespec="seconds"),
                         "machine": machine_info()}
        write_json_atomic(self.out / "manifest.json", self.manifest)
        f = open(self.out / "frames.csv", "w", newline="")   # noqa: SIM115 - open for the whole run, closed in end()
        self._csv_file = f
        self.columns = frame_columns()
        self._csv = csv.DictWriter(f, fieldnames=self.columns)
        self._csv.writeheader()
        f.flush()

    def frame(self, row: dict) -> None:
        """One row of frames.csv. A key that is not a column is an error, never dropped; a missing
        column is written empty."""
        unknown = [k for k in row if k not in self.columns]
        if unknown:
            raise ValueError(f"frames.csv: no column for {', '.join(map(repr, unknown))} (columns come from "
                             "FrameStats and EXTRA_FRAME_COLUMNS in vipfluid/io/output.py)")
        r = {k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in row.items()}
        self._csv.writerow(r)
        self._csv_file.flush()

    def snapshot(self, frame: int, sim_time: float, state: dict) -> None:
        """The particles of ``state`` (``Simulation.state()``: every field the registry marks
        ``snapshot``, x, v, m, r, h, level, pid first) as DIR/particles/frame_NNNNN.npz."""
        keep = dict(state)
        path = self.out / "particles" / f"frame_{frame:05d}.npz"

        def w(tmp):
            with open(tmp, "wb") as f:
                np.savez_compressed(f, time=np.float64(sim_time), **keep)
        write_atomic(path, w)
        if self.export_vtk:
            self._vtk(frame, sim_time, keep)

    def _vtk(self, frame: int, sim_time: float, s: dict) -> None:
        import meshio

        n = len(s["x"])
        mesh = meshio.Mesh(points=s["x"].astype(np.float32), cells=[("vertex", np.arange(n).reshape(-1, 1))],
                           point_data={"velocity": s["v"].astype(np.float32), "mass": s["m"].astype(np.float32),
                                       "radius": s["r"].astype(np.float32), "level": s["level"].astype(np.int32)})
        name = f"frame_{frame:05d}.vtu"
        write_atomic(self.out / "vtk" / name, lambda tmp: meshio.write(tmp, mesh, file_format="vtu"))
        self._vtk_frames.append((sim_time, name))
        body = "".join(f'    <DataSet timestep="{t:.6f}" part="0" file="{f}"/>\n' for t, f in self._vtk_frames)
        xml = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
               + body + "  </Collection>\n</VTKFile>\n")

        def w(tmp):
            Path(tmp).write_text(xml)
        write_atomic(self.out / "vtk" / "particles.pvd", w)

    def end(self, summary: dict, status: str = "complete", error: dict | None = None) -> None:
        """Final status: ``complete``, ``failed`` (``error`` names the exception, its message, the
        frame it ended and its traceback) or ``interrupted`` (Ctrl-C). The files written so far stay."""
        if status not in RUN_STATUSES:
            raise ValueError(f"status: expected one of {', '.join(RUN_STATUSES)}, got {status!r}")
        if self._csv is not None:
            self._csv_file.close()
            self._csv = None
        self.manifest.update(status=status, summary=summary,
                             finished=datetime.now(UTC).isoformat(timespec="seconds"))
        if error is not None:
            self.manifest["error"] = error
        write_json_atomic(self.out / "manifest.json", self.manifest)
        text = report_markdown(self.manifest)
        write_atomic(self.out / "report.md", lambda tmp: Path(tmp).write_text(text))


def report_markdown(man: dict) -> str:
    """A short human-readable report of a run (beside manifest.json)."""
    c, s = man.get("config", {}), man.get("summary", {})
    m = man.get("machine", {})
    lines = [f"# vipfluid run: {c.get('scene', {}).get('name', '?')} / {c.get('method', '?')}", "",
             f"- command: `{man.get('command', '')}`",
             f"- status: **{man.get('status')}**, started {man.get('started')}, finished {man.get('finished')}",
             f"- n* = {c.get('n_star')}, seed {c.get('seed')}, arch {c.get('arch')}, "
             f"{m.get('cpu_model', m.get('processor', '?'))} ({m.get('cpu_count')} cores), "
             f"taichi {m.get('versions', {}).get('taichi')}"]
    if g := man.get("gaze"):
        gap = (f", {g['gap_samples']} of {g['samples']} samples are gaps (empty or NaN gaze) that hold the last "
               "valid gaze" if g.get("gap_samples") else "")
        lines.append(f"- gaze: `{g.get('spec')}`" + ("" if g.get("used", True) else " (not read by this method)") + gap)
    lines.append("")
    if err := man.get("error"):
        lines += [f"**Run {man.get('status')} at frame {err.get('frame')}: {err.get('type')}: {err.get('message')}** "
                  "(the traceback is in manifest.json; the files below are what was written before).", ""]
    if s.get("summary_error"):
        lines += [f"The summary could not be computed: {s['summary_error']}.", ""]
    if s.get("frames") and "sim_time" in s:
        rows = [("frames", s["frames"]), ("simulated time (s)", f"{s['sim_time']:.3f}"),
                ("wall time (s)", f"{s['wall_s']:.1f}"), ("ms per frame (median)", f"{s['ms_per_frame_median']:.1f}"),
                ("particles (final / mean)", f"{s['particles_final']} / {s['particles_mean']:.0f}"),
                ("mass: max relative change", f"{s['mass_max_relative_change']:.2e}"),
                ("emitted / removed particles", f"{s['emitted']} / {s['removed']}"),
                ("density error: mean / max (%)", f"{s['density_error_mean'] * 100:.3f} / {s['density_error_max'] * 100:.2f}"),
                ("iterations per substep", f"{s['iterations_per_substep']:.2f}"),
                ("substeps per frame", f"{s['substeps_per_frame']:.2f}"),
                ("max speed (m/s)", f"{s['max_speed']:.2f}"),
                ("particles outside the domain", s["outside_domain"]),
                ("all positions and velocities finite", s["finite"]),
                ("warnings", ", ".join(s["warnings"]) or "none")]
        if s.get("render_ms_median") is not None:
            rows.append(("render ms per frame (median)", f"{s['render_ms_median']:.1f}"))
        lines += ["| quantity | value |", "|---|---|"] + [f"| {k} | {v} |" for k, v in rows]
        lines += ["", "Files: `manifest.json` (full configuration), `frames.csv` (per frame), `particles/` (snapshots)"
                  + (", `frames/` and `video.mp4`" if man.get("render") else "") + "."]
    return "\n".join(lines) + "\n"
