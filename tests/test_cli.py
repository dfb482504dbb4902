"""The command line: outputs of `vipfluid run`, and one-line errors that write nothing."""
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vipfluid.cli import main

FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)

PY = sys.executable


def _cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    return subprocess.run([PY, "-m", "vipfluid.cli", *args], capture_output=True, text=True, env=env, cwd=cwd,
                          timeout=600)


def _csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_run_writes_outputs(tmp_path):
    out = tmp_path / "run"
    rc = main(["run", "--scene", "single-dam", "--method", "hires", "--n-star", "300", "--frames", "12",
               "--save-every", "5", "--out", str(out), "--export", "vtk", "--quiet", "--seed", "3"])
    assert rc == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "complete" and man["config"]["seed"] == 3
    assert man["config"]["method"] == "hires" and man["config"]["n_star"] == 300
    assert man["machine"]["versions"]["taichi"] and man["machine"]["cpu_count"]
    assert man["config"]["solver"]["frame_dt"] == pytest.approx(1 / 60)
    rows = _csv_rows(out / "frames.csv")
    assert len(rows) == 12
    for col in ("frame", "sim_time", "wall_ms", "particles", "mass", "density_error", "iterations"):
        assert col in rows[0]
    masses = {r["mass"] for r in rows}
    assert len(masses) == 1                                   # no emitters: mass constant
    assert float(rows[-1]["sim_time"]) == pytest.approx(12 / 60)
    snaps = sorted(p.name for p in (out / "particles").iterdir())
    assert snaps == ["frame_00000.npz", "frame_00005.npz", "frame_00010.npz", "frame_00012.npz"]
    z = np.load(out / "particles" / "frame_00012.npz")
    n = int(rows[-1]["particles"])
    assert z["x"].shape == (n, 3) and z["v"].shape == (n, 3)
    assert z["m"].shape == z["r"].shape == z["level"].shape == (n,)
    assert np.all(z["level"] == 0)                            # hires: finest level
    import meshio
    mesh = meshio.read(out / "vtk" / "frame_00012.vtu")
    assert mesh.points.shape == (n, 3) and "velocity" in mesh.point_data
    assert (out / "vtk" / "particles.pvd").exists()
    assert not list(out.rglob("*.tmp"))


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_lores_uses_coarsest_level(tmp_path):
    out = tmp_path / "lo"
    assert main(["run", "--method", "lores", "--n-star", "300", "--frames", "2", "--out", str(out), "--quiet"]) == 0
    z = np.load(out / "particles" / "frame_00002.npz")
    assert np.all(z["level"] == 3) and 0.7 * 300 <= len(z["x"]) <= 300   # the lattice that fits


@pytest.mark.parametrize("args, needle", [
    (["--method", "nope"], "method"),
    (["--scene", "nowhere"], "scene"),
    (["--n-star", "-5"], "--n-star"),
    (["--n-star", "abc"], "--n-star"),
    (["--frames", "0"], "--frames"),
    (["--arch", "tpu"], "--arch"),
    (["--set", "cfl=7"], "cfl"),
    (["--set", "no_such_knob=1"], "no_such_knob"),
    (["--method", "hires", "--gaze", "fixed:1,2"], "--gaze"),          # checked whatever the method
    (["--method", "lores", "--gaze", "trace:no-such-trace.csv"], "gaze trace"),
])
def test_bad_input_one_line_no_traceback_nothing_written(tmp_path, args, needle):
    out = tmp_path / "bad"
    r = _cli("run", "--out", str(out), "--frames", "1", "--n-star", "100", *args)
    assert r.returncode == 2, r.stderr
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0] and "Traceback" not in r.stderr
    assert not out.exists()


def test_no_arguments_lists_the_commands():
    r = _cli()
    assert r.returncode == 0 and r.stderr == ""
    assert r.stdout == (
        "usage: vipfluid COMMAND [OPTIONS]   (vipfluid COMMAND --help for its options)\n"
        "  run     simulate a scene and write a run directory\n"
        "  render  render the particle snapshots of a finished run\n"
        "  scenes  list the shipped scenes\n"
        "  eval    reproduce the paper's Tables 1 and 2 with figures (resumable)\n"
        "  view    interactive viewer: the live simulation, the mouse is the gaze\n"
        "  study   user studies: the PTPE pilot (\u00a74.2) and the method comparison (\u00a75.3)\n")


