"""Gaze sources: fixed / centre / path / trace / mouse, the --gaze parser, and image-coordinate
conventions shared with the renderer (normalised (u, v), origin top-left, v down)."""
import json

import numpy as np
import pytest

from vipfluid.config import ConfigError
from vipfluid.gaze import (CenterGaze, FixedGaze, MouseGaze, PathGaze, TraceGaze, direction_to_uv,
                           gaze_from_spec, uv_to_direction)
from vipfluid.render import Camera

CAM = Camera(eye=(0.5, 0.5, 3.0), look_at=(0.5, 0.5, 0.5), width=160, height=120, fov_y_deg=50.0)


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def _uv_of_point(cam, p):
    px = cam.project(np.asarray(p)[None]).pixels[0]
    return np.array([px[0] / cam.width, px[1] / cam.height])


# ----------------------------------------------------------------------------------------------
def test_uv_and_direction_agree_with_camera_projection():
    for uv in [(0.5, 0.5), (0.1, 0.2), (0.9, 0.75), (0.0, 1.0)]:
        d = uv_to_direction(CAM, uv)
        assert abs(np.linalg.norm(d) - 1.0) < 1e-12
        np.testing.assert_allclose(direction_to_uv(CAM, d), uv, atol=1e-9)
        # a point along the ray lands on that pixel of the renderer's camera
        np.testing.assert_allclose(_uv_of_point(CAM, np.asarray(CAM.eye) + 2.0 * d), uv, atol=1e-5)
    # top-left origin, v down: a point above and left of the axis has u < 0.5, v < 0.5
    r, u, f = CAM.basis()
    uv = direction_to_uv(CAM, f + 0.1 * u - 0.1 * r)
    assert uv[0] < 0.5 and uv[1] < 0.5
    assert direction_to_uv(CAM, -f) is None


