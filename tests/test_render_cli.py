"""Command line of issue 15: --resolution / --hmd, --set render.*, --export mesh, diffuse columns."""
from __future__ import annotations

import csv
import sys

import pytest


FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)

def _main(argv):
    from vipfluid.cli import main
    return main(argv)


@pytest.mark.parametrize("argv, msg", [
    (["--resolution", "12x7"], "--resolution: width and height must be in"),
    (["--resolution", "wide"], "--resolution: expected WIDTHxHEIGHT"),
    (["--resolution", "800x600", "--width", "640"], "--resolution: give either"),
    (["--hmd", "--resolution", "800x600"], "--hmd: sets 1440x1600"),
    (["--set", "render.bogus=1"], "--set render.bogus: unknown render setting"),
    (["--set", "render.aniso_max_ratio=0.5"], "--set render.aniso_max_ratio"),
    (["--set", "render.diffuse=3"], "--set render.diffuse: expected true or false"),
])
def test_bad_view_arguments_one_line(tmp_path, capsys, argv, msg):
    out = tmp_path / "run"
    with pytest.raises(SystemExit) if "wide" in argv or "12x7" in argv else _nullctx():
        rc = _main(["run", "--scene", "single-dam", "--n-star", "8", "--frames", "1", "--out", str(out),
                    "--render", "--quiet"] + argv)
        assert rc == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and len(err.splitlines()) == 1
    assert not out.exists()


class _nullctx:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


def test_resolve_view_presets():
    import argparse

    from vipfluid.view_presets import HMD_EYE, resolve_view
    a = argparse.Namespace(resolution=None, hmd=True, width=None, height=None, stereo=False)
    resolve_view(a)
    assert (a.width, a.height, a.stereo) == (*HMD_EYE, True)
    a = argparse.Namespace(resolution=(1280, 720), hmd=False, width=None, height=None, stereo=False)
    resolve_view(a)
    assert (a.width, a.height, a.stereo) == (1280, 720, False)
    a = argparse.Namespace(resolution=None, hmd=False, width=None, height=None, stereo=False)
    resolve_view(a)
    assert (a.width, a.height) == (640, 360)


def test_export_mesh_missing_pysplashsurf_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pysplashsurf", None)      # import fails
    out = tmp_path / "run"
    rc = _main(["run", "--scene", "single-dam", "--n-star", "8", "--frames", "1", "--out", str(out),
                "--export", "mesh", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "pysplashsurf" in err and len(err.splitlines()) == 1
    assert not out.exists()


@pytest.mark.slow
def test_run_render_diffuse_columns_and_mesh(tmp_path):
    pytest.importorskip("pysplashsurf", reason="pysplashsurf is in the test extra; install .[test]")
    out = tmp_path / "run"
    rc = _main(["run", "--scene", "single-dam", "--n-star", "40", "--frames", "3", "--save-every", "3",
                "--out", str(out), "--render", "--resolution", "96x54", "--export", "mesh", "--quiet"])
    assert rc == 0
    with open(out / "frames.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert all(r["diffuse"] != "" and float(r["diffuse_ms"]) > 0 for r in rows)
    assert (out / "mesh" / "frame_00003.ply").stat().st_size > 100
    assert 'file="frame_00003.vtu"' in (out / "mesh" / "surface.pvd").read_text()
    import json
    man = json.loads((out / "manifest.json").read_text())
    assert man["render"]["width"] == 96 and man["render"]["settings"]["anisotropic"] is True
