"""The user-study harness of §5.3: Likert (T1) and 2AFC (T2) sessions, and their analysis.

A session file (TOML, see docs/study.md) lists the conditions: a method name, the block it is
shown in (a scene at one baseline, say), an analysis group, and its stimulus: pre-rendered PNG
frames (paced at a fixed fps, or at the per-frame times the run recorded), an MP4, or a live
simulation. T1 shows every condition of a block in random order and asks the Likert questions
(realism 1..7, cybersickness 1..4) after each, with a rest between trials and a longer break
between blocks; T2 shows every pair of a block in random order (and random order within a pair),
each stimulus followed by a black screen, and asks which one was better (two-alternative
forced choice).

The analysis compares methods within each group: paired t-tests (scipy.stats.ttest_rel) over the
(participant, session, block) triples that rated both methods, and two-sided binomial tests against 1/2
(scipy.stats.binomtest) for the 2AFC choices; it writes a markdown summary and Figure 9/10-like
plots with significance stars (p < 0.05 *, < 0.01 **, < 0.001 ***).
"""
from __future__ import annotations

import itertools
import tomllib
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from ..config import ConfigError, StrictModel, validate
from .present import (LiveClip, Presenter, ResponseLog, frame_folder, parse_int, parse_text, play, png_paths,
                      read_csv, recorded_intervals, save_figure, stable_seed, utc_now, video_fps, video_frames)

COMPARE_COLUMNS = ["participant", "session", "task", "block", "group", "trial", "method", "method_b", "question",
                   "points", "response", "started_utc", "answered_utc"]
Seconds = Annotated[float, Field(ge=0)]


class Question(StrictModel):
    name: str
    prompt: str
    points: Annotated[int, Field(ge=2, le=9)]


LIKERT_QUESTIONS = [
    Question(name="realism", points=7, prompt="How realistic was it (rendering efficiency, quality, physical "
                                              "fidelity)?  1 = not at all, 7 = completely"),
    Question(name="cybersickness", points=4, prompt="How much cybersickness (disorientation, unrealism, dizziness, "
                                                    "confusion)?  1 = none, 4 = severe")]
AFC_QUESTION = Question(name="preference", points=2,
                        prompt="Which one had the better spatiotemporal quality and performance?")


class Live(StrictModel):
    scene: str = "single-dam"
    method: str = "vip"
    n_star: Annotated[int, Field(ge=8)] | None = None
    seed: Annotated[int, Field(ge=0)] = 0
    arch: str = "cpu"
    width: Annotated[int, Field(ge=16)] = 640
    height: Annotated[int, Field(ge=16)] = 360


class Condition(StrictModel):
    method: str
    block: str = "main"
    group: str | None = None                    # analysis group (default: the block)
    frames: str | None = None                   # a folder of PNG frames or a run directory with frames/
    video: str | None = None                    # an MP4
    live: Live | None = None
    fps: Annotated[float, Field(gt=0)] | None = None     # frames: default 60; video: the file's rate
    timing: Literal["fixed", "recorded"] = "fixed"       # recorded: the run's per-frame wall_ms

    @model_validator(mode="after")
    def _one_source(self):
        given = [k for k in ("frames", "video", "live") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"expected exactly one of frames, video, live; got {given or 'none'}")
        if self.timing == "recorded" and self.frames is None:
            raise ValueError("timing = 'recorded' needs frames (a run directory with frames.csv)")
        return self

    @property
    def analysis_group(self) -> str:
        return self.group or self.block