def test_center_and_fixed_gaze():
    s = CenterGaze(CAM).sample(0.0)
    np.testing.assert_allclose(s.direction, [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(s.uv, [0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(s.eye, CAM.eye)
    p = np.array([0.8, 0.3, 0.5])
    s = FixedGaze(p, CAM).sample(1.0)
    np.testing.assert_allclose(s.direction, (p - CAM.eye) / np.linalg.norm(p - CAM.eye), atol=1e-12)
    np.testing.assert_allclose(s.uv, _uv_of_point(CAM, p), atol=1e-5)
    np.testing.assert_allclose(s.point, p)
    # the camera (head pose) is an input: another camera gives another direction
    cam2 = Camera(eye=(2.0, 0.5, 0.5), look_at=(0.5, 0.5, 0.5), width=160, height=120)
    s2 = FixedGaze(p).sample(1.0, cam2)
    np.testing.assert_allclose(s2.eye, cam2.eye)
    with pytest.raises(ValueError, match="no camera"):
        FixedGaze(p).sample(0.0)


def test_stereo_eyes_converge_on_the_fixation_point():
    p = np.array([0.5, 0.5, 0.5])
    s = FixedGaze(p, CAM).sample(0.0)
    (eL, dL), (eR, dR) = s.per_eye(CAM, stereo=True, ipd=0.064)
    np.testing.assert_allclose(eL + np.dot(p - eL, dL) * dL, p, atol=1e-12)
    np.testing.assert_allclose(eR + np.dot(p - eR, dR) * dR, p, atol=1e-12)
    (uL, vL), (uR, vR) = s.overlay(CAM, stereo=True)
    assert uR < 0.5 < uL and abs(vL - 0.5) < 1e-9      # each eye sees the point towards the nose
    assert s.overlay(CAM) == pytest.approx((0.5, 0.5))


def test_mouse_gaze():
    m = MouseGaze(CAM)
    np.testing.assert_allclose(m.sample(0.0).uv, [0.5, 0.5])
    m.set(0.25, 0.8)
    s = m.sample(0.1)
    np.testing.assert_allclose(s.uv, [0.25, 0.8])
    np.testing.assert_allclose(direction_to_uv(CAM, s.direction), [0.25, 0.8], atol=1e-9)
    m.set_pixel(40, 30)
    np.testing.assert_allclose(m.sample(0.2).uv, [0.25, 0.25])


# ----------------------------------------------------------------------------------------------
# trace files
def test_trace_image_coordinates_interpolate(tmp_path):
    p = _write(tmp_path, "rec.csv", "# recorded at 120 Hz\nt,gx,gy\n0.0,0.2,0.4\n\n1.0,0.6,0.8\n2.0,0.6,0.2\n")
    tr = TraceGaze.from_file(p, CAM)
    s = tr.sample(0.5)
    np.testing.assert_allclose(s.uv, [0.4, 0.6], atol=1e-12)
    np.testing.assert_allclose(direction_to_uv(CAM, s.direction), [0.4, 0.6], atol=1e-9)
    np.testing.assert_allclose(tr.sample(1.5).uv, [0.6, 0.5], atol=1e-12)
    np.testing.assert_allclose(tr.sample(-1.0).uv, [0.2, 0.4])      # before the first: first
    np.testing.assert_allclose(tr.sample(9.0).uv, [0.6, 0.2])       # after the last: last


def test_trace_directions_are_head_relative(tmp_path):
    p = _write(tmp_path, "dir.csv", "t,dx,dy,dz\n0,0,0,1\n1,1,0,1\n")
    tr = TraceGaze.from_file(p, CAM)
    np.testing.assert_allclose(tr.sample(0.0).direction, CAM.basis()[2], atol=1e-12)   # straight ahead
    s = tr.sample(1.0)
    r, _, f = CAM.basis()
    np.testing.assert_allclose(s.direction, (r + f) / np.sqrt(2), atol=1e-12)
    mid = tr.sample(0.5).direction
    assert abs(np.linalg.norm(mid) - 1) < 1e-12
    np.testing.assert_allclose(mid, (0.5 * r + f) / np.linalg.norm(0.5 * r + f), atol=1e-12)


@pytest.mark.parametrize("body, line, what", [
    ("t,gx,gy\n0,0.5,0.5\n1,a,b\n", 3, "expected 3 numbers t,gx,gy, got '1,a,b'"),
    ("t,gx,gy\n0,0.5,0.5\n\n1,0.5\n", 4, "expected 3 numbers"),
    ("t,gx,gy\n0,0.5,0.5,0.1\n", 2, "expected 3 numbers"),
    ("t,gx,gy\n0,inf,0.5\n", 2, "finite"),
    ("t,gx,gy\n0,0.5,0.5\n,0.5,0.5\n", 3, "expected 3 numbers"),          # a gap has a time
    ("t,gx,gy\n0,0.5,0.5\n1,,blink\n", 3, "expected 3 numbers"),          # text is not a gap
    ("t,gx,gy\n0,0.5,0.5\n1,,\n0.5,0.5,0.5\n", 4, "strictly increasing"),  # gaps count for time order
    ("t,dx,dy,dz\n0,0,0,0\n", 2, "non-zero direction"),
    ("time,x,y\n0,0.5,0.5\n", 1, "header"),
    ("t,gx,gy\n0,0.5,0.5\n1,0.5,0.5\n0.5,0.5,0.5\n", 4, "strictly increasing"),
    ("t,gx,gy\n0,0.5,0.5\n0,0.6,0.5\n", 3, "strictly increasing"),
])
def test_trace_bad_rows_refused_with_line_number(tmp_path, body, line, what):
    p = _write(tmp_path, "bad.csv", body)
    with pytest.raises(ConfigError) as err:
        TraceGaze.from_file(p, CAM)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"gaze trace bad.csv line {line}:"), msg
    assert what in msg


def test_trace_gaps_hold_the_last_valid_gaze(tmp_path):
    # a real eye-tracker export: empty fields during a blink, NaN during a lost track
    body = ("t,gx,gy\n0.0,0.2,0.4\n1.0,0.6,0.8\n2.0,,\n2.3083,,\n3.0,nan,NaN\n4.0,0.1,0.1\n"
            "5.0,0.3,nan\n6.0,0.5,0.5\n")
    tr = TraceGaze.from_file(_write(tmp_path, "blink.csv", body), CAM)
    assert tr.gap_samples == 4
    assert tr.describe() == {"source": "TraceGaze", "kind": "image", "samples": 8, "gap_samples": 4,
                             "duration_s": 6.0}
    for t in (1.0, 2.0, 2.5, 3.0):                         # the gap holds the last valid gaze
        np.testing.assert_allclose(tr.sample(t).uv, [0.6, 0.8], atol=1e-12)
    np.testing.assert_allclose(tr.sample(3.5).uv, [0.35, 0.45], atol=1e-12)   # then one ordinary interval
    np.testing.assert_allclose(tr.sample(5.0).uv, [0.1, 0.1], atol=1e-12)     # a half-NaN sample is a gap
    assert np.all(np.isfinite(tr.values))


def test_trace_leading_gap_and_direction_gap(tmp_path):
    tr = TraceGaze.from_file(_write(tmp_path, "lead.csv", "t,dx,dy,dz\n0,,,\n1,nan,nan,nan\n2,0,0,1\n"), CAM)
    assert tr.gap_samples == 2
    np.testing.assert_allclose(tr.sample(0.0).direction, CAM.basis()[2], atol=1e-12)   # the first valid one


def test_trace_only_gaps_refused(tmp_path):
    with pytest.raises(ConfigError, match="no valid gaze sample") as err:
        TraceGaze.from_file(_write(tmp_path, "g.csv", "t,gx,gy\n0,,\n1,nan,nan\n"), CAM)
    assert "\n" not in str(err.value)


def test_trace_empty_or_missing(tmp_path):
    with pytest.raises(ConfigError, match="no samples"):
        TraceGaze.from_file(_write(tmp_path, "e.csv", "t,gx,gy\n"), CAM)
    with pytest.raises(ConfigError, match="empty file"):
        TraceGaze.from_file(_write(tmp_path, "e2.csv", "# nothing\n"), CAM)
    with pytest.raises(ConfigError, match="cannot read"):
        TraceGaze.from_file(tmp_path / "missing.csv", CAM)


# ----------------------------------------------------------------------------------------------
# scripted paths
PATH_TOML = """
[[targets]]
t = 0.0
target = [0.5, 0.5, 0.5]

[[targets]]
t = 1.0
target = [0.9, 0.5, 0.5]
mode = "pursuit"

[[targets]]
t = 2.0
target = [0.1, 0.2, 0.5]
mode = "saccade"
"""


def test_path_pursuit_and_saccade(tmp_path):
    pg = PathGaze.from_file(_write(tmp_path, "scan.toml", PATH_TOML), CAM)
    np.testing.assert_allclose(pg.point_at(-1.0), [0.5, 0.5, 0.5])
    np.testing.assert_allclose(pg.point_at(0.25), [0.6, 0.5, 0.5])           # smooth pursuit
    np.testing.assert_allclose(pg.point_at(1.0), [0.9, 0.5, 0.5])
    np.testing.assert_allclose(pg.point_at(1.99), [0.9, 0.5, 0.5])           # fixation before the saccade
    np.testing.assert_allclose(pg.point_at(2.0), [0.1, 0.2, 0.5])            # jumped
    np.testing.assert_allclose(pg.point_at(5.0), [0.1, 0.2, 0.5])
    s = pg.sample(0.25)
    np.testing.assert_allclose(s.uv, _uv_of_point(CAM, [0.6, 0.5, 0.5]), atol=1e-5)
    # pursuit moves the gaze continuously: no jump between consecutive 60 Hz frames
    uvs = np.array([pg.sample(t).uv for t in np.arange(0.0, 1.0, 1 / 60)])
    assert np.abs(np.diff(uvs, axis=0)).max() < 0.01


def test_path_json_list_equals_toml(tmp_path):
    items = [{"t": 0, "target": [0.5, 0.5, 0.5]}, {"t": 1, "target": [0.9, 0.5, 0.5], "mode": "pursuit"}]
    a = PathGaze.from_file(_write(tmp_path, "p.json", json.dumps(items)), CAM)
    b = PathGaze.from_file(_write(tmp_path, "q.json", json.dumps({"targets": items})), CAM)
    np.testing.assert_allclose(a.point_at(0.5), [0.7, 0.5, 0.5])
    np.testing.assert_allclose(b.point_at(0.5), [0.7, 0.5, 0.5])


@pytest.mark.parametrize("text, what", [
    ('[[targets]]\nt = 1.0\ntarget = [0, 0, 0]\n[[targets]]\nt = 0.5\ntarget = [1, 0, 0]\n', "must be greater"),
    ('[[targets]]\nt = 0\ntarget = [0, 0]\n', "targets.0.target"),
    ('[[targets]]\nt = 0\ntarget = [0, 0, 0]\nmode = "jump"\n', "targets.0.mode"),
    ('[[targets]]\nt = -1\ntarget = [0, 0, 0]\n', "targets.0.t"),
    ('[[targets]]\nt = 0\ntarget = [0, 0, 0]\nspeed = 2\n', "unknown field"),
    ('targets = []\n', "targets"),
    ('target = [0, 0, 0]\n', "expected a list 'targets'"),
    ('[[targets]\n', "invalid TOML"),
])
def test_path_bad_files_refused(tmp_path, text, what):
    with pytest.raises(ConfigError) as err:
        PathGaze.from_file(_write(tmp_path, "bad.toml", text), CAM)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("gaze path bad.toml"), msg
    assert what in msg, msg


# ----------------------------------------------------------------------------------------------
def test_gaze_from_spec(tmp_path):
    assert isinstance(gaze_from_spec("center", CAM), CenterGaze)
    assert isinstance(gaze_from_spec("", CAM), CenterGaze)
    g = gaze_from_spec("fixed:0.8, 0.3,0.5", CAM)
    assert isinstance(g, FixedGaze)
    np.testing.assert_allclose(g.point, [0.8, 0.3, 0.5])
    assert isinstance(gaze_from_spec("mouse", CAM), MouseGaze)
    assert isinstance(gaze_from_spec(f"path:{_write(tmp_path, 's.toml', PATH_TOML)}", CAM), PathGaze)
    tr = gaze_from_spec(f"trace:{_write(tmp_path, 'r.csv', 't,gx,gy' + chr(10) + '0,0.5,0.5' + chr(10))}", CAM)
    assert isinstance(tr, TraceGaze)
    for bad in ["fixed:1,2", "fixed:a,b,c", "fixed:1,2,inf", "spiral", "path:", "center:1"]:
        with pytest.raises(ConfigError, match="^--gaze: expected"):
            gaze_from_spec(bad, CAM)
