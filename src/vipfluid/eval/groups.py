"""An evaluation's finished (scene, n*, seed) groups as small files that travel: ``group.json``
beside each group's runs holds its per-seed Table 1 and Table 2 rows, the runs' machine time,
host and CPU, and the configuration it was made with. Another evaluation of the same
configuration can take such groups in (``vipfluid eval --merge DIR``) instead of running them, so
an evaluation too long for one machine, or one session, is spread over several and merged
(docs/decisions/eval-merge.md). DIR is an evaluation directory (``runs/SCENE@N/seedS/group.json``)
or one published into the repository (``groups/SCENE@N/seedS.json``, scripts/publish_eval.py).

A merged group has no runs here: it counts as finished (its jobs are not run), the tables take
its rows as they are, and its figures are taken from DIR when no seed of its scene and n* ran
here. A group that finishes here replaces a merged one.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from ..config import ConfigError
from .config import EvalConfig
from .layout import group_dir

GROUP_FILE = "group.json"
GROUP_VERSION = 1
LIST_KEYS = ("seeds", "seed", "seeds_at", "scenes", "n_stars", "methods")
FIGURES = ("series", "figure7", "figure8", "figure6")          # report.md's order within a scene and n*


def runs_identity(cfg: EvalConfig) -> dict:
    """What a run's result depends on: the configuration without the lists of scenes, n*, seeds
    and methods (more or other ones only add runs)."""
    d = cfg.identity()
    for key in LIST_KEYS:
        d.pop(key, None)
    return d


def group_file(out: Path, scene: str, n_star: int, seed: int) -> Path:
    return group_dir(out, scene, n_star, seed) / GROUP_FILE


def write_group(cfg: EvalConfig, out: Path, scene: str, n_star: int, seed: int, table1: dict, table2: dict,
                runs: dict, temporal: dict, flip_ppd: float, code: str | None, shift: dict | None = None) -> Path:
    """The group's file, from the runs finished here (``source`` local); ``shift``: the shift check
    (report.shift_check), None where HiRes's frames were gone."""
    from ..io.output import write_json_atomic
    p = group_file(out, scene, n_star, seed)
    write_json_atomic(p, {"group_version": GROUP_VERSION, "scene": scene, "n_star": n_star, "seed": seed,
                          "source": "local", "code": code, "identity": runs_identity(cfg),
                          "table1": table1, "table2": table2, "runs": runs, "temporal": temporal,
                          "flip_ppd": flip_ppd, "shift": shift})
    return p


def merged(out: Path, scene: str, n_star: int, seed: int) -> dict | None:
    """The group's file if it was merged from another evaluation (not run here), else None."""
    p = group_file(out, scene, n_star, seed)
    if not p.exists():
        return None
    try:
        g = json.loads(p.read_text())
    except ValueError:
        return None
    return g if g.get("merged_from") else None


def find_groups(src: Path, required: bool = True) -> list[tuple[Path, dict]]:
    """Every group file under an evaluation directory or a published one (none: an error where
    ``required``)."""
    src = Path(src)
    if not src.is_dir():
        raise ConfigError(f"--merge: {src} is not a directory")
    paths = sorted(src.glob(f"runs/*@*/seed*/{GROUP_FILE}")) + sorted(src.glob("groups/*@*/seed*.json"))
    out = []
    for p in paths:
        try:
            g = json.loads(p.read_text())
        except ValueError as e:
            raise ConfigError(f"--merge: {p} is not valid JSON ({e.msg}, line {e.lineno})") from None
        for key in ("group_version", "scene", "n_star", "seed", "identity", "table1", "table2"):
            if key not in g:
                raise ConfigError(f"--merge: {p} is not a group file: field '{key}' is missing")
        if g["group_version"] != GROUP_VERSION:
            raise ConfigError(f"--merge: {p}: group_version {g['group_version']}, expected {GROUP_VERSION}")
        out.append((p, g))
    if not out and required:
        raise ConfigError(f"--merge: {src} holds no group files (runs/SCENE@N/seedS/{GROUP_FILE} or "
                          "groups/SCENE@N/seedS.json; vipfluid eval writes them with its tables)")
    return out


def _differs(a: dict, b: dict, prefix: str = "") -> str | None:
    """The first field (dotted) whose value differs between two identities."""
    for k in sorted(set(a) | set(b)):
        if k not in a or k not in b:
            return prefix + k
        if isinstance(a[k], dict) and isinstance(b[k], dict):
            d = _differs(a[k], b[k], prefix + k + ".")
            if d:
                return d
        elif a[k] != b[k]:
            return prefix + k
    return None


def merge(cfg: EvalConfig, out: Path, sources, finished_here) -> list[str]:
    """Take the groups of ``sources`` that this evaluation has and that have not finished here
    (``finished_here(scene, n, seed)``) into ``out``; each must have been made with this
    configuration. Copies the figures of their scene and n* too. Returns the merged groups."""
    from ..io.output import write_json_atomic
    want = runs_identity(cfg)
    wanted = {(s, n, seed) for s in cfg.scenes for n in cfg.n_stars for seed in cfg.seeds_for(n)}
    took, seen = [], set()
    for src in sources:
        src = Path(src)
        for p, g in find_groups(src):
            key = (g["scene"], int(g["n_star"]), int(g["seed"]))
            if key not in wanted:
                continue
            field = _differs(g["identity"], want)
            if field:
                raise ConfigError(f"--merge: {p} was made with another configuration: '{field}' differs "
                                  f"({_value(g['identity'], field)!r} there, {_value(want, field)!r} here)")
            if finished_here(*key):
                continue
            missing = [m for m in cfg.methods if m not in g["table1"] or m not in g["table2"]]
            if missing:
                raise ConfigError(f"--merge: {p} has no rows for method(s) {', '.join(missing)}")
            have = merged(out, *key)
            if have and have.get("merged_from") != str(p.resolve()) and have["table1"] != g["table1"]:
                raise ConfigError(f"--merge: {key[0]}@{key[1]} seed {key[2]} is in {have['merged_from']} and, "
                                  f"with other values, in {p}; merge one of them")
            if key in seen:
                continue                            # the same values in an earlier source: taken once
            seen.add(key)
            g = {**g, "merged_from": str(p.resolve())}
            write_json_atomic(group_file(out, *key), g)
            _copy_figures(src, out, f"{key[0]}@{key[1]}")
            took.append(f"{key[0]}@{key[1]} seed {key[2]}")
    return took


