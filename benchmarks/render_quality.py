"""Issue 15's measurements of the shaded view: a script, not a test (minutes on 2 CPU cores).

    VIPFLUID_THREADS=1 python benchmarks/render_quality.py [--n-star 250] [--frames 50 100 150]
        [--parts pool,mesh,timing,figure] [--out benchmarks/results/render_quality.json]
        [--figure docs/img/render-old-vs-new.jpg] [--cache runs/render_quality]

1. pool: a resting pool (hires, settled --pool-seconds, at each --pool-n-star), rendered isotropic
   and anisotropic at 960x540: the share of the liquid's top-surface pixels whose world normal is
   within 3 deg of straight up (the band less than 3 r below the nominal rest height, and that band
   away from the walls and the open front by 3 r and 5 r), and the mean absolute per-pixel change of
   the shaded image (0..255) from one frame to the next.
2. mesh: for frames 50/100/150 of each scene (hires), the SSF depth buffer against the depth of the
   splashsurf mesh of the same particles, rasterised here at the same camera (ray-triangle per pixel
   in a Taichi kernel, depth-tested against the same environment and clipped to the scene's domain:
   the liquid ends at the tank's walls): median and 90th percentile of |difference| / r over pixels
   both cover, and each one's coverage of the other's pixels; also the share of pixels where the
   mesh ends at a wall and the median over the others.
3. timing: ms per pass of today's shaded path (spheres, no diffuse) and of the new one (anisotropic
   + diffuse particles, with the diffuse step itself) at 960x540 and at the --hmd resolution
   (1440x1600 per eye, stereo), on single-dam frame 100 (hires).
4. figure: old against new, all three scenes, the frames above, hires and vip.

Simulated states are cached in --cache (npz) so that a rerun only renders.
"""

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

SCENES = ("single-dam", "jet-impact", "faucet")
UP_TOL_DEG = 3.0


# ------------------------------------------------------------------------------------------------
# simulation (cached)
def simulate(scene: str, method: str, n_star: int, frames: list[int], cache: Path, seed: int = 0) -> dict:
    """{frame: {x, v, r, level, diffuse, diffuse_ms}} for the asked frames; diffuse particles are
    stepped every frame, as `vipfluid run --render` does."""
    path = cache / f"{scene}-{method}-{n_star}-{max(frames)}.npz"
    if path.exists():
        z = np.load(path)
        return {f: {k: z[f"{f}_{k}"] for k in ("x", "v", "r", "level", "diffuse", "diffuse_ms")} for f in frames}
    from vipfluid import Simulation
    from vipfluid.render.diffuse import DiffuseParticles
    sim = Simulation(scene, n_star=n_star, method=method, seed=seed, arch="cpu", view_size=(960, 540))
    sc = sim.scene
    d = DiffuseParticles(seed=seed, gravity=sim.cfg.gravity, domain=(sc.domain.min, sc.domain.max))
    out, ms = {}, []
    t0 = time.perf_counter()
    for f in range(1, max(frames) + 1):
        sim.step()
        st = sim.state()
        ms.append(d.step(st["x"], st["v"], st["r"], sim.cfg.frame_dt)["ms"])
        if f in frames:
            out[f] = {"x": st["x"], "v": st["v"], "r": st["r"], "level": st["level"], "diffuse": d.x.copy(),
                      "diffuse_ms": np.array(ms[-20:])}
    print(f"  simulated {scene} {method} n*={n_star}: {max(frames)} frames in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)
    cache.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **{f"{f}_{k}": v for f, s in out.items() for k, v in s.items()})
    return out


def pool_scene():
    from vipfluid.scenes import scene_from_dict
    return scene_from_dict({
        "name": "pool", "description": "a resting pool",
        "domain": {"min": [0.0, 0.0, 0.0], "max": [1.0, 0.6, 0.6]},
        "fluid": {"blocks": [{"min": [0.0, 0.0, 0.0], "max": [1.0, 0.15, 0.6]}]},
        "camera": {"eye": [0.5, 0.9, 1.3], "look_at": [0.5, 0.1, 0.3], "fov_y_deg": 50.0},
        "defaults": {"n_star": 250, "frames": 120}})