@pytest.mark.parametrize("args, line", [
    # each of these imported Taichi (its banner on stdout) or started it before being refused
    (["--set", "cfl=7"], "scene 'single-dam' [solver]: field 'cfl': Input should be less than or equal to 1 (got 7)"),
    (["--set", "adaptivity.nope=1"], "--set adaptivity: field 'nope': unknown field (got 1)"),
    (["--method", "vip", "--set", "saliency.alpha=2"],
     "--set saliency: field 'alpha': Input should be less than or equal to 1 (got 2)"),
    (["--method", "vip", "--set", "saliency.nope=1"], "--set saliency: field 'nope': unknown field (got 1)"),
    (["--set", "saliency.alpha=0.5"],
     "--set saliency.alpha: the saliency model is vip's (vip, vip-tsp); --method hires has none"),
    (["--gaze", "fixed:1,2"], "--gaze: expected fixed:x,y,z with three finite numbers (m), got 'fixed:1,2'"),
])
def test_a_refused_command_prints_its_line_alone(tmp_path, args, line):
    r = _cli("run", "--frames", "1", "--n-star", "100", *args, cwd=tmp_path)
    assert r.returncode == 2
    assert r.stdout == "" and r.stderr == f"vipfluid: error: {line}\n"
    assert list(tmp_path.iterdir()) == []             # no runs/ folder named for a refused run


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_run_without_out_writes_a_fresh_folder_under_runs(tmp_path):
    import re
    r = _cli("run", "--method", "lores", "--n-star", "100", "--frames", "1", "--quiet", cwd=tmp_path)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    lines = r.stdout.splitlines()
    m = re.fullmatch(r"writing (runs/single-dam-lores-100-\d{8}-\d{6})", lines[0])
    assert m, r.stdout
    assert lines[1].startswith(f"wrote {m.group(1)}: 1 frames, ") and "[Taichi]" not in r.stdout
    assert [p.name for p in (tmp_path / "runs").iterdir()] == [m.group(1)[len("runs/"):]]
    assert json.loads((tmp_path / m.group(1) / "manifest.json").read_text())["status"] == "complete"


def test_fresh_run_dir_never_reuses_a_folder(tmp_path):
    import time

    from vipfluid.cli import fresh_run_dir
    now = time.mktime((2026, 1, 2, 3, 4, 5, 0, 0, -1))
    first = fresh_run_dir(tmp_path / "runs", "my dam", "vip", 2000, now=now)
    (first / "manifest.json").write_text("{}")
    second = fresh_run_dir(tmp_path / "runs", "my dam", "vip", 2000, now=now)
    third = fresh_run_dir(tmp_path / "runs", "my dam", "vip", 2000, now=now)
    assert [first.name, second.name, third.name] == [
        "my_dam-vip-2000-20260102-030405", "my_dam-vip-2000-20260102-030405-2", "my_dam-vip-2000-20260102-030405-3"]
    assert (first / "manifest.json").read_text() == "{}" and not any(second.iterdir())


