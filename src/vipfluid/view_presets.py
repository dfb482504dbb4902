"""View resolution presets of the command line: ``--resolution WxH`` (mono, any size) and ``--hmd``
(stereo, 1440x1600 per eye, the IPD of :class:`RenderSettings`), resolved into the
``width``/``height``/``stereo`` arguments with a one-line error for bad or conflicting input.
Outside :mod:`vipfluid.render` because the argument parser uses it: it must not import Taichi."""
from __future__ import annotations

import argparse
import re

HMD_EYE = (1440, 1600)          # per-eye pixels of a current headset (about 1440x1600 and up)
DEFAULT = (640, 360)
MIN_PX, MAX_PX = 16, 8192


def parse_resolution(s: str) -> tuple[int, int]:
    """'1280x720' -> (1280, 720); ArgumentTypeError (one line) otherwise."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(s))
    if not m:
        raise argparse.ArgumentTypeError(f"--resolution: expected WIDTHxHEIGHT such as 1280x720, got {s!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if not (MIN_PX <= w <= MAX_PX and MIN_PX <= h <= MAX_PX):
        raise argparse.ArgumentTypeError(f"--resolution: width and height must be in [{MIN_PX}, {MAX_PX}], got {w}x{h}")
    return w, h


def add_view_args(p) -> None:
    p.add_argument("--resolution", type=parse_resolution, default=None, metavar="WxH",
                   help="pixels per eye, e.g. 1280x720 (default 640x360); or --width/--height")
    p.add_argument("--hmd", action="store_true",
                   help=f"headset view: stereo, {HMD_EYE[0]}x{HMD_EYE[1]} per eye (IPD 64 mm)")


def resolve_view(args) -> None:
    """Fill args.width, args.height (and args.stereo for --hmd) from --resolution / --hmd /
    --width / --height; ValueError (one line) when they conflict."""
    res = getattr(args, "resolution", None)
    hmd = getattr(args, "hmd", False)
    w, h = getattr(args, "width", None), getattr(args, "height", None)
    if hmd and (res is not None or w is not None or h is not None):
        raise ValueError("--hmd: sets 1440x1600 per eye; drop --resolution/--width/--height")
    if res is not None and (w is not None or h is not None):
        raise ValueError("--resolution: give either --resolution WxH or --width/--height, not both")
    if hmd:
        args.width, args.height = HMD_EYE
        args.stereo = True
    elif res is not None:
        args.width, args.height = res
    else:
        args.width = DEFAULT[0] if w is None else w
        args.height = DEFAULT[1] if h is None else h


# ---- render settings from the command line: --set render.KEY=VALUE
# What `vipfluid run --render` / `vipfluid render` draw unless told otherwise: the anisotropic
# splats and (in the shaded view of `run`) the diffuse particles. The library's RenderSettings
# default stays isotropic (and the saliency G-buffer of the adaptive methods uses it).
CLI_RENDER_DEFAULTS = {"anisotropic": True}
DIFFUSE_KEY = "diffuse"          # --set render.diffuse=false: no spray / foam / bubbles


def split_render_overrides(pairs) -> tuple[dict, dict]:
    """(solver overrides, render overrides) from --set KEY=VALUE pairs: keys ``render.X`` go to
    the renderer; each must be a RenderSettings field (or ``diffuse``), else a one-line ValueError."""
    from .render.settings import RenderSettings
    solver, render = {}, {}
    for k, v in pairs:
        if k.startswith("render."):
            name = k[len("render."):]
            if name != DIFFUSE_KEY and (name not in RenderSettings.model_fields or name in ("mode", "stereo")):
                fields = ", ".join(f for f in RenderSettings.model_fields if f not in ("mode", "stereo"))
                raise ValueError(f"--set {k}: unknown render setting; expected render.diffuse or one of {fields}")
            render[name] = v
        else:
            solver[k] = v
    settings = {**CLI_RENDER_DEFAULTS, **{k: v for k, v in render.items() if k != DIFFUSE_KEY}}
    try:
        RenderSettings(**settings)
    except Exception as err:          # pydantic ValidationError: first error on one line
        errs = getattr(err, "errors", lambda: [])()
        msg = f"{'.'.join(map(str, errs[0]['loc']))}: {errs[0]['msg']}" if errs else str(err).splitlines()[0]
        raise ValueError(f"--set render.{msg}") from None
    diffuse = render.get(DIFFUSE_KEY, True)
    if not isinstance(diffuse, bool):
        raise ValueError(f"--set render.diffuse: expected true or false, got {diffuse!r}")
    return solver, {"settings": settings, "diffuse": diffuse}