# ------------------------------------------------------------------------------------------------
def renderers(scene, w, h, stereo=False):
    from vipfluid.render.scene_view import renderer_for
    old = renderer_for(scene, "shaded", stereo, w, h, 4, share_buffers=False)
    new = renderer_for(scene, "shaded", stereo, w, h, 4, share_buffers=False, anisotropic=True)
    return old, new


def world_normals(ren) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mask, world normal (H, W, 3), world position (H, W, 3)) of the last mono frame."""
    g = ren.gbuffer.numpy()
    cam = ren.camera
    R, U, F = cam.basis()
    n = g["normal"]
    nw = n[..., :1] * R + n[..., 1:2] * U - n[..., 2:3] * F
    jj, ii = np.mgrid[0:cam.height, 0:cam.width]
    f = cam.focal_px
    d = (R * ((ii + 0.5 - cam.width / 2) / f)[..., None] - U * ((jj + 0.5 - cam.height / 2) / f)[..., None] + F)
    z = np.where(g["mask"], g["depth"], 0.0)
    p = np.asarray(cam.eye) + z[..., None] * d
    return g["mask"], nw, p


POOL_REST_Y, POOL_MAX = 0.15, (1.0, 0.6)


def pool(n_star: int, seconds: float, cache: Path) -> dict:
    from vipfluid import Simulation
    sc = pool_scene()
    path = cache / f"pool-{n_star}-{seconds}.npz"
    if path.exists():
        z = np.load(path)
        a, b, r = z["a"], z["b"], z["r"]
    else:
        sim = Simulation(sc, n_star=n_star, method="hires", seed=0, arch="cpu")
        for _ in range(int(round(seconds * 60))):
            sim.step()
        a = sim.state()["x"]
        sim.step()
        b, r = sim.state()["x"], sim.state()["r"]
        cache.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, a=a, b=b, r=r)
    r0 = float(r.min())
    res = {"n_star": n_star, "particles": int(len(a)), "r": r0, "settled_s": seconds, "resolution": "960x540",
           "top_layer_y_r": float(np.median(a[a[:, 1] > a[:, 1].max() - 2.2 * r0, 1]) / r0)}
    for name, ren in zip(("isotropic", "anisotropic"), renderers(sc, 960, 540), strict=True):
        img0 = ren.render(a, r).astype(np.int16)
        mask, nw, p = world_normals(ren)
        # as defined first: less than 3 r below the block's nominal rest height. The settled pool's
        # surface is ~1 r lower (compression), so with the surface drawn where it is this band
        # also takes in ~2 r of the open front face (seen head-on) and the menisci at the walls.
        top = p[..., 1] > POOL_REST_Y - 3.0 * r0
        sel = mask & top
        ang = np.degrees(np.arccos(np.clip(nw[..., 1], -1, 1)))
        img1 = ren.render(b, r).astype(np.int16)
        row = {"surface_px": int(sel.sum()), "within_3deg": float(np.mean(ang[sel] < UP_TOL_DEG)),
               "median_deg": float(np.median(ang[sel])), "p95_deg": float(np.percentile(ang[sel], 95)),
               "surface_y_r": float(np.median(p[..., 1][sel]) / r0),
               "flicker_mean_abs": float(np.abs(img1 - img0).mean()),
               "flicker_mean_abs_liquid": float(np.abs(img1 - img0)[mask].mean())}
        # the top face away from its edges: the same band, and the footprint inset by m from the
        # walls and the open front (excludes the front face and the menisci, as intended)
        for m in (3, 5):
            mm = sel & (p[..., 0] > m * r0) & (p[..., 0] < POOL_MAX[0] - m * r0) & (p[..., 2] > m * r0) \
                & (p[..., 2] < POOL_MAX[1] - m * r0)
            row[f"inset{m}r"] = {"surface_px": int(mm.sum()), "within_3deg": float(np.mean(ang[mm] < UP_TOL_DEG)),
                                 "median_deg": float(np.median(ang[mm])), "p95_deg": float(np.percentile(ang[mm], 95))}
        res[name] = row
    return res


# ------------------------------------------------------------------------------------------------
# mesh rasteriser (Taichi): exact ray-triangle depth per pixel, integer atomic min (deterministic)
_RASTER = None


def _raster_kernel():
    global _RASTER
    if _RASTER is not None:
        return _RASTER
    import taichi as ti

    from vipfluid.render import kernels as K

    @ti.kernel
    def raster(nt: ti.i32, cam: ti.template(), v: ti.types.ndarray(), tri: ti.types.ndarray(),
               env_depth: ti.template(), bits: ti.template()):
        fc = cam[4]
        wh = cam[5]
        for t in range(nt):
            a = K._to_eye(cam, ti.math.vec3(v[tri[t, 0], 0], v[tri[t, 0], 1], v[tri[t, 0], 2]))
            b = K._to_eye(cam, ti.math.vec3(v[tri[t, 1], 0], v[tri[t, 1], 1], v[tri[t, 1], 2]))
            c = K._to_eye(cam, ti.math.vec3(v[tri[t, 2], 0], v[tri[t, 2], 1], v[tri[t, 2], 2]))
            if a.z > 1e-3 and b.z > 1e-3 and c.z > 1e-3:
                ax, ay = fc[1] + fc[0] * a.x / a.z, fc[2] - fc[0] * a.y / a.z
                bx, by = fc[1] + fc[0] * b.x / b.z, fc[2] - fc[0] * b.y / b.z
                cx, cy = fc[1] + fc[0] * c.x / c.z, fc[2] - fc[0] * c.y / c.z
                x0 = ti.max(ti.cast(ti.floor(ti.min(ax, ti.min(bx, cx))), ti.i32), 0)
                x1 = ti.min(ti.cast(ti.floor(ti.max(ax, ti.max(bx, cx))), ti.i32) + 1, ti.cast(wh[0], ti.i32))
                y0 = ti.max(ti.cast(ti.floor(ti.min(ay, ti.min(by, cy))), ti.i32), 0)
                y1 = ti.min(ti.cast(ti.floor(ti.max(ay, ti.max(by, cy))), ti.i32) + 1, ti.cast(wh[1], ti.i32))
                nrm = (b - a).cross(c - a)
                den_area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
                if ti.abs(den_area) > 1e-12:
                    for py in range(y0, y1):
                        for px in range(x0, x1):
                            qx = px + 0.5
                            qy = py + 0.5
                            w0 = ((bx - qx) * (cy - qy) - (by - qy) * (cx - qx)) / den_area
                            w1 = ((cx - qx) * (ay - qy) - (cy - qy) * (ax - qx)) / den_area
                            w2 = 1.0 - w0 - w1
                            if w0 >= 0.0 and w1 >= 0.0 and w2 >= 0.0:
                                D = K._ray(cam, qx, qy)
                                dn = nrm.dot(D)
                                if ti.abs(dn) > 1e-20:
                                    z = nrm.dot(a) / dn
                                    if z > 0.0 and z < env_depth[py, px]:
                                        ti.atomic_min(bits[py, px], ti.bit_cast(z, ti.i32))
    _RASTER = raster
    return raster


def container_clip(cam, box) -> tuple[np.ndarray, np.ndarray]:
    """Eye depths (entry, exit) of each pixel's ray in the box ((x0, y0, z0), (x1, y1, z1))."""
    R, U, F = cam.basis()
    jj, ii = np.mgrid[0:cam.height, 0:cam.width]
    f = cam.focal_px
    d = (R * ((ii + 0.5 - cam.width / 2) / f)[..., None] - U * ((jj + 0.5 - cam.height / 2) / f)[..., None] + F)
    o = np.asarray(cam.eye, np.float64)
    lo, hi = (np.asarray(c, np.float64) for c in box)
    with np.errstate(divide="ignore", invalid="ignore"):
        ta, tb = (lo - o) / d, (hi - o) / d
    t0 = np.maximum(np.nanmax(np.minimum(ta, tb), axis=-1), 0.0)
    t1 = np.nanmin(np.maximum(ta, tb), axis=-1)
    return t0, t1


