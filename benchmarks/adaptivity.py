"""Does split/merge heat the liquid? vip and fovfluid against hires, one table (issue 12).

    PYTHONPATH=src python benchmarks/adaptivity.py --n-star 2000 --seeds 0,1,2 \
        --scenes single-dam,jet-impact,faucet --frames 200 --out docs/results/adaptivity-2000.json

Per run (scene, method, n*, seed; every run in this process, one after the other):

* kinetic energy 1/2 sum m v^2 (J), mean over frames 151-200, and its ratio to hires of the
  same scene, n* and seed; median largest speed; mean CFL substeps; mean particle count;
  median wall ms per frame;
* churn, frames 101-200 (by particle id): the mass fraction whose level changes per frame, the
  share of changes that come within 30 frames of the previous change of the same material
  (reversals: the other way; cascades: the same way), the share of merges that undo a split
  younger than 30 frames, and the largest level difference between neighbours (sampled);
* with ``--paired K``: the paired one-frame test on K frames between 101 and 199: from the same
  state, one frame with and one without that frame's adaptation; the energy (kinetic and
  kinetic + potential) the adaptation adds, against what the solver loses in that frame, and
  the change of the constraint read by the particles around each event right after it.
"""
from __future__ import annotations

import argparse
import json
import statistics as st
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


# ---------------------------------------------------------------- exact state copies (paired test)
def _walk(obj, seen, out):
    """Every vipfluid object reachable from ``obj`` (by attribute, list and dict)."""
    if id(obj) in seen:
        return
    seen.add(id(obj))
    mod = type(obj).__module__ or ""
    from pydantic import BaseModel
    dc = getattr(type(obj), "__dataclass_params__", None)
    if not mod.startswith("vipfluid") or isinstance(obj, BaseModel) or (dc is not None and dc.frozen):
        return                                   # configs and tables are frozen: nothing to restore
    out.append(obj)
    for v in list(vars(obj).values()):
        for w in (v if isinstance(v, (list, tuple)) else v.values() if isinstance(v, dict) else [v]):
            if hasattr(w, "__dict__") and not isinstance(w, type):
                _walk(w, seen, out)


def snapshot(sim) -> list:
    """All Taichi fields and plain host attributes of the simulation's objects."""
    import copy

    import taichi as ti
    objs: list = []
    _walk(sim, set(), objs)
    snap = []
    for o in objs:
        for k, v in vars(o).items():
            if isinstance(v, ti.Field):
                snap.append((o, k, "f", v.to_numpy()))
            elif isinstance(v, (int, float, bool, str, np.ndarray, np.generic, type(None))) or (
                    isinstance(v, (list, tuple, dict)) and not any(hasattr(w, "__dict__") for w in
                                                                  (v.values() if isinstance(v, dict) else v))):
                snap.append((o, k, "h", copy.deepcopy(v)))
    return snap


def restore(snap) -> None:
    import copy
    for o, k, kind, val in snap:
        if kind == "f":
            getattr(o, k).from_numpy(val)
        else:
            setattr(o, k, copy.deepcopy(val))


# ---------------------------------------------------------------- one run
def energies(sim, emitted_from: int | None = None) -> tuple[float, float]:
    """(kinetic, potential) energy in J; with ``emitted_from``, of the particles whose pid is
    below it (the material present before this frame's emitters added any)."""
    n = sim.particles.n
    m = sim.particles.m.to_numpy()[:n].astype(np.float64)
    v = sim.particles.v.to_numpy()[:n].astype(np.float64)
    x = sim.particles.x.to_numpy()[:n].astype(np.float64)
    if emitted_from is not None:
        keep = sim.particles.pid.to_numpy()[:n] < emitted_from
        m, v, x = m[keep], v[keep], x[keep]
    ke = 0.5 * float(np.sum(m * np.sum(v * v, 1)))
    g = np.asarray(sim.cfg.gravity, np.float64)
    pe = -float(np.sum(m * (x @ g)))
    return ke, pe


