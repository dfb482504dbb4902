"""Presentation and recording for the user studies (§4.2, §5.3).

* :class:`Presenter` is what a study shows and asks. :class:`WindowPresenter` is a Taichi ``ti.GUI``
  window (created on the first frame, so importing needs no display); :class:`ScriptedPresenter`
  answers from a responder on a virtual clock (tests, ``--dry-run``).
* Frame sources: a folder of PNG frames (``vipfluid run --render`` writes ``RUN/frames/``), an MP4,
  a moving test pattern, or live frames of :class:`vipfluid.Simulation`.
* :func:`play` shows frames paced by per-frame intervals and returns the realised show times.
* :class:`ResponseLog` appends rows to a CSV, one flushed and fsynced row at a time, and refuses a
  file whose header differs, so earlier answers are never lost; :func:`read_csv` reads one back
  with line numbers for error messages.
"""
from __future__ import annotations

import csv
import hashlib
import itertools
import os
import textwrap
import time
from collections.abc import Callable, Iterable, Iterator
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ..config import ConfigError


def utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def stable_seed(*parts) -> int:
    """A seed from any values (seed, participant id, ...) that is the same in every process."""
    return int.from_bytes(hashlib.sha256("\x1f".join(map(str, parts)).encode()).digest()[:8], "little")


# ---------------------------------------------------------------- presenters

class Presenter:
    """Shows frames on a clock and asks questions. ``ask`` returns the 0-based index of the choice."""

    def now(self) -> float:
        raise NotImplementedError

    def show(self, img: np.ndarray) -> None:
        raise NotImplementedError

    def wait_until(self, t: float) -> None:
        raise NotImplementedError

    def elapse(self, seconds: float) -> None:
        """Account for ``seconds`` spent making a frame (a real clock has moved already)."""

    def message(self, text: str, seconds: float) -> None:
        """A black screen with ``text`` for ``seconds`` (rests, blanks between stimuli)."""
        raise NotImplementedError

    def ask(self, prompt: str, choices: list[str], context: dict | None = None) -> int:
        raise NotImplementedError

    def close(self) -> None:
        pass


Responder = Callable[[str, list, dict], int]


class ScriptedPresenter(Presenter):
    """No window and no waiting: a virtual clock that ``wait_until`` jumps forward (and that counts
    the real time spent making live frames), and a responder ``(prompt, choices, context) -> index``
    for the answers."""

    def __init__(self, responder: Responder):
        self.responder = responder
        self.t = 0.0
        self.frames_shown = 0
        self.asked: list[tuple[str, int]] = []

    def now(self) -> float:
        return self.t

    def show(self, img: np.ndarray) -> None:
        self.frames_shown += 1

    def wait_until(self, t: float) -> None:
        self.t = max(self.t, t)

    def elapse(self, seconds: float) -> None:
        self.t += seconds

    def message(self, text: str, seconds: float) -> None:
        self.t += seconds

    def ask(self, prompt: str, choices: list[str], context: dict | None = None) -> int:
        i = self.responder(prompt, choices, context or {})
        self.asked.append((prompt, i))
        return i


def scripted_responder(spec: str, most: int | None = None) -> Responder:
    """``N[,N...]``: 1-based choice numbers, used in turn and repeated (a Likert rating is its own
    number; in a 2AFC pair 1 is the first stimulus shown). ``most``: the largest valid answer,
    when it is known before the first question."""
    try:
        answers = [int(s) for s in spec.split(",")]
    except ValueError:
        raise ConfigError(f"--responder: expected scripted:N[,N...] with integers, got {spec!r}") from None
    if any(n < 1 or (most and n > most) for n in answers):
        raise ConfigError(f"--responder: expected answers in 1..{most or 'the number of choices'}, got {spec!r}")
    it = itertools.cycle(answers)

    def respond(prompt, choices, context):
        n = next(it)
        if not 1 <= n <= len(choices):
            raise ConfigError(f"--responder: answer {n} is not one of the {len(choices)} choices of {prompt!r}")
        return n - 1
    return respond