def mesh_depth(ren, verts: np.ndarray, tris: np.ndarray, container=None) -> np.ndarray:
    """Eye depth of the mesh per pixel of ``ren``'s last (mono) frame, inf where none.

    ``container``: the scene's domain; the liquid ends at its walls, so where the mesh's first hit
    lies outside it (splashsurf's surface of particles resting against a wall bulges ~1 r through
    the wall) the depth is the ray's entry into the container, and a first hit beyond the ray's
    exit is no hit. The SSF's anisotropic path clips its splats the same way."""
    import taichi as ti

    from vipfluid.render import kernels as K
    b = ren._b
    bits = ti.field(ti.i32, shape=(ren.camera.height, ren.camera.width))
    bits.fill(K.FAR_BITS)
    _raster_kernel()(int(len(tris)), b.cam, np.ascontiguousarray(verts, np.float32),
                     np.ascontiguousarray(tris, np.int32), b.env_depth, bits)
    z = bits.to_numpy().view(np.float32).astype(np.float64)
    z[z >= 1e29] = np.inf
    if container is not None:
        t0, t1 = container_clip(ren.camera, container)
        z = np.where(z > t1, np.inf, np.maximum(z, t0))
    return z


def mesh_compare(states: dict, scene_name: str) -> list[dict]:
    from vipfluid.io.mesh import reconstruct
    from vipfluid.scenes import load_scene
    sc = load_scene(scene_name)
    box = (tuple(sc.domain.min), tuple(sc.domain.max))
    rows = []
    old, new = renderers(sc, 960, 540)
    from vipfluid.render.scene_view import renderer_for
    yu_turk = renderer_for(sc, "shaded", False, 960, 540, 4, share_buffers=False, anisotropic=True,
                           aniso_centres="laplacian", aniso_axes="volume", container=False)
    for f, s in states.items():
        r = float(s["r"].min())
        t0 = time.perf_counter()
        v, t = reconstruct(s["x"], r)
        mesh_s = time.perf_counter() - t0
        for name, ren in (("isotropic", old), ("anisotropic", new), ("anisotropic, Yu & Turk (before)", yu_turk)):
            ren.render(s["x"], s["r"])
            g = ren.gbuffer.numpy()
            zm = mesh_depth(ren, v, t, box)
            ms, mm = g["mask"], np.isfinite(zm)
            both = ms & mm
            d = np.abs(g["depth"][both] - zm[both]) / r
            # pixels where the mesh ends at a container wall (the liquid against the open front
            # wall): both depths are the wall's there when the SSF is clipped too
            t_in, _ = container_clip(ren.camera, box)
            wall = np.abs(zm[both] - t_in[both]) < 1e-6 * t_in[both]
            rows.append({"scene": scene_name, "frame": f, "path": name, "r": r, "resolution": "960x540",
                         "median_r": float(np.median(d)) if d.size else None,
                         "p90_r": float(np.percentile(d, 90)) if d.size else None,
                         "ssf_covers_mesh": float(both.sum() / max(mm.sum(), 1)),
                         "mesh_covers_ssf": float(both.sum() / max(ms.sum(), 1)),
                         "signed_median_r": float(np.median((g["depth"][both] - zm[both]) / r)) if d.size else None,
                         "mesh_on_wall": float(wall.mean()) if d.size else None,
                         "median_r_off_wall": float(np.median(d[~wall])) if (~wall).any() else None,
                         "p90_r_off_wall": float(np.percentile(d[~wall], 90)) if (~wall).any() else None,
                         "triangles": int(len(t)), "mesh_s": mesh_s})
    return rows