def level_gap(sim) -> tuple[int, float]:
    """Largest level difference between neighbours (the solver's relation: |x_ij| < max(h_ij, h_ji))
    and the share of particles with a neighbour more than one level away."""
    from scipy.spatial import cKDTree

    from vipfluid.solver.kernels import pair_reach_np
    d = sim.state()
    if len(d["x"]) < 2:
        return 0, 0.0
    pairs = cKDTree(d["x"]).query_pairs(float(d["h"].max()), output_type="ndarray")
    if not len(pairs):
        return 0, 0.0
    i, j = pairs[:, 0], pairs[:, 1]
    near = np.linalg.norm(d["x"][i] - d["x"][j], axis=1) < pair_reach_np(d["h"][i], d["h"][j])
    if not near.any():
        return 0, 0.0
    dl = np.abs(d["level"][i] - d["level"][j])[near]
    wide = np.zeros(len(d["x"]), bool)
    wide[i[near][dl > 1]] = True
    wide[j[near][dl > 1]] = True
    return int(dl.max()), float(wide.mean())


def constraint_change(sim, adapt_frame) -> dict:
    """Right after one frame's events: the change of ρ/ρ0 (raw) and of the constraint the solver
    reads, ρ/ρ0 - 1 - δ (effective), for every particle within h of an event, by pid."""
    sim.solver.measure_density()
    rho0 = sim.table.rest_density
    n = sim.particles.n
    pid0 = sim.particles.pid.to_numpy()[:n].copy()
    lev0 = sim.particles.level.to_numpy()[:n].copy()
    raw0 = sim.solver.rho.to_numpy()[:n] / rho0 - 1.0
    eff0 = raw0 - sim.solver.rho_off.to_numpy()[:n]
    st_ = adapt_frame()
    sim.solver.measure_density()
    n1 = sim.particles.n
    pid1 = sim.particles.pid.to_numpy()[:n1]
    lev1 = sim.particles.level.to_numpy()[:n1]
    x1 = sim.particles.x.to_numpy()[:n1]
    raw1 = sim.solver.rho.to_numpy()[:n1] / rho0 - 1.0
    eff1 = raw1 - sim.solver.rho_off.to_numpy()[:n1]
    old = dict(zip(pid0.tolist(), range(n), strict=True))
    idx_old = np.array([old.get(p, -1) for p in pid1.tolist()])
    changed = (idx_old < 0) | (lev1 != lev0[np.maximum(idx_old, 0)])
    if not changed.any():
        return {"events": 0}
    from scipy.spatial import cKDTree
    t = cKDTree(x1)
    near = set()
    h = float(sim.table.support(sim.cfg.n_levels - 1))
    for js in t.query_ball_point(x1[changed], h):
        near.update(js)
    near = np.array(sorted(near))
    # event particles: compare with the parent / the pair's survivor (same pid) where it existed
    # by pid: split children keep their parent's pid in one slot; a merged particle reads the
    # mean of its pair's constraints by construction, so it is compared with nothing here
    merged = (idx_old >= 0) & (lev1 > lev0[np.maximum(idx_old, 0)])
    ok = (idx_old[near] >= 0) & ~merged[near]
    pa = near[ok]
    d_raw = raw1[pa] - raw0[idx_old[pa]]
    d_eff = eff1[pa] - eff0[idx_old[pa]]
    return {"events": int(st_.get("splits", 0) + st_.get("merges", 0)), "particles": int(len(near)),
            "raw_max": float(np.abs(d_raw).max()) if len(d_raw) else 0.0,
            "raw_p99": float(np.percentile(np.abs(d_raw), 99)) if len(d_raw) else 0.0,
            "eff_max": float(np.abs(d_eff).max()) if len(d_eff) else 0.0}