class WindowPresenter(Presenter):
    """A ``ti.GUI`` window (Taichi's CPU GUI; it needs a display unless ``visible=False``).

    Keys: the digits 1..9 answer, Esc (or closing the window) aborts with KeyboardInterrupt; the
    rows already written stay. Frames of another size than the window are scaled (nearest
    neighbour) and letterboxed. ``fps_limit`` is lifted so :func:`play` alone paces the frames.
    """

    def __init__(self, title: str = "vipfluid study", size: tuple[int, int] | None = None,
                 fullscreen: bool = False, visible: bool = True):
        self.title, self.size, self.fullscreen, self.visible = title, size, fullscreen, visible
        self._gui = None

    def _window(self, w: int, h: int):
        if self._gui is None:
            import taichi as ti
            self.size = self.size or (w, h)
            self._gui = ti.GUI(self.title, res=tuple(self.size), show_gui=self.visible, fullscreen=self.fullscreen)
            self._gui.fps_limit = None
        return self._gui

    def now(self) -> float:
        return time.perf_counter()

    def _fit(self, img: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 top row first -> the GUI's (W, H, 3) bottom row first, fitted to the window."""
        W, H = self.size
        h, w = img.shape[:2]
        if (w, h) != (W, H):
            s = min(W / w, H / h)
            nw, nh = max(1, int(w * s)), max(1, int(h * s))
            small = img[(np.arange(nh) * h // nh)[:, None], (np.arange(nw) * w // nw)[None, :]]
            img = np.zeros((H, W, 3), np.uint8)
            y0, x0 = (H - nh) // 2, (W - nw) // 2
            img[y0:y0 + nh, x0:x0 + nw] = small[..., :3]
        return np.ascontiguousarray(img[::-1, :, :3].transpose(1, 0, 2))

    def _poll(self) -> list:
        gui = self._gui
        if not gui.running:
            raise KeyboardInterrupt
        keys = [e.key for e in gui.get_events(gui.PRESS)]
        if gui.ESCAPE in keys or gui.EXIT in keys:
            raise KeyboardInterrupt
        return keys

    def show(self, img: np.ndarray) -> None:
        gui = self._window(img.shape[1], img.shape[0])
        gui.set_image(self._fit(img))
        gui.show()
        self._poll()

    def wait_until(self, t: float) -> None:
        while (left := t - time.perf_counter()) > 0:
            time.sleep(left - 0.001 if left > 0.002 else 0)   # sleep, then spin the last millisecond

    def _text_screen(self, lines: list[str]) -> None:
        gui = self._window(*(self.size or (960, 540)))
        gui.set_image(np.zeros((*self.size, 3), np.uint8))
        fs = max(12, self.size[1] // 18)
        width = max(10, int(0.88 * self.size[0] / (0.5 * fs)))    # characters per line, roughly
        lines = [w for line in lines for w in (textwrap.wrap(line, width) or [""])]
        step = 1.6 * fs / self.size[1]
        top = min(0.95, 0.5 + step * len(lines) / 2)       # centred; text is placed by its top-left corner
        for k, line in enumerate(lines):
            gui.text(line, (0.06, top - k * step), font_size=fs)
        gui.show()

    def message(self, text: str, seconds: float) -> None:
        end = time.perf_counter() + seconds
        while (left := end - time.perf_counter()) > 0:
            self._text_screen([text, f"{left:.0f} s"] if text else [])
            self._poll()
            time.sleep(min(left, 1 / 30))

    def ask(self, prompt: str, choices: list[str], context: dict | None = None) -> int:
        keys = {str(i + 1): i for i in range(min(len(choices), 9))}
        self._text_screen([""])
        self._poll()                      # drop keys pressed while the stimulus played
        if list(keys) == choices[:len(keys)]:             # a numeric scale: the keys are the labels
            lines = [prompt, "", "press " + "  ".join(keys)]
        else:
            lines = [prompt, ""] + [f"{k}: {c}" for k, c in zip(keys, choices, strict=False)]
        while True:
            self._text_screen(lines)
            for key in self._poll():
                if key in keys:
                    return keys[key]
            time.sleep(1 / 60)

    def close(self) -> None:
        if self._gui is not None:
            self._gui.close()
            self._gui = None


# ---------------------------------------------------------------- frame sources

class FrameList:
    """Frames with random access; ``frame(k)`` wraps around (a clip shorter than a trial loops)."""

    def __init__(self, frames: list[np.ndarray], fps: float = 60.0, name: str = "frames"):
        if not frames:
            raise ConfigError(f"{name}: no frames")
        self.frames, self.fps, self.name = frames, float(fps), name

    def __len__(self) -> int:
        return len(self.frames)

    def frame(self, k: int) -> np.ndarray:
        return self.frames[k % len(self.frames)]


class LazyFrames(FrameList):
    """PNG files read when shown (for long clips that would not fit in memory)."""

    def frame(self, k: int) -> np.ndarray:
        import imageio.v3 as iio
        return iio.imread(self.frames[k % len(self.frames)])[..., :3]


def png_paths(path) -> list[Path]:
    """The PNG frames of a folder, or of ``RUN/frames`` for a run directory, in name order."""
    p = Path(path)
    if (p / "frames").is_dir():
        p = p / "frames"
    if not p.is_dir():
        raise ConfigError(f"frames: {str(path)!r} is not a directory of PNG frames")
    files = sorted(p.glob("*.png"))
    if not files:
        raise ConfigError(f"frames: no .png files in {str(p)!r}")
    return files


def frame_folder(path, fps: float = 60.0, preload: bool = True) -> FrameList:
    import imageio.v3 as iio
    files = png_paths(path)
    if not preload:
        return LazyFrames(files, fps, str(path))
    return FrameList([iio.imread(f)[..., :3] for f in files], fps, str(path))


def recorded_intervals(path) -> np.ndarray:
    """Per-frame simulation times (s) from the ``frames.csv`` of the run that rendered ``path``
    (its ``wall_ms`` column), so a pre-rendered method replays at the pace it ran."""
    p = Path(path)
    run = p if (p / "frames.csv").is_file() else p.parent
    f = run / "frames.csv"
    if not f.is_file():
        raise ConfigError(f"timing: 'recorded' needs {str(f)!r} (the run's per-frame log)")
    ms = []
    for line, row in read_csv(f, ["wall_ms"]):
        ms.append(parse_float(row, "wall_ms", f, line, lo=0, lo_open=True))
    return np.asarray(ms) / 1e3


def pattern_frames(n: int = 120, size: tuple[int, int] = (640, 360), fps: float = 60.0) -> FrameList:
    """A moving bar and a bouncing dot (no files, no simulation): for dry runs and for checking
    a display's pacing by eye."""
    W, H = size
    r = max(2, H // 20)
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    dot = xx ** 2 + yy ** 2 < r * r
    out = []
    for k in range(n):
        img = np.full((H, W, 3), 24, np.uint8)
        bx = int(W * k / n)
        img[:, max(0, bx - 4):bx + 4] = 230
        cy = int(H * (0.2 + 0.6 * abs(np.sin(np.pi * k / n))))
        patch = img[cy - r:cy + r + 1, W // 2 - r:W // 2 + r + 1]
        patch[dot[:patch.shape[0], :patch.shape[1]]] = (40, 140, 255)
        out.append(img)
    return FrameList(out, fps, "pattern")


def live_frames(n: int, scene: str = "single-dam", method: str = "hires", n_star: int | None = None,
                size: tuple[int, int] = (640, 360), seed: int = 0, arch: str = "cpu") -> FrameList:
    """Simulate and render ``n`` frames of ``scene`` up front (§4.2: SingleDam at the finest
    granularity), so pacing is not limited by the simulation's own speed."""
    from ..render.scene_view import render_state, renderer_for
    from ..simulation import Simulation
    sim = Simulation(scene, n_star=n_star, method=method, seed=seed, arch=arch, view_size=size)
    r = renderer_for(sim.scene, "shaded", False, size[0], size[1], sim.cfg.n_levels)
    frames = [render_state(r, sim.state())]
    while len(frames) < n:
        sim.step()
        frames.append(render_state(r, sim.state()))
    return FrameList(frames, 1.0 / sim.cfg.frame_dt, f"live {scene}/{method}")


class LiveClip:
    """A simulation shown as it runs (§5.3: the methods' own frame rates): every presentation
    starts a fresh :class:`vipfluid.Simulation` and renders each frame when it is stepped."""

    def __init__(self, scene: str, method: str, n_star: int | None = None, seed: int = 0, arch: str = "cpu",
                 size: tuple[int, int] = (640, 360)):
        self.kw = dict(scene=scene, method=method, n_star=n_star, seed=seed, arch=arch, view_size=size)
        self.size = size

    def frames(self) -> Iterator[np.ndarray]:
        """Builds the simulation and renders its first step now (compiling the kernels), so the clip
        starts at the method's running speed."""
        from ..render.scene_view import render_state, renderer_for
        from ..simulation import Simulation
        sim = Simulation(**self.kw)
        r = renderer_for(sim.scene, "shaded", False, *self.size, sim.cfg.n_levels)
        sim.step()
        first = render_state(r, sim.state())

        def run():
            yield first
            while True:
                sim.step()
                yield render_state(r, sim.state())
        return run()


def video_frames(path) -> Iterator[np.ndarray]:
    """An MP4 read frame by frame, looping (imageio-ffmpeg)."""
    import imageio.v2 as iio
    while True:
        with iio.get_reader(str(path)) as r:
            for img in r:
                yield img[..., :3]


def video_fps(path) -> float:
    import imageio.v2 as iio
    try:
        with iio.get_reader(str(path)) as r:
            return float(r.get_meta_data()["fps"])
    except (OSError, ValueError, KeyError) as err:
        raise ConfigError(f"video: cannot read {str(path)!r}: {err}") from None


# ---------------------------------------------------------------- paced playback

def play(presenter: Presenter, frames: Iterable[np.ndarray], intervals: Iterable[float | None],
         duration: float | None = None) -> np.ndarray:
    """Show ``frames``, each held for its interval (s), until the intervals run out or ``duration``
    s have passed. An interval of None (a live simulation) shows the next frame as soon as it is
    made, so the frame rate is the simulation's own. Returns the show time of every frame and,
    last, the end time, so ``1 / diff(times)`` are the realised per-frame rates."""
    t0 = due = presenter.now()
    times = []
    frames, intervals = iter(frames), iter(intervals)
    while duration is None or due - t0 < duration - 1e-9:
        t = time.perf_counter()
        try:
            img, dt = next(frames), next(intervals)
        except StopIteration:
            break
        if dt is None:
            presenter.elapse(time.perf_counter() - t)
        presenter.show(img)
        times.append(presenter.now())
        due = presenter.now() if dt is None else due + dt
        presenter.wait_until(due)
    times.append(presenter.now())
    return np.asarray(times)


def rate_stats(times: np.ndarray) -> tuple[float, float]:
    """Mean and standard deviation (ddof 0) of the per-frame rates 1/interval, the statistics
    :class:`vipfluid.temporal.FrameRateWindow` feeds Eq. 11."""
    dt = np.diff(times)
    dt = dt[dt > 0]
    if len(dt) == 0:
        return float("nan"), float("nan")
    f = 1.0 / dt
    return float(f.mean()), float(f.std())


# ---------------------------------------------------------------- outputs

def save_figure(fig, path) -> None:
    """Save a matplotlib figure as PNG atomically (temporary name, then rename) and close it."""
    import matplotlib.pyplot as plt
    from ..io.output import write_atomic
    write_atomic(Path(path), lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)


class ResponseLog:
    """An append-only responses CSV. A new file gets its header (written atomically); an existing
    one must have exactly ``columns`` as header and end with a complete line, or it is refused.
    Each :meth:`append` opens the file in append mode, writes one row, flushes and fsyncs."""

    def __init__(self, path, columns: list[str]):
        self.path, self.columns = Path(path), list(columns)
        if self.check(path, columns):
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(f".{self.path.name}.tmp")
            with open(tmp, "w", newline="") as f:
                csv.writer(f).writerow(self.columns)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)

    @staticmethod
    def check(path, columns: list[str]) -> bool:
        """Refuse a file that cannot be appended to; True when it has yet to be created (or is empty)."""
        p = Path(path)
        if p.exists() and not p.is_file():
            raise ConfigError(f"responses: {str(p)!r} is not a file")
        if not p.is_file() or p.stat().st_size == 0:
            return True
        with open(p, newline="") as f:
            header = next(csv.reader(f), [])
        if header != list(columns):
            raise ConfigError(f"{p}: header {','.join(header)!r} does not match the expected columns "
                              f"{','.join(columns)!r}; choose another responses file")
        with open(p, "rb") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                raise ConfigError(f"{p}: the last line is incomplete (an interrupted write?); "
                                  "repair or move the file before appending")
        return False

    def rows(self) -> list[dict]:
        with open(self.path, newline="") as f:
            return list(csv.DictReader(f))

    def append(self, row: dict) -> None:
        missing = [c for c in self.columns if c not in row]
        if missing:
            raise ValueError(f"row lacks {missing}")
        with open(self.path, "a", newline="") as f:
            csv.writer(f).writerow([fmt_cell(row[c]) for c in self.columns])
            f.flush()
            os.fsync(f.fileno())


def fmt_cell(v) -> str:
    """How a value is written to a responses CSV (floats to 6 significant digits)."""
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def read_csv(path, required: list[str]) -> list[tuple[int, dict]]:
    """Rows of a CSV as ``(line number, row)``; the header must hold ``required``."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{path}: no such file")
    with open(p, newline="") as f:
        r = csv.reader(f)
        header = next(r, None)
        if header is None:
            raise ConfigError(f"{path}: empty file (expected a header with {','.join(required)})")
        missing = [c for c in required if c not in header]
        if missing:
            raise ConfigError(f"{path} line 1: header lacks the column(s) {', '.join(missing)}")
        out = []
        for cells in r:
            if not any(c.strip() for c in cells):
                continue
            if len(cells) != len(header):
                raise ConfigError(f"{path} line {r.line_num}: expected {len(header)} fields, got {len(cells)}")
            out.append((r.line_num, dict(zip(header, cells, strict=True))))
    return out


def parse_float(row: dict, field: str, path, line: int, lo: float | None = None, lo_open: bool = False) -> float:
    s = row[field].strip()
    try:
        v = float(s)
    except ValueError:
        v = float("nan")
    if not np.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)):
        want = "a number" if lo is None else f"a number {'>' if lo_open else '>='} {lo:g}"
        raise ConfigError(f"{path} line {line}: {field}: expected {want}, got {row[field]!r}")
    return v


def parse_int(row: dict, field: str, path, line: int, lo: int, hi: int) -> int:
    s = row[field].strip()
    if not (s.lstrip("-").isdigit() and lo <= int(s) <= hi):
        raise ConfigError(f"{path} line {line}: {field}: expected an integer {lo}..{hi}, got {row[field]!r}")
    return int(s)


def parse_text(row: dict, field: str, path, line: int) -> str:
    s = row[field].strip()
    if not s:
        raise ConfigError(f"{path} line {line}: {field}: expected a non-empty value, got {row[field]!r}")
    return s