def _value(d: dict, dotted: str):
    for k in dotted.split("."):
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _copy_figures(src: Path, out: Path, tag: str) -> None:
    """The figures of ``tag`` from ``src`` that ``out`` lacks. A figure is its name without the
    suffix: a published one is a JPEG of the PNG an evaluation directory holds, and the first
    source's figure (the first seed merged) must not be joined by another seed's under the other
    suffix."""
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    have = {f.stem for f in figs.glob(f"{tag}-*") if f.suffix in (".png", ".jpg")}
    for f in sorted((src / "figures").glob(f"{tag}-*")):
        if f.suffix in (".png", ".jpg") and f.stem not in have:
            shutil.copyfile(f, figs / f.name)
            have.add(f.stem)


def merged_figures(out: Path, tag: str) -> list[Path]:
    """The figures of a scene and n* that came with merged groups, in report.md's order."""
    have = {f.stem.removeprefix(f"{tag}-"): f for f in (out / "figures").glob(f"{tag}-*") if f.suffix in (".png", ".jpg")}
    return [have[k] for k in FIGURES if k in have]


def backfill_shift(rerun: Path, published: Path, rel_tol: float = 0.0) -> list[str]:
    """Give the groups of ``published`` made before the shift check (no ``shift``) the check of a
    rerun of the same group (docs/decisions/eval-shift-floor.md): ``rerun`` is an evaluation of the
    same configuration and seed that ran HiRes and at least one other method (``vipfluid eval
    --methods hires,lores``). HiRes's frames are gone from the published group, so the rerun's
    are used where they are provably the same: every other method the rerun has must give the
    published Table 1 row to the last digit (its comparison starts from HiRes's checkpoint and is
    scored against HiRes's reference, so one differing bit in either shows). The rerun's check is
    written into the published group file with ``shift_source`` (its code, host, and the methods it
    was checked against). ``rel_tol`` > 0 accepts a rerun whose rows differ by at most that share of
    each value (a rerun on another CPU need not give the same bits: vector width, thread timing);
    the largest relative difference is then recorded with the check (``max_rel_diff``). Returns one
    line per group filled; raises ConfigError (one line) where a group does not match, and fills
    nothing then."""
    from ..io.output import write_json_atomic
    pub = {(g["scene"], int(g["n_star"]), int(g["seed"])): (p, g) for p, g in find_groups(published)}
    todo = []
    for p, g in find_groups(rerun):
        key = (g["scene"], int(g["n_star"]), int(g["seed"]))
        tag = f"{key[0]}@{key[1]} seed {key[2]}"
        if key not in pub:
            raise ConfigError(f"--rerun: {tag} is not a group of {published}")
        q, h = pub[key]
        if h.get("shift"):
            continue                                # has its own check
        field = _differs(g["identity"], h["identity"])
        if field:
            raise ConfigError(f"--rerun: {p} was made with another configuration than {q}: '{field}' differs")
        if not g.get("shift"):
            raise ConfigError(f"--rerun: {p} has no shift check (HiRes's frames.npy gone?)")
        against = sorted(m for m in g["table1"] if m != "hires" and m in h["table1"])
        if not against:
            raise ConfigError(f"--rerun: {p} has no method but HiRes that {q} has: rerun one with HiRes "
                              "(--methods hires,lores)")
        worst = 0.0
        for m in against:
            a, b = g["table1"][m], h["table1"][m]
            bad = []
            for k in sorted(set(a) | set(b)):
                x, y = a.get(k), b.get(k)
                if x == y:
                    continue
                if isinstance(x, float) and isinstance(y, float) and rel_tol > 0:
                    rel = abs(x - y) / max(abs(y), 1e-12)
                    worst = max(worst, rel)
                    if rel <= rel_tol:
                        continue
                bad.append(k)
            if bad:
                raise ConfigError(f"--rerun: {tag}: {m}'s Table 1 row differs from the published one in "
                                  f"'{bad[0]}' ({a.get(bad[0])!r} against {b.get(bad[0])!r}"
                                  + (f", beyond --rel-tol {rel_tol:g}" if rel_tol > 0 else "")
                                  + "): the rerun is not the published run")
        hires = (g.get("runs") or {}).get("hires") or {}
        todo.append((q, {**h, "shift": g["shift"],
                         "shift_source": {"code": g.get("code"), "host": hires.get("host"), "cpu": hires.get("cpu"),
                                          "checked_against": against, "rel_tol": rel_tol,
                                          "max_rel_diff": worst}}, tag, against, worst))
    for q, h, *_ in todo:
        write_json_atomic(q, h)
    return [f"{tag}: shift check from the rerun (its {', '.join(a)} row "
            + (f"within {w:.2g} of the published one, relative)" if w else "equals the published one)")
            for _, _, tag, a, w in todo]