# ------------------------------------------------------------------------------------------------
def timing(state: dict, reps: int = 7) -> list[dict]:
    from vipfluid.scenes import load_scene
    sc = load_scene("single-dam")
    out = []
    diffuse_step_ms = float(np.median(state["diffuse_ms"]))
    for (w, h, stereo, label) in ((960, 540, False, "960x540"), (1440, 1600, True, "hmd 1440x1600 x2")):
        old, new = renderers(sc, w, h, stereo)
        row = {"resolution": label, "particles": int(len(state["x"])), "diffuse": int(len(state["diffuse"])),
               "diffuse_step_ms": diffuse_step_ms}
        for name, ren, kw in (("old", old, {}), ("new", new, {"diffuse": state["diffuse"]})):
            ren.render(state["x"], state["r"], **kw)            # warm-up: compilation
            samples = []
            for _ in range(reps):
                ren.render(state["x"], state["r"], **kw)
                samples.append(dict(ren.timings))
            row[name] = {k: statistics.median(s.get(k, 0.0) for s in samples) for k in samples[0]}
        row["new_total_with_step"] = row["new"]["total"] + diffuse_step_ms
        row["overhead"] = row["new_total_with_step"] / row["old"]["total"] - 1.0
        out.append(row)
        print(f"  timing {label}: old {row['old']['total']:.0f} ms, new {row['new']['total']:.0f} ms "
              f"+ diffuse step {diffuse_step_ms:.0f} ms: {100 * row['overhead']:+.0f} %", file=sys.stderr)
    return out