class Session(StrictModel):
    task: Literal["likert", "2afc"]
    duration_s: Annotated[float, Field(gt=0)] = 30.0     # §5.3: 30 s per method
    rest_s: Seconds = 30.0                               # T1: 30 s rest; T2: 1 min between pairs
    block_rest_s: Seconds = 120.0                        # T1: 2 min between scenarios
    blank_s: Seconds = 5.0                               # T2: black screen after each stimulus
    blocks_per_participant: Annotated[int, Field(ge=1)] | None = None   # a random subset of the blocks
    seed: Annotated[int, Field(ge=0)] = 0
    question: list[Question] | None = None
    pairs: list[tuple[str, str]] | None = None           # 2afc: method pairs (default: all pairs in a block)
    condition: Annotated[list[Condition], Field(min_length=1)]

    @model_validator(mode="after")
    def _check(self):
        seen = set()
        for c in self.condition:
            if (c.block, c.method) in seen:
                raise ValueError(f"method {c.method!r} appears twice in block {c.block!r}")
            seen.add((c.block, c.method))
        if self.task == "2afc" and self.question:
            raise ValueError("question: only for task 'likert' (2afc asks which stimulus was better)")
        if self.task == "likert" and self.pairs:
            raise ValueError("pairs: only for task '2afc'")
        names = {c.method for c in self.condition}
        for p in self.pairs or []:
            if p[0] == p[1] or not set(p) <= names:
                raise ValueError(f"pairs: {list(p)} must name two different methods of the conditions")
        return self

    def questions(self) -> list[Question]:
        if self.task == "2afc":
            return [AFC_QUESTION]
        return self.question or LIKERT_QUESTIONS


