"""The interactive viewer (`vipfluid view`): the key / mouse state machine, the script parser,
a headless run (scripted mouse and keys, screenshots, recording, gaze-driven refinement) and a
real window under Xvfb (skipped where there is no Xvfb)."""
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import box_scene
from vipfluid.config import ConfigError
from vipfluid.viewer import HELP, KEYMAP, VIEWS, Controller, action_for, parse_key, parse_script, window_to_eye_uv

PY = sys.executable
METHODS = ["lores", "hires", "fovfluid", "vip"]


def _ctl(**kw):
    kw.setdefault("method", "vip")
    return Controller(METHODS, saliency_methods={"vip"}, **kw)


# ---------------------------------------------------------------------------------------------
# controller: pure Python
def test_key_mapping():
    assert action_for("m") == "next_method" and action_for("m", shift=True) == "prev_method"
    assert action_for("M") == "prev_method"                     # an uppercase letter is shift + letter
    assert action_for("v") == "next_view" and action_for("V") == "prev_view"
    assert action_for("p") == action_for(" ") == action_for(" ", True) == "toggle_pause"
    assert action_for("n") == action_for(".") == "step"
    assert action_for("r") == "reset" and action_for("c") == "toggle_record"
    assert action_for("s") == "screenshot" and action_for("g") == "toggle_gaze_lock"
    assert action_for("h") == "toggle_help"
    assert action_for("q") == action_for("Escape") == action_for("WMClose") == "quit"
    assert [action_for(str(k)) for k in range(1, 6)] == [f"view:{v}" for v in VIEWS]
    assert action_for("x") is None and action_for("Shift_L") is None
    assert VIEWS == ("shaded", "level", "saliency", "depth", "normal")
    keys = {k for k, _ in KEYMAP}
    for k in ("m", "v", "p", "n", "r", "c", "s", "g", "h", "q"):
        assert k in keys and re.search(rf"(^|\s){k}[ /]", HELP), k   # every key is in the help line


def test_method_and_view_cycles():
    c = _ctl(method="fovfluid", view="level")
    assert c.views() == ("shaded", "level", "depth", "normal")      # no saliency without vip
    c.press("v")
    assert c.view == "depth" and not c.rebuild
    c.press("m")
    assert c.method == "vip" and c.take("rebuild") and not c.rebuild
    assert c.views() == VIEWS
    c.press("3")
    assert c.view == "saliency"
    c.press("m")                                                  # wraps; lores has no saliency
    assert c.method == "lores" and c.view == "level" and c.take("rebuild")
    c.press("3")
    assert c.view == "level" and "saliency" in c.message          # refused, with a message
    c.press("M")
    assert c.method == "vip"
    c.press("V")
    assert c.view == "shaded"                                     # level -> shaded
    c.press("V")
    assert c.view == "normal"                                     # wraps backwards
    c.set_method("vip")
    assert not c.rebuild or c.method == "vip"
    with pytest.raises(ConfigError):
        c.set_method("nope")


def test_pause_step_reset_record_screenshot_gaze():
    c = _ctl()
    assert c.take_step() and c.take_step()                        # running: every frame
    c.press("p")
    assert c.paused and not c.take_step()
    c.press("n")
    c.press("n")
    assert c.take_step() and c.take_step() and not c.take_step()  # two single steps, then held
    c.press(" ")
    assert not c.paused and c.take_step()
    c.press("n")                                                  # a step while running pauses after it
    assert c.paused and c.take_step() and not c.take_step()
    c.press("r")
    assert c.take("rebuild") and not c.take("rebuild") and c.method == "vip"
    c.press("c")
    assert c.recording and c.take("record_changed") and not c.take("record_changed")
    c.press("c")
    assert not c.recording and c.take("record_changed")
    c.press("s")
    assert c.take("screenshot") and not c.take("screenshot")
    assert c.move(0.2, 0.7) and c.gaze_uv == (0.2, 0.7)
    assert not c.move(0.2, 0.7)                                   # no change
    c.press("g")
    assert c.gaze_locked and not c.move(0.9, 0.1) and c.gaze_uv == (0.2, 0.7)
    c.press("g")
    assert c.move(1.5, -1.0) and c.gaze_uv == (1.0, 0.0)          # clamped to the image
    c.press("h")
    assert not c.show_help
    assert c.press("x") is None
    c.press("q")
    assert c.quit
    with pytest.raises(ValueError):
        c.take("nope")