# ------------------------------------------------------------------------------------------------
def figure(all_states: dict, frames: list[int], path: Path, panel=(288, 162)) -> None:
    """Rows: scene x method; columns: frame x (old, new), each a 960x540 render shown at ``panel`` px.
    No labels: docs/results/render-quality.md names the rows and columns."""
    import imageio.v3 as iio

    from vipfluid.scenes import load_scene
    from skimage.transform import resize
    rows = []
    for (scene, _method), states in all_states.items():
        old, new = renderers(load_scene(scene), 960, 540)
        row = []
        for f in frames:
            s = states[f]
            for ren, kw in ((old, {}), (new, {"diffuse": s["diffuse"]})):
                img = ren.render(s["x"], s["r"], **kw)
                img = (resize(img, (panel[1], panel[0], 3), anti_aliasing=True) * 255 + 0.5).astype(np.uint8)
                row.append(img)
        rows.append(np.concatenate(row, axis=1))
    grid = np.concatenate(rows, axis=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, grid, quality=72) if path.suffix.lower() in (".jpg", ".jpeg") else iio.imwrite(path, grid)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-star", type=int, default=250)
    ap.add_argument("--frames", type=int, nargs="+", default=[50, 100, 150])
    ap.add_argument("--pool-seconds", type=float, default=2.0)
    ap.add_argument("--pool-n-star", type=int, nargs="+", default=None, help="pool n* (default: --n-star)")
    ap.add_argument("--parts", default="pool,mesh,timing,figure")
    ap.add_argument("--methods", default="hires,vip", help="figure rows")
    ap.add_argument("--out", default="benchmarks/results/render_quality.json")
    ap.add_argument("--figure", default="docs/img/render-old-vs-new.jpg")
    ap.add_argument("--cache", default="runs/render_quality")
    a = ap.parse_args(argv)
    import vipfluid.backend
    vipfluid.backend.init("cpu", threads=int(os.environ.get("VIPFLUID_THREADS", "0")) or None)
    parts = set(a.parts.split(","))
    cache = Path(a.cache)
    res = {"n_star": a.n_star, "frames": a.frames, "machine": f"{platform.processor() or platform.machine()}, "
           f"{os.cpu_count()} CPUs, VIPFLUID_THREADS={os.environ.get('VIPFLUID_THREADS', '')}"}
    t_all = time.perf_counter()
    if "pool" in parts:
        res["pool"] = [pool(n, a.pool_seconds, cache) for n in (a.pool_n_star or [a.n_star])]
        print(json.dumps(res["pool"], indent=1), file=sys.stderr)
    states = {}
    methods = a.methods.split(",")
    if parts & {"mesh", "timing", "figure"}:
        for sc in SCENES:
            for m in (methods if "figure" in parts else ["hires"]):
                states[(sc, m)] = simulate(sc, m, a.n_star, a.frames, cache)
    if "mesh" in parts:
        res["mesh"] = []
        for sc in SCENES:
            res["mesh"] += mesh_compare(states[(sc, "hires")], sc)
        for r in res["mesh"]:
            if r["median_r"] is None:
                print(f"  mesh {r['scene']}@{r['frame']} {r['path']}: no pixel covered by both", file=sys.stderr)
                continue
            print(f"  mesh {r['scene']}@{r['frame']} {r['path']}: median {r['median_r']:.2f} r, p90 {r['p90_r']:.2f} r,"
                  f" signed median {r['signed_median_r']:+.2f} r, ssf covers {100 * r['ssf_covers_mesh']:.1f} %, "
                  f"mesh covers {100 * r['mesh_covers_ssf']:.1f} %; on a wall {100 * r['mesh_on_wall']:.0f} %, "
                  f"off it median {r['median_r_off_wall']:.2f} r p90 {r['p90_r_off_wall']:.2f} r", file=sys.stderr)
    if "timing" in parts:
        mid = a.frames[len(a.frames) // 2]
        res["timing"] = timing(states[("single-dam", "hires")][mid])
    if "figure" in parts:
        figure({k: v for k, v in states.items() if k[1] in methods}, a.frames, Path(a.figure))
        res["figure"] = a.figure
    res["wall_s"] = time.perf_counter() - t_all
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=1))
    print(f"wrote {a.out} ({res['wall_s']:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
