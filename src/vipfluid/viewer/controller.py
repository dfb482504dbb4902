"""The viewer's input handling as a pure-Python state machine (no Taichi, no window).

:class:`Controller` turns key presses and mouse moves into viewer state: the method and view
shown, pause / single-step, reset, recording, screenshots, the gaze point and the help overlay.
The window loop (:mod:`vipfluid.viewer.app`) feeds it events and reads back what to do; tests
drive it directly.

Keys (``ti.GUI`` key names: letters lowercase, ``" "`` for space, ``"Escape"``)::

    m / M      next / previous method          v / V      next / previous view
    1 .. 5     view shaded, level, saliency, depth, normal
    p, space   pause / resume                  n, .       single step (pauses)
    r          reset the simulation            c          start / stop recording
    s          screenshot                      g          lock / unlock the gaze point
    h          hide / show the readout         q, Esc     quit

Scripts (``--script``, for headless runs and tests) are tokens separated by spaces or ``;``:
``N`` (an integer: let N frames pass), ``key:K`` (press K: a character or ``space``,
``escape``, ``shift+m`` ...), ``move:U,V`` (mouse at normalised image coordinates of the
left / mono eye, origin top-left), ``shot:PATH`` (save the window to PATH) and ``quit``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..config import ConfigError

VIEWS = ("shaded", "level", "saliency", "depth", "normal")
DEFAULT_N_STAR = 1000      # the viewer's default n*: interactive on two CPU cores (docs/viewer.md)
SALIENCY_VIEW = "saliency"

# (key, shift) -> action; shift=None matches either
KEYMAP: dict[tuple[str, bool | None], str] = {
    ("m", False): "next_method",
    ("m", True): "prev_method",
    ("v", False): "next_view",
    ("v", True): "prev_view",
    ("p", None): "toggle_pause",
    (" ", None): "toggle_pause",
    ("n", None): "step",
    (".", None): "step",
    ("r", None): "reset",
    ("c", None): "toggle_record",
    ("s", None): "screenshot",
    ("g", None): "toggle_gaze_lock",
    ("h", None): "toggle_help",
    ("q", None): "quit",
    ("Escape", None): "quit",
    ("WMClose", None): "quit",      # the window's close button (ti.GUI.EXIT)
}
for _k, _name in enumerate(VIEWS, start=1):
    KEYMAP[(str(_k), None)] = f"view:{_name}"

HELP = ("m/M method  v/V view (1-5)  p/space pause  n step  r reset  c record  "
        "s screenshot  g gaze lock  h readout  q quit")

_KEY_NAMES = {"space": " ", "esc": "Escape", "escape": "Escape", "period": ".", "dot": ".",
              "close": "WMClose"}
_SHIFT_NAMES = {"Shift", "Shift_L", "Shift_R"}


def action_for(key: str, shift: bool = False) -> str | None:
    """The action bound to ``key`` (a ``ti.GUI`` key name), or None. An uppercase letter counts
    as shift + its lowercase letter."""
    if len(key) == 1 and key.isalpha() and key.isupper():
        key, shift = key.lower(), True
    a = KEYMAP.get((key, bool(shift)))
    return a if a is not None else KEYMAP.get((key, None))


def window_to_eye_uv(x: float, y: float, eyes: int = 1) -> tuple[float, float]:
    """Window coordinates (``ti.GUI``'s: x right, y up, [0, 1] over the whole window) to the
    normalised image coordinates (u right, v down) of the eye under the mouse: in stereo the
    left half of the window is the left eye's image, the right half the right eye's."""
    u = float(x) * eyes
    if eyes == 2 and u >= 1.0:
        u -= 1.0
    return u, 1.0 - float(y)


@dataclass
class Controller:
    """Viewer state. ``methods``: the cycle of method names; ``saliency_methods``: those that
    compute a saliency (the ``saliency`` view is offered only for them).

    The window loop calls :meth:`press` / :meth:`move` for input, then, once per displayed
    frame, :meth:`take_step` (advance the simulation?), and reads / clears the one-shot flags
    ``rebuild`` (method changed or reset: build a new simulation), ``screenshot`` and
    ``record_changed``.
    """

    methods: list[str]
    method: str
    view: str = "shaded"
    saliency_methods: frozenset[str] = frozenset()
    paused: bool = False
    pending_steps: int = 0
    rebuild: bool = False
    recording: bool = False
    record_changed: bool = False
    screenshot: bool = False
    gaze_locked: bool = False
    show_help: bool = True
    quit: bool = False
    gaze_uv: tuple[float, float] = (0.5, 0.5)
    message: str = ""
    log: list[str] = field(default_factory=list)

    def __post_init__(self):
        self.methods = list(self.methods)
        self.saliency_methods = frozenset(self.saliency_methods)
        if not self.methods:
            raise ConfigError("methods: expected at least one method")
        if self.method not in self.methods:
            raise ConfigError(f"method: unknown method {self.method!r}; expected one of {', '.join(self.methods)}")
        if self.view not in VIEWS:
            raise ConfigError(f"view: expected one of {', '.join(VIEWS)}, got {self.view!r}")
        if self.view not in self.views():
            raise ConfigError(f"view: {self.view!r} needs a method that computes saliency "
                              f"({', '.join(sorted(self.saliency_methods)) or 'none'}), got {self.method!r}")

    # ------------------------------------------------------------------ queries
    def views(self, method: str | None = None) -> tuple[str, ...]:
        """The views offered for ``method`` (default: the current one)."""
        m = self.method if method is None else method
        return tuple(v for v in VIEWS if v != SALIENCY_VIEW or m in self.saliency_methods)

    # ------------------------------------------------------------------ input
    def press(self, key: str, shift: bool = False) -> str | None:
        """Handle one key press; returns the action taken (None for an unbound key)."""
        a = action_for(key, shift)
        if a is not None:
            self.apply(a)
        return a

    def move(self, u: float, v: float) -> bool:
        """The mouse is at normalised image coordinates (u, v) (origin top-left); moves the gaze
        unless it is locked. Returns whether the gaze moved."""
        if not (math.isfinite(u) and math.isfinite(v)):
            return False
        if self.gaze_locked:
            return False
        new = (min(max(float(u), 0.0), 1.0), min(max(float(v), 0.0), 1.0))
        moved = new != self.gaze_uv
        self.gaze_uv = new
        return moved

    def apply(self, action: str) -> None:
        """Apply one action (see :data:`KEYMAP` for the names)."""
        if action in ("next_method", "prev_method"):
            k = self.methods.index(self.method) + (1 if action == "next_method" else -1)
            self.set_method(self.methods[k % len(self.methods)])
        elif action in ("next_view", "prev_view"):
            vs = self.views()
            k = vs.index(self.view) + (1 if action == "next_view" else -1)
            self.say(f"view {self._set_view(vs[k % len(vs)])}")
        elif action.startswith("view:"):
            name = action.split(":", 1)[1]
            if name not in VIEWS:
                raise ValueError(f"unknown view {name!r}")
            if name not in self.views():
                self.say(f"view {name} needs {' or '.join(sorted(self.saliency_methods))}; "
                          f"method is {self.method}")
            else:
                self.say(f"view {self._set_view(name)}")
        elif action == "toggle_pause":
            self.paused = not self.paused
            self.pending_steps = 0
            self.say("paused" if self.paused else "running")
        elif action == "step":
            self.paused = True
            self.pending_steps += 1
            self.say("step")
        elif action == "reset":
            self.rebuild = True
            self.say(f"reset {self.method}")
        elif action == "toggle_record":
            self.recording = not self.recording
            self.record_changed = True
        elif action == "screenshot":
            self.screenshot = True
        elif action == "toggle_gaze_lock":
            self.gaze_locked = not self.gaze_locked
            self.say("gaze locked" if self.gaze_locked else "gaze follows the mouse")
        elif action == "toggle_help":
            self.show_help = not self.show_help
        elif action == "quit":
            self.quit = True
        else:
            raise ValueError(f"unknown action {action!r}")

    def set_method(self, name: str) -> None:
        if name not in self.methods:
            raise ConfigError(f"method: unknown method {name!r}; expected one of {', '.join(self.methods)}")
        if name != self.method:
            self.method = name
            self.rebuild = True
        msg = f"method {name}"
        if self.view not in self.views():
            self.view = "level"
            msg += " (no saliency: view level)"
        self.say(msg)

    def _set_view(self, name: str) -> str:
        self.view = name
        return name

    def say(self, msg: str) -> None:
        """Set the readout's message line."""
        self.message = msg
        self.log.append(msg)

    # ------------------------------------------------------------------ per frame
    def take_step(self) -> bool:
        """Whether the simulation advances this frame (running, or a pending single step)."""
        if not self.paused:
            return True
        if self.pending_steps > 0:
            self.pending_steps -= 1
            return True
        return False

    def take(self, flag: str) -> bool:
        """Read and clear a one-shot flag: ``rebuild``, ``screenshot`` or ``record_changed``."""
        if flag not in ("rebuild", "screenshot", "record_changed"):
            raise ValueError(f"unknown flag {flag!r}")
        v = getattr(self, flag)
        setattr(self, flag, False)
        return v


# ----------------------------------------------------------------------------------------------
# scripted input
@dataclass(frozen=True)
class ScriptEvent:
    """One scripted input: ``kind`` is ``frames`` (value: int), ``key`` (value: (key, shift)),
    ``move`` (value: (u, v)), ``shot`` (value: path) or ``quit``."""

    kind: str
    value: object = None


def parse_key(name: str) -> tuple[str, bool]:
    """``"v"``, ``"V"``, ``"shift+m"``, ``"space"``, ``"escape"`` -> (ti.GUI key name, shift)."""
    s = name.strip()
    shift = False
    if s.lower().startswith("shift+") and len(s) > 6:
        shift, s = True, s[6:]
    key = _KEY_NAMES.get(s.lower(), s)
    if len(key) == 1 and key.isalpha() and key.isupper():
        key, shift = key.lower(), True
    if not key or (len(key) > 1 and key not in ("Escape", "WMClose")):
        raise ConfigError(f"--script: unknown key {name!r} (a character, space, escape or shift+K)")
    return key, shift


def parse_script(text: str | None) -> list[ScriptEvent]:
    """Parse a ``--script`` string (see the module docstring); a bad token raises ConfigError."""
    out: list[ScriptEvent] = []
    for tok in (text or "").replace(";", " ").split():
        kind, sep, arg = tok.partition(":")
        k = kind.lower()
        if tok.isdigit():
            n = int(tok)
            if n < 1 or n > 1_000_000:
                raise ConfigError(f"--script: frame count {tok!r}: expected 1 .. 1000000")
            out.append(ScriptEvent("frames", n))
        elif k == "key" and arg:
            out.append(ScriptEvent("key", parse_key(arg)))
        elif k == "move" and arg:
            try:
                u, v = (float(c) for c in arg.split(","))
            except ValueError:
                raise ConfigError(f"--script: {tok!r}: expected move:U,V with two numbers") from None
            if not (math.isfinite(u) and math.isfinite(v)):
                raise ConfigError(f"--script: {tok!r}: expected finite numbers")
            out.append(ScriptEvent("move", (u, v)))
        elif k == "shot" and arg:
            out.append(ScriptEvent("shot", arg))
        elif k == "quit" and not sep:
            out.append(ScriptEvent("quit"))
        else:
            raise ConfigError(f"--script: unknown token {tok!r}; expected N, key:K, move:U,V, shot:PATH or quit")
    return out