def test_window_to_eye_uv():
    assert window_to_eye_uv(0.25, 0.75) == (0.25, 0.25)                  # ti.GUI's y is up, v is down
    assert window_to_eye_uv(0.25, 0.5, eyes=2) == (0.5, 0.5)             # left eye: left half
    assert window_to_eye_uv(0.75, 0.5, eyes=2) == (0.5, 0.5)             # right eye: right half
    assert window_to_eye_uv(1.0, 0.0, eyes=2) == (1.0, 1.0)


def test_readout_numbers():
    from vipfluid.viewer.app import fmt
    assert fmt(0.5) == "0.50" and fmt(-21.66, ".1f") == "-21.7"
    assert fmt(float("nan")) == fmt(float("inf")) == fmt(None) == fmt("x") == "n/a"


def test_controller_refuses_bad_setup():
    with pytest.raises(ConfigError, match="unknown method"):
        _ctl(method="nope")
    with pytest.raises(ConfigError, match="view"):
        _ctl(view="wireframe")
    with pytest.raises(ConfigError, match="saliency"):
        _ctl(method="lores", view="saliency")


def test_parse_script():
    ev = parse_script("3 move:0.25,0.5; key:v key:shift+m key:V key:space key:escape shot:a/b.png 2 quit")
    assert [(e.kind, e.value) for e in ev] == [
        ("frames", 3), ("move", (0.25, 0.5)), ("key", ("v", False)), ("key", ("m", True)), ("key", ("v", True)),
        ("key", (" ", False)), ("key", ("Escape", False)), ("shot", "a/b.png"), ("frames", 2), ("quit", None)]
    assert parse_script("") == [] and parse_script(None) == []
    assert parse_key(".") == (".", False)
    for bad in ("move:1", "move:a,b", "key:", "key:F13", "0", "jump", "shot:", "move:nan,1"):
        with pytest.raises(ConfigError, match="--script"):
            parse_script(bad)


