"""``--export mesh``: a surface mesh per saved frame, reconstructed with splashsurf's Python
bindings (``pysplashsurf``, the optional extra ``vipfluid[mesh]``).

DIR/mesh/frame_NNNNN.ply (Blender imports PLY; numbered files as a sequence), the same surface as
DIR/mesh/frame_NNNNN.vtu, and DIR/mesh/surface.pvd listing the .vtu files with their times
(ParaView). Parameters follow splashsurf's defaults in multiples of the particle radius; a run
with several particle levels is reconstructed with the finest radius present (splashsurf takes
one radius), so coarse particles count as fine ones of the same centre.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import ConfigError

MISSING = ("--export mesh: needs the optional package pysplashsurf "
           "(pip install 'vipfluid[mesh]' or pip install pysplashsurf)")


def require_pysplashsurf():
    try:
        import pysplashsurf
    except ImportError:
        raise ConfigError(MISSING) from None
    return pysplashsurf


def reconstruct(x: np.ndarray, radius: float, smoothing_length: float = 2.0, cube_size: float = 0.75,
                iso: float = 0.6, smoothing_iters: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Surface of particles ``x`` (n, 3) of ``radius`` (m): (vertices (v, 3) float64, triangles (t, 3) int64)."""
    ps = require_pysplashsurf()
    x = np.ascontiguousarray(np.asarray(x, np.float64).reshape(-1, 3))   # a strided array is misread
    if x.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    mesh, _rec = ps.reconstruction_pipeline(x, particle_radius=float(radius), smoothing_length=smoothing_length,
                                            cube_size=cube_size, iso_surface_threshold=iso,
                                            mesh_smoothing_iters=smoothing_iters, mesh_cleanup=True,
                                            multi_threading=True)
    tm = mesh.mesh
    return np.asarray(tm.vertices, np.float64), np.asarray(tm.triangles, np.int64)


class MeshWriter:
    """Writes DIR/mesh/frame_NNNNN.{ply,vtu} and keeps DIR/mesh/surface.pvd up to date."""

    def __init__(self, out: str | Path):
        require_pysplashsurf()
        self.dir = Path(out) / "mesh"
        self._frames: list[tuple[float, str]] = []

    def write(self, frame: int, sim_time: float, state: dict) -> dict:
        import meshio

        from .output import _atomic
        r = np.asarray(state["r"], np.float64)
        v, t = reconstruct(state["x"], float(r.min()) if r.size else 0.01)
        self.dir.mkdir(parents=True, exist_ok=True)
        mesh = meshio.Mesh(points=v.astype(np.float32), cells=[("triangle", t.astype(np.int32))])
        stem = f"frame_{frame:05d}"
        _atomic(self.dir / f"{stem}.ply", lambda tmp: meshio.write(tmp, mesh, file_format="ply", binary=True))
        _atomic(self.dir / f"{stem}.vtu", lambda tmp: meshio.write(tmp, mesh, file_format="vtu"))
        self._frames.append((sim_time, f"{stem}.vtu"))
        body = "".join(f'    <DataSet timestep="{tt:.6f}" part="0" file="{f}"/>\n' for tt, f in self._frames)
        xml = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
               + body + "  </Collection>\n</VTKFile>\n")
        _atomic(self.dir / "surface.pvd", lambda tmp: Path(tmp).write_text(xml))
        return {"vertices": int(v.shape[0]), "triangles": int(t.shape[0])}