def test_bad_scene_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\ndescription = "y"\n[domain]\nmin = [0,0,0]\nmax = [1,1]\n')
    r = _cli("run", "--scene", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "domain.max" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_existing_output_is_not_overwritten(tmp_path):
    out = tmp_path / "keep"
    out.mkdir()
    (out / "precious.txt").write_text("data")
    r = _cli("run", "--out", str(out), "--frames", "1", "--n-star", "100")
    assert r.returncode == 2 and "not empty" in r.stderr
    assert (out / "precious.txt").read_text() == "data" and len(list(out.iterdir())) == 1


def test_scenes_lists_three():
    r = _cli("scenes")
    assert r.returncode == 0
    names = [l.split()[0] for l in r.stdout.splitlines() if l.strip()]
    assert names == ["faucet", "jet-impact", "single-dam"]


def test_python_api():
    import vipfluid
    sim = vipfluid.Simulation("single-dam", n_star=200, method="lores", seed=1)
    s = sim.step()
    st = sim.state()
    assert s.frame == 1 and s.sim_time == pytest.approx(1 / 60)
    assert set(st) >= {"x", "v", "m", "r", "level"} and st["x"].shape == (sim.particles.n, 3)


def test_import_does_not_initialise_taichi():
    code = ("import vipfluid, vipfluid.cli, vipfluid.scenes, vipfluid.methods, sys;"
            "import taichi.lang.impl as impl;"
            "sys.exit(0 if impl.get_runtime().prog is None else 1)")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    assert subprocess.run([PY, "-c", code], env=env, capture_output=True).returncode == 0


@pytest.mark.slow
def test_run_render_and_render_after_the_fact(tmp_path):
    out = tmp_path / "r"
    rc = main(["run", "--method", "lores", "--n-star", "300", "--frames", "4", "--save-every", "2", "--render",
               "--width", "96", "--height", "64", "--out", str(out), "--quiet"])
    assert rc == 0
    rows = _csv_rows(out / "frames.csv")
    assert all(float(r["render_ms"]) > 0 for r in rows)
    pngs = sorted((out / "frames").glob("frame_*.png"))
    assert [p.name for p in pngs] == [f"frame_{i:05d}.png" for i in range(1, 5)]
    import imageio.v3 as iio
    img = iio.imread(pngs[-1])
    assert img.shape == (64, 96, 3) and img.std() > 1.0          # not a blank frame
    assert (out / "video.mp4").stat().st_size > 1000
    assert "render_ms_median" in json.loads((out / "manifest.json").read_text())["summary"]
    assert (out / "report.md").read_text().startswith("# vipfluid run")
    # the saved snapshots rendered afterwards, level view, stereo
    r2 = _cli("render", str(out), "--view", "level", "--stereo", "--width", "64", "--height", "48", "--quiet")
    assert r2.returncode == 0, r2.stderr
    d = out / "render-level-stereo"
    snaps = sorted(p.stem for p in (out / "particles").glob("*.npz"))
    assert sorted(p.stem for p in d.glob("*.png")) == snaps
    assert iio.imread(d / f"{snaps[-1]}.png").shape == (48, 128, 3)   # two eyes side by side
    assert (d / "video.mp4").exists()


def test_render_refuses_a_non_run_directory(tmp_path):
    r = _cli("render", str(tmp_path))
    assert r.returncode == 2 and "manifest.json" in r.stderr and "Traceback" not in r.stderr


def _step_raising_at(monkeypatch, frame, exc):
    """Make Simulation.step raise `exc` when it would compute frame `frame`."""
    from vipfluid.simulation import Simulation
    real = Simulation.step

    def step(self):
        if self.frame + 1 == frame:
            raise exc
        return real(self)
    monkeypatch.setattr(Simulation, "step", step)


def test_a_run_that_raises_is_recorded_failed(tmp_path, monkeypatch, capsys):
    out = tmp_path / "fail"
    _step_raising_at(monkeypatch, 3, RuntimeError("solver exploded"))
    rc = main(["run", "--method", "lores", "--n-star", "200", "--frames", "6", "--save-every", "1",
               "--out", str(out), "--quiet"])
    assert rc != 0
    err = capsys.readouterr().err
    assert "RuntimeError: solver exploded" in err and "frame 3" in err
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "failed"
    assert man["error"]["type"] == "RuntimeError" and man["error"]["message"] == "solver exploded"
    assert man["error"]["frame"] == 3 and "Traceback" in man["error"]["traceback"]
    assert man["summary"]["frames"] == 2
    # what it wrote before the error stays
    rows = _csv_rows(out / "frames.csv")
    assert [r["frame"] for r in rows] == ["1", "2"]
    assert sorted(p.name for p in (out / "particles").iterdir()) == [f"frame_{i:05d}.npz" for i in range(3)]
    report = (out / "report.md").read_text()
    assert "**failed**" in report and "solver exploded" in report
    assert not list(out.rglob("*.tmp"))


def test_an_interrupted_run_is_recorded_interrupted(tmp_path, monkeypatch):
    out = tmp_path / "int"
    _step_raising_at(monkeypatch, 3, KeyboardInterrupt())
    rc = main(["run", "--method", "lores", "--n-star", "200", "--frames", "6", "--out", str(out), "--quiet"])
    assert rc == 130
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "interrupted" and man["error"]["frame"] == 3
    assert man["summary"]["frames"] == 2
    assert len(_csv_rows(out / "frames.csv")) == 2
    assert "**interrupted**" in (out / "report.md").read_text()


def test_frames_csv_columns_come_from_framestats(tmp_path):
    import dataclasses
    import re
    from pathlib import Path

    from vipfluid.io import RunWriter
    from vipfluid.io.output import EXTRA_FRAME_COLUMNS, frame_columns
    from vipfluid.simulation import FrameStats
    names = [f.name for f in dataclasses.fields(FrameStats)]
    assert frame_columns() == names + list(EXTRA_FRAME_COLUMNS)
    w = RunWriter(tmp_path / "w")
    w.begin({})
    st = FrameStats(frame=1, sim_time=0.1, wall_ms=2.0, particles=3, mass=1.0, density_error=0.0,
                    density_error_max=0.0, iterations=1, substeps=1, dt_min=0.1, emitted=0, removed=0,
                    max_neighbors=0, max_speed=0.0)
    w.frame(st.row())
    with pytest.raises(ValueError, match="no_such_column"):
        w.frame({**st.row(), "no_such_column": 1})          # never dropped silently
    w.end({"frames": 0})
    rows = _csv_rows(tmp_path / "w" / "frames.csv")
    assert list(rows[0]) == frame_columns() and len(rows) == 1
    # the user docs' list of columns is the same list
    usage = (Path(__file__).resolve().parents[1] / "docs" / "usage.md").read_text()
    listed = re.search(r"\| `frames.csv` \|[^\n]*?`(frame, [^`]*)`", usage).group(1)
    assert listed.split(", ") == frame_columns()


@pytest.mark.slow
def test_gaze_trace_with_gaps_is_loaded_and_reported(tmp_path, caplog):
    trace = tmp_path / "blink.csv"
    trace.write_text("t,gx,gy\n0.0,0.5,0.5\n0.01,,\n0.02,nan,nan\n0.03,0.4,0.5\n")
    out = tmp_path / "fov"
    assert main(["run", "--method", "fovfluid", "--n-star", "200", "--frames", "2", "--gaze", f"trace:{trace}",
                 "--out", str(out), "--quiet"]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["gaze"]["used"] and man["gaze"]["samples"] == 4 and man["gaze"]["gap_samples"] == 2
    assert "2 of 4 samples are gaps" in (out / "report.md").read_text()
    assert "2 of 4 samples are gaps" in caplog.text
    # a method that reads no gaze says so instead of ignoring the flag silently
    caplog.clear()
    out2 = tmp_path / "lo"
    assert main(["run", "--method", "lores", "--n-star", "200", "--frames", "1", "--gaze", "fixed:0.5,0.5,0.5",
                 "--out", str(out2), "--quiet"]) == 0
    assert "no effect with --method lores" in caplog.text
    assert json.loads((out2 / "manifest.json").read_text())["gaze"]["used"] is False


@pytest.mark.slow   # a vip run in a subprocess: not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_saliency_settings_from_set_and_scene_file_reach_the_model_and_the_manifest(tmp_path):
    """--set saliency.KEY=VALUE (issue 35) over a scene file's [saliency] section: both validated,
    the model runs with them and the manifest records them."""
    from vipfluid.scenes import load_scene
    text = (Path(__file__).resolve().parents[1] / "src/vipfluid/scenes/single-dam.toml").read_text()
    assert "[saliency]" not in text
    scene = tmp_path / "dam.toml"
    scene.write_text(text + '\n[saliency]\nalpha = 0.25\nterm_balance = "raw"\n')
    assert load_scene(str(scene)).saliency == {"alpha": 0.25, "term_balance": "raw"}
    out = tmp_path / "run"
    r = _cli("run", "--scene", str(scene), "--method", "vip", "--n-star", "200", "--frames", "2", "--quiet",
             "--set", "saliency.alpha=0.5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    sal = json.loads((out / "manifest.json").read_text())["config"]["saliency"]
    assert sal["alpha"] == 0.5 and sal["term_balance"] == "raw"      # --set over the file, the file over the default
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[saliency]\npercentile = 3\n")
    r = _cli("run", "--scene", str(bad), "--method", "vip", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "[saliency]: field 'percentile'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "o").exists()
