"""`vipfluid study ptpe | fit | synth-ptpe | compare | analyze` (§4.2, §5.3; docs/study.md).

Imports stay light (no Taichi, scipy or matplotlib until a subcommand runs), and every argument,
source and responses file is checked before anything is shown or written.
"""
from __future__ import annotations

import argparse
import re
import sys

from ..config import ConfigError

_ID = re.compile(r"^[A-Za-z0-9_.\-]+$")


def _floats(name):
    def f(s):
        try:
            v = [float(x) for x in s.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected comma-separated numbers, got {s!r}") from None
        if not v or any(x != x or x < 0 for x in v):
            raise argparse.ArgumentTypeError(f"{name}: expected non-negative numbers, got {s!r}")
        return v
    return f


def _pairs(s):
    try:
        out = [tuple(float(x) for x in p.split(":")) for p in s.split(",")]
    except ValueError:
        out = []
    if not out or any(len(p) != 2 for p in out):
        raise argparse.ArgumentTypeError(f"--conditions: expected MU:DELTA[,MU:DELTA...], got {s!r}")
    return out


def _number(name, lo=0.0, strict=False, cast=float):
    def f(s):
        try:
            v = cast(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number, got {s!r}") from None
        if not (v > lo if strict else v >= lo):
            raise argparse.ArgumentTypeError(f"{name}: expected a number {'>' if strict else '>='} {lo:g}, got {s!r}")
        return v
    return f


def _participant(s):
    if not _ID.match(s):
        raise argparse.ArgumentTypeError(f"--participant: expected letters, digits, '_', '-' or '.', got {s!r}")
    return s


def _presenter_args(p) -> None:
    p.add_argument("--participant", required=True, type=_participant, help="participant id, e.g. P01")
    p.add_argument("--session", default="1", type=_participant, help="session id (default 1)")
    p.add_argument("--responses", required=True, help="responses CSV (created, or appended to)")
    p.add_argument("--responder", default="keyboard",
                   help="keyboard (a window) | scripted:N[,N...] | observer[:A,B] (simulated PTPE participant); "
                        "anything but keyboard runs headless on a virtual clock")
    p.add_argument("--dry-run", action="store_true", help="headless, no waiting (answers: --responder, default scripted:4)")
    p.add_argument("--fullscreen", action="store_true")
    p.add_argument("--size", default=None, help="window size WxH (default: the first frame's)")
    p.add_argument("--quiet", action="store_true", help="no per-trial line")


def add_parser(sub) -> None:
    st = sub.add_parser("study", help="user studies: the PTPE pilot (§4.2) and the method comparison (§5.3)")
    ss = st.add_subparsers(dest="study_cmd", required=True, parser_class=type(st),
                           metavar="{ptpe,fit,synth-ptpe,compare,analyze}")

    p = ss.add_parser("ptpe", help="pilot PTPE study: rate SingleDam paced at (mean fps, fps std) conditions")
    p.add_argument("--source", required=True,
                   help="frames:DIR (PNG frames, or a run directory with frames/) | pattern | live[:N] (simulate N frames first)")
    p.add_argument("--mu", type=_floats("--mu"), default=[10, 20, 30, 40, 50], help="mean fps values (default 10..50 step 10)")
    p.add_argument("--delta", type=_floats("--delta"), default=[0, 5, 10, 15, 20], help="fps std values (default 0..20 step 5)")
    p.add_argument("--conditions", type=_pairs, default=None, help="explicit MU:DELTA list instead of the --mu x --delta grid")
    p.add_argument("--duration", type=_number("--duration", 0, True), default=10.0, help="seconds per condition (default 10)")
    p.add_argument("--rest", type=_number("--rest"), default=0.0, help="black screen between trials (s)")
    p.add_argument("--seed", type=_number("--seed", cast=int), default=0, help="seeds the order and the pacing")
    p.add_argument("--advance", choices=["step", "realtime"], default="step",
                   help="step: each shown frame is the clip's next (the physical process slows with the fps); "
                        "realtime: the clip frame due at the elapsed time")
    p.add_argument("--clip-fps", type=_number("--clip-fps", 0, True), default=None,
                   help="--advance realtime: the rate the clip's frames were made at (default 60; live: the scene's)")
    p.add_argument("--min-fps", type=_number("--min-fps", 0, True), default=1.0, help="lowest per-frame rate (default 1)")
    p.add_argument("--method", default="hires", help="live: simulation method (default hires, §4.2)")
    p.add_argument("--n-star", type=_number("--n-star", 8, cast=int), default=None, help="live: baseline count")
    p.add_argument("--arch", default="cpu", help="live: Taichi backend")
    _presenter_args(p)

    f = ss.add_parser("fit", help="fit a, b of Eq. 11 to PTPE responses; Figure 6 and a [temporal] TOML")
    f.add_argument("responses", help="PTPE responses CSV")
    f.add_argument("--out", required=True, help="directory for fit.json, ptpe.toml, figure6-ptpe-heatmap.png")
    f.add_argument("--level", type=_number("--level", 1, True), default=4.0, help="the contour to fit (default 4.0)")
    f.add_argument("--title", default="PTPE heatmap", help="the heatmap's title")
    f.add_argument("--bootstrap", type=_number("--bootstrap", cast=int), default=200,
                   help="participant resamples for the 95%% intervals of a and b (0: none)")

    y = ss.add_parser("synth-ptpe", help="write PTPE responses of simulated participants with known a, b")
    y.add_argument("--out", required=True, help="responses CSV to create (refused if it exists)")
    y.add_argument("--participants", type=_number("--participants", 1, cast=int), default=16)
    y.add_argument("--a", type=_number("--a", 0, True), default=None, help="default: the paper's 23.68")
    y.add_argument("--b", type=float, default=None, help="default: the paper's 0.02")
    y.add_argument("--seed", type=_number("--seed", cast=int), default=0)

    c = ss.add_parser("compare", help="run a Likert or 2AFC session (§5.3) from a session TOML")
    c.add_argument("session_file", help="session TOML (docs/study.md)")
    _presenter_args(c)

    a = ss.add_parser("analyze", help="t-tests, binomial tests and Figures 9/10 of compare responses")
    a.add_argument("responses", help="compare responses CSV")
    a.add_argument("--out", required=True, help="directory for summary.md, analysis.json and the figures")
    a.add_argument("--order", default=None, help="method order for tables and plots, e.g. LoRes,FovFluid,Ours,Ours-TSp,HiRes")


def run(args) -> int:
    return {"ptpe": _ptpe, "fit": _fit, "synth-ptpe": _synth, "compare": _compare, "analyze": _analyze}[args.study_cmd](args)


def _size(s):
    if s is None:
        return None
    m = re.fullmatch(r"(\d+)x(\d+)", s)
    if not m or min(int(m[1]), int(m[2])) < 16:
        raise ConfigError(f"--size: expected WxH with both >= 16, e.g. 1280x720, got {s!r}")
    return int(m[1]), int(m[2])


def _presenter(args, what: str):
    """The presenter for --responder / --dry-run (a window opens on its first frame)."""
    from .present import ScriptedPresenter, WindowPresenter, scripted_responder
    spec = args.responder
    size = _size(args.size)
    if spec == "keyboard" and not args.dry_run:
        return WindowPresenter(f"vipfluid study {what}: {args.participant}", size, args.fullscreen)
    if spec == "keyboard":
        spec = "scripted:4"
    kind, _, rest = spec.partition(":")
    if kind == "scripted":
        return ScriptedPresenter(scripted_responder(rest, 7 if what == "ptpe" else None))
    if kind == "observer" and what == "ptpe":
        from .fit import observer_responder
        try:
            ab = [float(x) for x in rest.split(",")] if rest else []
        except ValueError:
            ab = [0.0]
        if rest and (len(ab) != 2 or not ab[0] > 0):
            raise ConfigError(f"--responder: expected observer[:A,B] with A > 0, got {spec!r}")
        return ScriptedPresenter(observer_responder(args.participant, args.seed, *ab))
    raise ConfigError(f"--responder: expected keyboard, scripted:N[,N...]{' or observer[:A,B]' if what == 'ptpe' else ''}, "
                      f"got {spec!r}")


def _say(args):
    return (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr))


def _ptpe(args) -> int:
    from .present import ResponseLog, frame_folder, live_frames, pattern_frames
    from .ptpe_study import PTPE_COLUMNS, PTPEStudy, check_condition, grid

    conditions = args.conditions or grid(args.mu, args.delta)
    if len(set(conditions)) != len(conditions):
        raise ConfigError("--conditions: a (mu, delta) pair is listed twice")
    for mu, delta in conditions:                 # every condition is checked before anything starts
        check_condition(mu, delta, args.duration, args.min_fps)
    presenter = _presenter(args, "ptpe")
    ResponseLog.check(args.responses, PTPE_COLUMNS)
    kind, _, rest = args.source.partition(":")
    if kind == "frames" and rest:
        source = frame_folder(rest)
    elif kind == "pattern" and not rest:
        source = pattern_frames()
    elif kind == "live":
        if rest and not rest.isdigit():
            raise ConfigError(f"--source: expected live[:N] with N frames, got {args.source!r}")
        source = live_frames(int(rest or 300), "single-dam", args.method, args.n_star, _size(args.size) or (640, 360),
                             arch=args.arch)
    else:
        raise ConfigError(f"--source: expected frames:DIR, pattern or live[:N], got {args.source!r}")
    if args.clip_fps:
        source.fps = args.clip_fps
    log = ResponseLog(args.responses, PTPE_COLUMNS)
    study = PTPEStudy(conditions, args.duration, args.seed, args.rest, args.advance, args.min_fps)
    try:
        n = study.run(presenter, source, log, args.participant, args.session, _say(args))
    finally:
        presenter.close()
    print(f"{n} trial(s) recorded in {args.responses}")
    return 0


def _out_dir(path) -> None:
    from pathlib import Path
    if Path(path).exists() and not Path(path).is_dir():
        raise ConfigError(f"--out: {str(path)!r} exists and is not a directory")


def _fit(args) -> int:
    from .fit import write_fit
    _out_dir(args.out)
    r = write_fit(args.out, args.responses, args.level, args.bootstrap, args.title)
    ci = r.get("bootstrap")
    tail = (f" (95 % intervals over {ci['resamples']} participant resamples: a {ci['a_95'][0]:.2f}..{ci['a_95'][1]:.2f}, "
            f"b {ci['b_95'][0]:.4f}..{ci['b_95'][1]:.4f})") if ci else ""
    print(f"PTPE@{args.level:.1f}: a = {r['a']:.3f}, b = {r['b']:.4f}{tail}; {r['participants']} participants, "
          f"{r['ratings']} ratings -> {args.out}/ptpe.toml")
    if r["b"] <= 0:
        print("vipfluid: warning: b <= 0 (the ratings do not fall with the fps spread); "
              "the [temporal] table expects ptpe_b > 0", file=sys.stderr)
    return 0


def _synth(args) -> int:
    from pathlib import Path

    from ..temporal.ptpe import PAPER_A, PAPER_B
    from .fit import synthetic_rows
    from .present import ResponseLog
    from .ptpe_study import PTPE_COLUMNS
    if Path(args.out).exists():
        raise ConfigError(f"--out: {args.out!r} exists; synthetic responses go to a new file only")
    a = PAPER_A if args.a is None else args.a
    b = PAPER_B if args.b is None else args.b
    rows = synthetic_rows(args.participants, a, b, args.seed)
    log = ResponseLog(args.out, PTPE_COLUMNS)
    for r in rows:
        log.append(r)
    print(f"{len(rows)} synthetic ratings of {args.participants} participants (a = {a:g}, b = {b:g}) -> {args.out}")
    return 0


def _compare(args) -> int:
    from .compare import COMPARE_COLUMNS, check_sources, load_session, run_session
    from .present import ResponseLog
    s = load_session(args.session_file)
    check_sources(s)
    presenter = _presenter(args, "compare")
    log = ResponseLog(args.responses, COMPARE_COLUMNS)
    try:
        n = run_session(s, presenter, log, args.participant, args.session, _say(args))
    finally:
        presenter.close()
    print(f"{n} trial(s) recorded in {args.responses}")
    return 0


def _analyze(args) -> int:
    from .compare import write_analysis
    _out_dir(args.out)
    order = [m.strip() for m in args.order.split(",")] if args.order else None
    res = write_analysis(args.responses, args.out, order)
    sig = sum(t["p"] < 0.05 for c in res["likert"] for t in c["tests"]) + sum(r["p"] < 0.05 for r in res["afc"])
    print(f"{res['participants']} participants; {sig} significant difference(s) at p < 0.05 -> {args.out}/summary.md")
    return 0