def test_cli_refuses_bad_input_before_any_work(tmp_path, capsys):
    from vipfluid.cli import main
    for argv, needle in [(["--method", "nope"], "method"), (["--scene", "nope"], "scene"),
                         (["--script", "jump"], "--script")]:
        assert main(["view", "--headless", *argv, "--record-dir", str(tmp_path / "r")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("vipfluid: error:") and needle in err and "\n" not in err
    with pytest.raises(SystemExit) as e:
        main(["view", "--width", "3"])
    assert e.value.code == 2
    assert "--width" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_viewer_cli_import_is_light():
    code = ("import sys, vipfluid.cli as c; c.build_parser(); import vipfluid.viewer; "
            "sys.exit(1 if 'taichi' in sys.modules else 0)")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    assert subprocess.run([PY, "-c", code], env=env, timeout=120).returncode == 0


def test_no_display_is_a_one_line_error(monkeypatch, tmp_path):
    from vipfluid.viewer import Viewer, ViewerOptions
    monkeypatch.delenv("DISPLAY", raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("the DISPLAY check is for X11")
    with pytest.raises(ConfigError, match="xvfb-run|--headless"):
        Viewer(ViewerOptions(scene=_pool(), method="lores", n_star=50, width=32, height=32,
                             record_dir=tmp_path))


# ---------------------------------------------------------------------------------------------
# headless viewer: one window, two methods
W, H = 160, 96


def _pool():
    """A flat pool across the tank, seen from the front: gaze left / right sees different water."""
    return box_scene(((0, 0, 0), (2.0, 0.6, 0.6)), [((0, 0, 0), (2.0, 0.16, 0.6))], name="pool",
                     camera={"eye": [1.0, 0.9, 2.2], "look_at": [1.0, 0.1, 0.3]})


def _fine_share_left(sim):
    """Share of the finest-level particles that are in the left half of the pool."""
    st = sim.state()
    fine = st["level"] == 0
    assert fine.any()
    return float(np.mean(st["x"][fine, 0] < 1.0))


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    from vipfluid.viewer import Viewer, ViewerOptions
    out = tmp_path_factory.mktemp("view")
    v = Viewer(ViewerOptions(scene=_pool(), method="fovfluid", n_star=300, view="level", width=W, height=H,
                             stereo=True, headless=True, record_dir=out / "rec",       # window 2W x H
                             reset="rebuild"))     # no checkpoint of fovfluid (saves compiling its copies)
    v.opts.reset = "restore"                       # ... but of every simulation built from now on (vip)
    yield v
    v.close()


def _run(v, script):
    from vipfluid.viewer import parse_script
    v.script = parse_script(script)
    v._wait = 0
    n = 0
    while v.tick():
        n += 1
        assert n < 500
    return v


def _png(path):
    import imageio.v3 as iio
    return iio.imread(path)


def _fine_right(sim):
    """Refined particles (levels 0 and 1) in the right half of the pool."""
    st = sim.state()
    return int(np.sum((st["level"] <= 1) & (st["x"][:, 0] >= 1.0)))


@pytest.mark.slow
def test_headless_gaze_moves_refinement(viewer, tmp_path):
    """Refinement follows the gaze within a few frames (one level per split frame, neighbours
    within one level, so the fovea's finest core is rimmed by levels 1 and 2); the left's fine
    particles coarsen only after 30 frames (adaptivity-churn.md)."""
    v = viewer
    _run(v, f"move:0.15,0.55 10 shot:{tmp_path}/left.png")
    left = _fine_share_left(v.sim)
    right0 = _fine_right(v.sim)
    assert v.sim.gaze.uv == pytest.approx((0.15, 0.55))
    _run(v, f"move:0.85,0.55 16 shot:{tmp_path}/right.png")
    right1 = _fine_right(v.sim)
    assert left > 0.6 and right1 > max(20, 5 * right0), (left, right0, right1)
    a, b = _png(tmp_path / "left.png"), _png(tmp_path / "right.png")
    assert a.shape == b.shape == (H, 2 * W, 3)                       # stereo: both eyes side by side
    assert a.std() > 10 and not np.array_equal(a, b)


@pytest.mark.slow
def test_headless_keys_pause_step_view_record_and_method(viewer, tmp_path):
    v = viewer
    f0 = v.sim.frame
    _run(v, "key:p 3")
    assert v.controller.paused and v.sim.frame == f0                  # paused: frames shown, no step
    _run(v, "key:n 2")
    assert v.sim.frame == f0 + 1                                      # one single step
    _run(v, f"key:c key:p 3 key:c shot:{tmp_path}/after.png")         # record three running frames
    assert not v.controller.recording and len(v.recordings) == 1
    rec = v.recordings[-1]
    frames = sorted((rec / "frames").glob("frame_*.png"))
    assert len(frames) == 3 and (rec / "video.mp4").stat().st_size > 0   # the three stepped frames
    assert _png(frames[0]).shape == (H, 2 * W, 3)
    builds = v.builds
    _run(v, "key:m 2")                                                # fovfluid -> vip: a new simulation
    assert v.controller.method == "vip" and v.sim.method.name == "vip" and v.builds == builds + 1
    assert v.sim.frame == 2 and v.sim.last_saliency is not None
    _run(v, f"key:v 1 shot:{tmp_path}/sal.png key:s 1")                # level -> saliency; s key -> record dir
    assert v.controller.view == "saliency"
    assert v.screenshots[-1].parent == v.opts.record_dir and v.screenshots[-1].name == "screenshot-0001.png"
    sal, lev = _png(tmp_path / "sal.png"), _png(tmp_path / "after.png")
    assert sal.shape == (H, 2 * W, 3) and not np.array_equal(sal, lev)
    lines, help_line = v.readout()
    assert lines[0].startswith("vip | saliency | ") and "fps" in lines[0]
    assert lines[1].startswith("particles ") and re.match(r"tau -?\d+\.\d \(beta", lines[2])
    assert re.search(r"active (n/a|\d\.\d\d)$", lines[2])
    assert "m/M method" in help_line
    _run(v, "key:q 5")
    assert v.controller.quit


@pytest.mark.slow
def test_reset_restores_and_replays_bit_for_bit(viewer):
    """r restores the in-memory checkpoint (the same Simulation object, no new build); the same
    gaze script then gives the same particles bit for bit (catches state the checkpoint misses)."""
    v = viewer
    v.controller.quit = False
    assert v.controller.method == "vip"
    builds, restores = v.builds, v.restores
    runs = []
    for _ in range(2):
        v.controller.paused = False
        _run(v, "key:r move:0.2,0.5 2 move:0.8,0.5 3 key:p")         # reset, 5 frames, pause
        sim = v.sim
        assert v.sim.frame == 5 and v.controller.paused and (not runs or v.sim is runs[-1][-1])
        st = v.sim.state()
        runs.append((st["x"].copy(), st["level"].copy(), st["pid"].copy(), v.sim.time, sim))
    (xa, la, pa, ta, _), (xb, lb, pb, tb, _) = runs
    assert ta == tb and np.array_equal(pa, pb) and np.array_equal(la, lb) and np.array_equal(xa, xb)
    assert v.builds == builds and v.restores == restores + 2


@pytest.mark.slow
def test_headless_cli_end_to_end(tmp_path, capsys):
    from vipfluid.cli import main
    shot = tmp_path / "shot.png"
    rc = main(["view", "--headless", "--method", "lores", "--n-star", "60", "--width", str(W), "--height", str(H),
               "--stereo", "--reset", "rebuild", "--script", f"2 key:v 1 shot:{shot}",
               "--record-dir", str(tmp_path / "rec")])
    assert rc == 0
    out = capsys.readouterr().out
    assert f"screenshot {shot}" in out and "median" in out
    img = _png(shot)
    assert img.shape == (H, 2 * W, 3) and img.std() > 5


# ---------------------------------------------------------------------------------------------
@pytest.mark.skipif(shutil.which("xvfb-run") is None and shutil.which("Xvfb") is None,
                    reason="needs Xvfb (a virtual X display) for a real ti.GUI window")
def test_window_under_xvfb(tmp_path):
    shot = tmp_path / "window.png"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), VIPFLUID_THREADS="2")
    cmd = [PY, "-m", "vipfluid.cli", "view", "--method", "fovfluid", "--n-star", "200", "--width", "160",
           "--height", "96", "--view", "level", "--record-dir", str(tmp_path / "rec"),
           "--script", f"2 move:0.3,0.5 2 key:v 1 key:p 2 shot:{shot} quit"]
    if shutil.which("xvfb-run"):
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 640x480x24"] + cmd
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    else:                                           # Xvfb alone: start a server on a free display
        disp = f":{90 + os.getpid() % 100}"
        xvfb = subprocess.Popen(["Xvfb", disp, "-screen", "0", "640x480x24", "-nolisten", "tcp"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            import time
            time.sleep(2.0)
            r = subprocess.run(cmd, capture_output=True, text=True, env=dict(env, DISPLAY=disp), timeout=600)
        finally:
            xvfb.terminate()
            xvfb.wait(timeout=30)
    assert r.returncode == 0, r.stderr
    img = _png(shot)
    assert img.shape == (96, 160, 3) and img.std() > 10