def load_session(path) -> Session:
    """Read and check a session file; relative stimulus paths are relative to it."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as err:
        raise ConfigError(f"session: cannot read {str(path)!r}: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    s = validate(Session, data, str(path))

    def rebase(c: Condition) -> Condition:
        return c.model_copy(update={k: str(p.parent / v) for k in ("frames", "video")
                                    if (v := getattr(c, k)) is not None and not Path(v).is_absolute()})
    return s.model_copy(update={"condition": [rebase(c) for c in s.condition]})


def check_sources(s: Session) -> None:
    """Fail before anything is shown or written if a stimulus cannot be read."""
    for c in s.condition:
        if c.frames is not None:
            png_paths(c.frames)
            if c.timing == "recorded":
                recorded_intervals(c.frames)
        elif c.video is not None:
            if not Path(c.video).is_file():
                raise ConfigError(f"condition {c.method!r}: video {c.video!r} does not exist")
            video_fps(c.video)


def stimulus(c: Condition):
    """(frames, intervals) of a condition: iterators that loop the clip."""
    if c.live is not None:
        lv = c.live
        clip = LiveClip(lv.scene, lv.method, lv.n_star, lv.seed, lv.arch, (lv.width, lv.height))
        return clip.frames(), itertools.repeat(None)
    if c.video is not None:
        return video_frames(c.video), itertools.repeat(1.0 / (c.fps or video_fps(c.video)))
    src = frame_folder(c.frames, preload=False)
    frames = (src.frame(k) for k in itertools.count())
    if c.timing == "recorded":
        return frames, itertools.cycle(recorded_intervals(c.frames))
    return frames, itertools.repeat(1.0 / (c.fps or 60.0))


def schedule(s: Session, participant: str, session: str) -> list[tuple[str, tuple[Condition, ...]]]:
    """(block, stimuli) per trial: blocks, trials within a block and the order within a 2AFC pair
    are drawn from (seed, participant, session)."""
    rng = np.random.default_rng(stable_seed("compare", s.seed, participant, session))
    blocks = list(dict.fromkeys(c.block for c in s.condition))
    blocks = [blocks[i] for i in rng.permutation(len(blocks))][:s.blocks_per_participant]
    out = []
    for b in blocks:
        conds = [c for c in s.condition if c.block == b]
        if s.task == "likert":
            trials = [(c,) for c in conds]
        else:
            by = {c.method: c for c in conds}
            pairs = s.pairs or [(x.method, y.method) for x, y in itertools.combinations(conds, 2)]
            trials = [(by[x], by[y]) for x, y in pairs if x in by and y in by]
            trials = [t[::-1] if rng.random() < 0.5 else t for t in trials]
        out += [(b, trials[i]) for i in rng.permutation(len(trials))]
    return out


def run_session(s: Session, presenter: Presenter, log: ResponseLog, participant: str, session: str,
                say=print) -> int:
    """Present the trials not yet answered in ``log``; returns how many ran."""
    qs = s.questions()
    done = {(r["block"], r["method"], r["method_b"], r["question"]) for r in log.rows()
            if r["participant"] == participant and r["session"] == session and r["task"] == s.task}
    plan = schedule(s, participant, session)
    ran, last_block = 0, None
    for trial, (block, stim) in enumerate(plan, 1):
        a, b = stim[0].method, (stim[1].method if len(stim) > 1 else "")
        todo = [q for q in qs if (block, a, b, q.name) not in done]
        if not todo:
            continue
        if last_block is not None:
            presenter.message("Break" if block != last_block else "Rest",
                              s.block_rest_s if block != last_block else s.rest_s)
        last_block = block
        started = utc_now()
        for c in stim:
            play(presenter, *stimulus(c), duration=s.duration_s)
            if s.task == "2afc" and s.blank_s > 0:
                presenter.message("", s.blank_s)
        for q in todo:
            choices = [str(k) for k in range(1, q.points + 1)] if s.task == "likert" else ["the first", "the second"]
            i = presenter.ask(q.prompt, choices, {"task": s.task, "block": block, "methods": [c.method for c in stim],
                                                  "question": q.name})
            response = i + 1 if s.task == "likert" else stim[i].method
            log.append({"participant": participant, "session": session, "task": s.task, "block": block,
                        "group": stim[0].analysis_group, "trial": trial, "method": a, "method_b": b,
                        "question": q.name, "points": q.points, "response": response, "started_utc": started,
                        "answered_utc": utc_now()})
        ran += 1
        say(f"trial {trial}/{len(plan)} [{block}] {' vs '.join(c.method for c in stim)}: answered")
    return ran


# ---------------------------------------------------------------- analysis

def read_compare(path) -> list[dict]:
    """The rows of a compare responses CSV, each checked (errors name line and field)."""
    out = []
    for line, row in read_csv(path, COMPARE_COLUMNS):
        task = row["task"].strip()
        if task not in ("likert", "2afc"):
            raise ConfigError(f"{path} line {line}: task: expected 'likert' or '2afc', got {row['task']!r}")
        r = {k: parse_text(row, k, path, line) for k in ("participant", "block", "group", "method", "question")}
        r.update(task=task, session=row["session"], method_b=row["method_b"].strip())
        if task == "likert":
            r["points"] = parse_int(row, "points", path, line, 2, 9)
            r["response"] = parse_int(row, "response", path, line, 1, r["points"])
        else:
            if not r["method_b"] or r["method_b"] == r["method"]:
                raise ConfigError(f"{path} line {line}: method_b: expected the second method of the pair, "
                                  f"got {row['method_b']!r}")
            r["response"] = row["response"].strip()
            if r["response"] not in (r["method"], r["method_b"]):
                raise ConfigError(f"{path} line {line}: response: expected {r['method']!r} or {r['method_b']!r}, "
                                  f"got {row['response']!r}")
        out.append(r)
    if not out:
        raise ConfigError(f"{path}: no responses (only a header)")
    return out


def stars(p: float) -> str:
    if not np.isfinite(p):
        return "n/a"
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else "n.s."


def analyze(rows: list[dict], order: list[str] | None = None) -> dict:
    """Per-method means and paired t-tests (Likert), choice proportions and binomial tests (2AFC),
    within each analysis group. ``order`` sorts the methods (default: by name)."""
    from scipy import stats
    names = sorted({r["method"] for r in rows} | {r["method_b"] for r in rows if r["method_b"]})
    rank = {m: k for k, m in enumerate((order or []) + [m for m in names if m not in (order or [])])}
    likert: dict = {}
    for r in (r for r in rows if r["task"] == "likert"):
        cell = likert.setdefault((r["group"], r["question"]), {"points": r["points"], "by": {}})
        cell["by"].setdefault(r["method"], {})[(r["participant"], r["session"], r["block"])] = r["response"]
    out = {"likert": [], "afc": []}
    for (group, question), cell in sorted(likert.items()):
        by = cell["by"]
        methods = sorted(by, key=rank.get)
        summary = {m: {"n": len(v), "mean": float(np.mean(list(v.values()))), "sd": float(np.std(list(v.values()), ddof=1))
                       if len(v) > 1 else float("nan"), "values": list(v.values())} for m, v in by.items()}
        tests = []
        for m1, m2 in itertools.combinations(methods, 2):
            keys = sorted(set(by[m1]) & set(by[m2]))
            if len(keys) < 2:
                continue
            x, y = np.array([by[m1][k] for k in keys], float), np.array([by[m2][k] for k in keys], float)
            d = x - y
            if np.all(d == d[0]):          # every difference equal: no t statistic (scipy gives inf, p = 0)
                t = p = float("nan")
            else:
                res = stats.ttest_rel(x, y)
                t, p = float(res.statistic), float(res.pvalue)
            tests.append({"a": m1, "b": m2, "n": len(keys), "mean_diff": float(d.mean()), "t": t, "p": p,
                          "stars": stars(p)})
        out["likert"].append({"group": group, "question": question, "points": cell["points"], "methods": methods,
                              "summary": summary, "tests": tests})
    afc: dict = {}
    for r in (r for r in rows if r["task"] == "2afc"):
        a, b = sorted((r["method"], r["method_b"]), key=rank.get)
        c = afc.setdefault((r["group"], a, b), {a: 0, b: 0})
        c[r["response"]] += 1
    for (group, a, b), c in sorted(afc.items(), key=lambda kv: (kv[0][0], rank[kv[0][1]], rank[kv[0][2]])):
        n = c[a] + c[b]
        p = float(stats.binomtest(c[a], n, 0.5).pvalue)
        out["afc"].append({"group": group, "a": a, "b": b, "n": n, "chose_a": c[a], "chose_b": c[b],
                           "proportion_a": c[a] / n, "p": p, "stars": stars(p)})
    out["participants"] = len({r["participant"] for r in rows})
    return out


def summary_markdown(res: dict, source: str) -> str:
    lines = [f"# User study analysis ({source})", "", f"{res['participants']} participants.", ""]
    for cell in res["likert"]:
        lines += [f"## {cell['question']} (1..{cell['points']}), group {cell['group']}", "",
                  "| method | n | mean | sd |", "|---|---|---|---|"]
        lines += [f"| {m} | {cell['summary'][m]['n']} | {cell['summary'][m]['mean']:.2f} | {cell['summary'][m]['sd']:.2f} |"
                  for m in cell["methods"]]
        if cell["tests"]:
            lines += ["", "Paired t-tests (within participant, session and block; p < 0.05 *, < 0.01 **, < 0.001 ***; "
                      "n/a: all differences equal):", "",
                      "| A | B | n | mean A-B | t | p | |", "|---|---|---|---|---|---|---|"]
            lines += [f"| {t['a']} | {t['b']} | {t['n']} | {t['mean_diff']:+.2f} | {t['t']:.2f} | {t['p']:.3g} | {t['stars']} |"
                      for t in cell["tests"]]
        lines.append("")
    if res["afc"]:
        lines += ["## 2AFC preferences", "", "| group | A | B | n | chose A | chose B | A share | p (binomial) | |",
                  "|---|---|---|---|---|---|---|---|---|"]
        lines += [f"| {r['group']} | {r['a']} | {r['b']} | {r['n']} | {r['chose_a']} | {r['chose_b']} | "
                  f"{r['proportion_a']:.0%} | {r['p']:.3g} | {r['stars']} |" for r in res["afc"]]
        lines.append("")
    return "\n".join(lines)


def figure_likert(res: dict, path) -> None:
    """Figure 9: a box plot per method (X: mean) for each question and group, with brackets and
    stars over the significantly different pairs."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    questions = list(dict.fromkeys(c["question"] for c in res["likert"]))
    groups = list(dict.fromkeys(c["group"] for c in res["likert"]))
    fig, axes = plt.subplots(len(questions), len(groups), figsize=(3.8 * len(groups), 3.6 * len(questions)),
                             dpi=120, squeeze=False)
    for ax in axes.ravel():
        ax.set_visible(False)
    for cell in res["likert"]:
        ax = axes[questions.index(cell["question"]), groups.index(cell["group"])]
        ax.set_visible(True)
        ms = cell["methods"]
        ax.boxplot([cell["summary"][m]["values"] for m in ms], widths=0.6)
        ax.plot(range(1, len(ms) + 1), [cell["summary"][m]["mean"] for m in ms], "kx", ms=7)
        step = 0.13 * cell["points"]
        top = cell["points"] + 0.4 * step
        sig = sorted((t for t in cell["tests"] if t["p"] < 0.05), key=lambda t: abs(ms.index(t["a"]) - ms.index(t["b"])))
        for t in sig:                                   # short spans lowest
            i, j = ms.index(t["a"]) + 1, ms.index(t["b"]) + 1
            ax.plot([i, i, j, j], [top, top + 0.2 * step, top + 0.2 * step, top], "k-", lw=0.7)
            ax.text((i + j) / 2, top + 0.15 * step, t["stars"], ha="center", va="bottom", fontsize=7)
            top += step
        ax.set_xticks(range(1, len(ms) + 1), ms, rotation=30, fontsize=8)
        ax.set_ylim(0.5, max(top, cell["points"] + 0.5))
        ax.set_yticks(range(1, cell["points"] + 1))
        ax.set_title(f"{cell['question']}: {cell['group']}", fontsize=9)
    fig.suptitle("box: quartiles, X: mean; paired t-tests * p < .05, ** p < .01, *** p < .001", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def figure_afc(res: dict, path) -> None:
    """Figure 10: the share of choices of each method in every 2AFC pair, with binomial-test stars."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = res["afc"]
    fig, ax = plt.subplots(figsize=(6.4, 0.5 * len(rows) + 1.2), dpi=120)
    for k, r in enumerate(rows):
        ax.barh(k, r["proportion_a"], color="tab:blue")
        ax.barh(k, 1 - r["proportion_a"], left=r["proportion_a"], color="tab:orange")
        ax.text(0.02, k, f"{r['a']} {r['proportion_a']:.0%}", va="center", fontsize=8, color="white")
        ax.text(0.98, k, f"{1 - r['proportion_a']:.0%} {r['b']}", va="center", ha="right", fontsize=8, color="white")
        ax.text(1.02, k, r["stars"], va="center", fontsize=9)
    ax.axvline(0.5, color="k", lw=0.8, ls="--")
    ax.set_yticks(range(len(rows)), [f"{r['group']}" for r in rows], fontsize=8)
    ax.set_xlim(0, 1.1)
    ax.invert_yaxis()
    ax.set_xlabel("share of choices")
    ax.set_title("2AFC preferences (binomial test vs 50 %)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)


def write_analysis(responses, out, order: list[str] | None = None) -> dict:
    """`vipfluid study analyze`: summary.md, analysis.json and the figures in ``out``."""
    from ..io.output import write_atomic, write_json_atomic
    res = analyze(read_compare(responses), order)
    out = Path(out)
    write_json_atomic(out / "analysis.json", {"source": str(responses), **res})
    text = summary_markdown(res, Path(responses).name)
    write_atomic(out / "summary.md", lambda tmp: Path(tmp).write_text(text))
    if res["likert"]:
        figure_likert(res, out / "figure9-likert.png")
    if res["afc"]:
        figure_afc(res, out / "figure10-2afc.png")
    return res