def run(scene: str, method: str, n_star: int, seed: int, frames: int, paired: int, adapt: dict | None,
        gap_every: int) -> dict:
    from vipfluid import Simulation
    from vipfluid.adaptivity.split_merge import C_CHILDREN
    sim = Simulation(scene, n_star=n_star, method=method, seed=seed, adaptivity=adapt)
    rows = []
    # emitted particles against their first target from the saliency model (captured where the
    # targets are computed; vip evaluates every saliency_every frames, and in between an emitted
    # particle has no saliency yet, so its held target says nothing about where it entered)
    entry = {"n": 0, "within1": 0, "exact": 0}
    emitted_last: list[tuple[int, int]] = []
    if sim.method.adaptive and sim.emitters:
        orig_targets = sim._targets

        def _targets(gs, hysteresis, lap=lambda name: None, evaluate=True):
            out = orig_targets(gs, hysteresis, lap, evaluate)
            if not evaluate:
                return out
            n = sim.particles.n
            pid = sim.particles.pid.to_numpy()[:n]
            mask = np.zeros(n, bool)
            for p0, k in emitted_last:
                mask |= (pid >= p0) & (pid < p0 + k)
            if mask.any():
                d = np.abs(sim.particles.level.to_numpy()[:n][mask] - sim._target.to_numpy()[:n][mask])
                entry["n"] += int(mask.sum()); entry["within1"] += int(np.sum(d <= 1)); entry["exact"] += int(np.sum(d == 0))
            emitted_last.clear()
            return out
        sim._targets = _targets
    last_change: dict[int, tuple[int, int]] = {}     # pid -> (frame, direction)
    churn = {"changed_mass": [], "within30_reversal": 0, "within30_cascade": 0, "changes": 0,
             "merges": 0, "merge_undo30": 0}
    gaps = []
    pair_frames = set()
    if paired and method != "hires":
        pair_frames = set(np.linspace(101, frames - 1, paired).astype(int).tolist())
    pairs = []
    for f in range(1, frames + 1):
        pid_before = sim.particles.pid.to_numpy()[: sim.particles.n].copy()
        lev_before = sim.particles.level.to_numpy()[: sim.particles.n].copy()
        m_before = dict(zip(pid_before.tolist(), lev_before.tolist(), strict=True))
        pid0 = sim.particles.next_pid
        if f in pair_frames:
            snap = snapshot(sim)
            e0 = energies(sim)
            orig = sim._adapt_frame
            sim._adapt_frame = lambda: {}
            # the emitters' inflow is not the solver's loss: count the material present at the start
            # (and, with adaptation, the split children: their pids come first)
            sim.step()
            e_no = energies(sim, pid0)
            restore(snap)
            sim._adapt_frame = orig
            cc = constraint_change(sim, orig)
            restore(snap)
            sim.step()
            e_ad = energies(sim, pid0 + int(sim.adapt._ctr[C_CHILDREN]))
            restore(snap)
            pairs.append({"frame": f, "ke0": e0[0], "ke_no": e_no[0], "ke_ad": e_ad[0],
                          "e0": sum(e0), "e_no": sum(e_no), "e_ad": sum(e_ad), **cc})
        t0 = time.perf_counter()
        s = sim.step()
        wall = (time.perf_counter() - t0) * 1e3
        emitted_last.extend(r for e in sim.emitters for r in e.recent if r[0] >= pid0)   # until an evaluation
        ke, pe = energies(sim)
        n = sim.particles.n
        if sim.method.adaptive and f > 100:
            pid = sim.particles.pid.to_numpy()[:n]
            lev = sim.particles.level.to_numpy()[:n]
            m = sim.particles.m.to_numpy()[:n].astype(np.float64)
            ch = 0.0
            child_hi = pid0 + int(sim.adapt._ctr[C_CHILDREN])   # split children come before emitted pids
            for p, lv, mm in zip(pid.tolist(), lev.tolist(), m.tolist(), strict=True):
                before = m_before.get(p)
                if before is not None and before == lv:
                    continue
                if before is None and not (pid0 <= p < child_hi):
                    continue                                    # emitted this frame
                direction = -1 if (before is None or lv < before) else 1
                ch += mm
                prev = last_change.get(p)
                churn["changes"] += 1
                if prev is not None and f - prev[0] < 30:
                    if prev[1] != direction:
                        churn["within30_reversal"] += 1
                    else:
                        churn["within30_cascade"] += 1
                if direction > 0:
                    churn["merges"] += 1
                    if prev is not None and prev[1] < 0 and f - prev[0] < 30:
                        churn["merge_undo30"] += 1
                last_change[p] = (f, direction)
            churn["changed_mass"].append(ch / float(m.sum()))
            if gap_every and f % gap_every == 0:
                gaps.append(level_gap(sim))
        elif sim.method.adaptive:
            # remember the changes before the window too (for the 30-frame rule at its start)
            pid = sim.particles.pid.to_numpy()[:n]
            lev = sim.particles.level.to_numpy()[:n]
            child_hi = pid0 + int(sim.adapt._ctr[C_CHILDREN])
            for p, lv in zip(pid.tolist(), lev.tolist(), strict=True):
                before = m_before.get(p)
                if (before is None and pid0 <= p < child_hi) or (before is not None and before != lv):
                    last_change[p] = (f, -1 if (before is None or lv < before) else 1)
        rows.append({"frame": f, "ke": ke, "pe": pe, "vmax": s.max_speed, "substeps": s.substeps, "n": n,
                     "wall_ms": wall, "events": s.splits + s.merges})
    late = [r for r in rows if r["frame"] > 150] or rows[len(rows) // 2:]
    out = {"scene": scene, "method": method, "n_star": n_star, "seed": seed, "frames": frames,
           "ke": st.mean(r["ke"] for r in late), "vmax": st.median(r["vmax"] for r in late),
           "substeps": st.mean(r["substeps"] for r in late), "particles": st.mean(r["n"] for r in rows),
           "particles_late": st.mean(r["n"] for r in late),
           "wall_ms": st.median(r["wall_ms"] for r in rows[1:]),
           "events": st.mean(r["events"] for r in rows if r["frame"] > 100) if frames > 100 else 0.0}
    if sim.method.adaptive:
        ch = churn["changes"] or 1
        out.update(changed_mass=float(np.mean(churn["changed_mass"])) if churn["changed_mass"] else 0.0,
                   within30_reversal=churn["within30_reversal"] / ch, within30_cascade=churn["within30_cascade"] / ch,
                   merge_undo30=churn["merge_undo30"] / max(churn["merges"], 1),
                   level_gap_max=max(g for g, _ in gaps) if gaps else None,
                   level_gap_wide=float(np.mean([w for _, w in gaps])) if gaps else None,
                   emitted_within1=entry["within1"] / entry["n"] if entry["n"] else None,
                   emitted_exact=entry["exact"] / entry["n"] if entry["n"] else None)
    if pairs:
        inj_ke = [p["ke_ad"] - p["ke_no"] for p in pairs]
        inj_e = [p["e_ad"] - p["e_no"] for p in pairs]
        loss_ke = [p["ke0"] - p["ke_no"] for p in pairs]
        loss_e = [p["e0"] - p["e_no"] for p in pairs]
        ev = [p["events"] for p in pairs]
        out.update(paired_frames=len(pairs), inj_ke=st.mean(inj_ke), inj_e=st.mean(inj_e),
                   loss_ke=st.mean(loss_ke), loss_e=st.mean(loss_e),
                   inj_per_event=st.mean(inj_e) / max(st.mean(ev), 1e-9),
                   inj_positive=float(np.mean(np.array(inj_e) > 0)),
                   raw_max=max(p.get("raw_max", 0.0) for p in pairs),
                   raw_p99=max(p.get("raw_p99", 0.0) for p in pairs),
                   eff_max=max(p.get("eff_max", 0.0) for p in pairs))
    out["series"] = [{k: r[k] for k in ("frame", "ke", "vmax", "substeps", "n", "events")} for r in rows]
    return out


# ---------------------------------------------------------------- table
def table(results: list[dict]) -> str:
    ref = {(r["scene"], r["n_star"], r["seed"]): r for r in results if r["method"] == "hires"}
    groups: dict = {}
    for r in results:
        groups.setdefault((r["scene"], r["n_star"], r["method"]), []).append(r)
    lines = ["| scene | n* | method | seeds | KE 151-200 (J) | KE / hires | max speed / hires | substeps / hires | "
             "particles | ms/frame | events/frame | changed mass/frame | re-change <30 (rev / casc) | "
             "merges undoing split <30 | max level gap (particles > 1 apart) | emitted at / within 1 of target |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for (scene, ns, method), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], ORDER.get(kv[0][2], 9))):
        hs = [ref.get((scene, ns, r["seed"])) for r in rs]
        def ratio(key, rs=rs, hs=hs):
            v = [r[key] / h[key] for r, h in zip(rs, hs, strict=True) if h and h[key]]
            return f"{np.mean(v):.2f}" if v else "-"
        ke_ratio = ratio("ke")
        if method != "hires" and hs and all(hs):
            # the criterion is the ratio of the seed means (one 50-frame window is chaotic)
            ke_ratio = f"{np.mean([r['ke'] for r in rs]) / np.mean([h['ke'] for h in hs]):.2f}"
        g = lambda k, fmt, rs=rs: (fmt.format(np.mean([r[k] for r in rs])) if all(r.get(k) is not None for r in rs)
                                   else "-")
        lines.append(f"| {scene} | {ns} | {method} | {len(rs)} | {g('ke', '{:.1f}')} | {ke_ratio} | {ratio('vmax')} | "
                     f"{ratio('substeps')} | {g('particles', '{:.0f}')} | {g('wall_ms', '{:.0f}')} | "
                     f"{g('events', '{:.1f}')} | "
                     f"{g('changed_mass', '{:.2%}') if method != 'hires' else '-'} | "
                     + (f"{g('within30_reversal', '{:.1%}')} / {g('within30_cascade', '{:.1%}')}" if method != "hires" else "-")
                     + f" | {g('merge_undo30', '{:.1%}') if method != 'hires' else '-'} | "
                     + (f"{max((r.get('level_gap_max') or 0) for r in rs)} ({g('level_gap_wide', '{:.2%}')})"
                        if method != "hires" else "-") + " | "
                     + (f"{g('emitted_exact', '{:.0%}')} / {g('emitted_within1', '{:.0%}')}" if method != "hires" else "-")
                     + " |")
    pr = [r for r in results if "paired_frames" in r]
    if pr:
        lines += ["", "Paired one-frame test (mean over the sampled frames; E = kinetic + potential):", "",
                  "| scene | n* | method | seed | frames | E added by adaptation (J) | E lost by the solver (J) | ratio | "
                  "KE added (J) | KE lost (J) | added > 0 | J per event | |Δρ/ρ0| raw max / p99 | |ΔC| read by solver max |",
                  "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in sorted(pr, key=lambda r: (r["scene"], r["n_star"], ORDER.get(r["method"], 9), r["seed"])):
            ratio = r["inj_e"] / r["loss_e"] if r["loss_e"] > 0 else float("nan")
            lines.append(f"| {r['scene']} | {r['n_star']} | {r['method']} | {r['seed']} | {r['paired_frames']} | "
                         f"{r['inj_e']:+.3f} | {r['loss_e']:.3f} | {ratio:+.1%} | {r['inj_ke']:+.3f} | {r['loss_ke']:.3f} | "
                         f"{r['inj_positive']:.0%} | {r['inj_per_event']:+.5f} | {r['raw_max']:.3f} / {r['raw_p99']:.3f} | "
                         f"{r['eff_max']:.2e} |")
    return "\n".join(lines)


ORDER = {"hires": 0, "fovfluid": 1, "vip": 2, "vip-tsp": 3, "lores": 4}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="single-dam,jet-impact,faucet")
    ap.add_argument("--methods", default="hires,fovfluid,vip")
    ap.add_argument("--n-star", type=int, default=2000)
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--paired", type=int, default=0, help="frames of the paired one-frame test (0 = off)")
    ap.add_argument("--paired-seeds", default="0", help="seeds that run the paired test")
    ap.add_argument("--gap-every", type=int, default=25, help="sample the neighbour level gap every K frames")
    ap.add_argument("--set", action="append", default=[], help="adaptivity setting key=value (e.g. blend_time=0)")
    ap.add_argument("--out", type=Path, default=None, help="JSON of every run (appended to if it exists)")
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args(argv)
    if a.threads:
        import os
        os.environ["VIPFLUID_THREADS"] = str(a.threads)
    adapt = {}
    for kv in a.set:
        k, _, v = kv.partition("=")
        adapt[k] = json.loads(v) if v not in ("true", "false") else v == "true"
    results = json.loads(a.out.read_text()) if a.out and a.out.exists() else []
    done = {(r["scene"], r["method"], r["n_star"], r["seed"]) for r in results}
    paired_seeds = {int(s) for s in a.paired_seeds.split(",") if s}
    for scene in a.scenes.split(","):
        for seed in [int(s) for s in a.seeds.split(",")]:
            for method in a.methods.split(","):
                if (scene, method, a.n_star, seed) in done:
                    continue
                t = time.perf_counter()
                r = run(scene, method, a.n_star, seed, a.frames, a.paired if seed in paired_seeds else 0,
                        adapt or None, a.gap_every)
                r["settings"] = adapt
                results.append(r)
                print(f"{scene} {method} n*={a.n_star} seed={seed}: KE {r['ke']:.1f} J, vmax {r['vmax']:.2f}, "
                      f"substeps {r['substeps']:.1f}, particles {r['particles']:.0f}, {time.perf_counter() - t:.0f} s",
                      flush=True)
                if a.out:
                    a.out.parent.mkdir(parents=True, exist_ok=True)
                    a.out.write_text(json.dumps(results))
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
