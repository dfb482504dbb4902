"""The user studies (issue 7; §4.2, §5.3): pacing, the responses CSV, the Eq. 11 fit, and the
ptpe / fit / compare / analyze commands end to end, headless (no Taichi but one GUI smoke test)."""
import csv
import itertools
import json
import math
import tomllib

import numpy as np
import pytest

from vipfluid.cli import main
from vipfluid.config import ConfigError
from vipfluid.study.compare import COMPARE_COLUMNS, analyze, load_session, read_compare, schedule
from vipfluid.study.fit import CellMeans, cell_means, contour, fit_ptpe, read_responses, synthetic_rows
from vipfluid.study.present import (FrameList, ResponseLog, ScriptedPresenter, WindowPresenter, play, rate_stats,
                                    scripted_responder)
from vipfluid.study.ptpe_study import PTPE_COLUMNS, PTPEStudy, grid, pacing_schedule, trial_order
from vipfluid.temporal.ptpe import PAPER_A, PAPER_B


def _png_dir(path, n=4, size=(24, 16)):
    import imageio.v3 as iio
    path.mkdir(parents=True)
    for k in range(n):
        iio.imwrite(path / f"frame_{k:05d}.png", np.full((size[1], size[0], 3), 40 * k, np.uint8))
    return path


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _fit_rows(rows):
    return fit_ptpe(cell_means([(r["participant"], float(r["mu"]), float(r["delta"]), int(r["rating"])) for r in rows]))


# ---------------------------------------------------------------- pacing

@pytest.mark.parametrize("mu,delta", grid())
def test_pacing_schedule_realises_mean_and_std(mu, delta):
    dt = pacing_schedule(mu, delta, 10.0, seed=3)
    f = 1.0 / dt
    assert f.min() >= 1.0 - 1e-9
    assert f.mean() == pytest.approx(mu, rel=1e-9) and f.std() == pytest.approx(delta, abs=1e-9 * mu)
    assert dt.sum() >= 10.0 - 1e-9
    if delta == 0:
        assert len(dt) == math.ceil(10 * mu) and np.allclose(dt, 1 / mu)
    else:                                          # about the duration (up to ~13 % over at mu 10, delta 15)
        assert dt.sum() < 10.0 * 1.2


def test_pacing_schedule_is_seeded_and_checked():
    assert np.array_equal(pacing_schedule(30, 10, 5, seed=1), pacing_schedule(30, 10, 5, seed=1))
    assert not np.array_equal(pacing_schedule(30, 10, 5, seed=1), pacing_schedule(30, 10, 5, seed=2))
    for bad in [(0.5, 0, 10), (10, -1, 10), (10, 5, 0), (1.0, 5, 10)]:
        with pytest.raises(ConfigError):
            pacing_schedule(*bad)


def test_play_shows_the_schedule_and_measures_it():
    dt = pacing_schedule(20, 15, 4.0, seed=0)
    p = ScriptedPresenter(scripted_responder("4"))
    times = play(p, (np.zeros((2, 2, 3), np.uint8) for _ in dt), dt)
    assert p.frames_shown == len(dt) and times[-1] == pytest.approx(dt.sum())
    assert rate_stats(times) == pytest.approx((20, 15), rel=1e-9)
    p2 = ScriptedPresenter(scripted_responder("4"))          # duration cuts an endless clip
    times = play(p2, itertools.repeat(np.zeros((2, 2, 3), np.uint8)), itertools.repeat(0.1), duration=1.0)
    assert p2.frames_shown == 10 and times[-1] == pytest.approx(1.0)


def test_advance_step_and_realtime(tmp_path):
    """step: the clip's next frame at every presentation; realtime: the frame due at the elapsed time."""
    clip = FrameList([np.full((2, 2, 3), k, np.uint8) for k in range(240)], fps=60)

    class Recorder(ScriptedPresenter):
        def show(self, img):
            super().show(img)
            self.seen.append(int(img[0, 0, 0]))

    for advance, expect in (("step", [0, 1, 2, 3]), ("realtime", [0, 6, 12, 18])):
        p = Recorder(scripted_responder("4"))
        p.seen = []
        log = ResponseLog(tmp_path / f"{advance}.csv", PTPE_COLUMNS)
        PTPEStudy([(10.0, 0.0)], duration=1.0, advance=advance).run(p, clip, log, "P1", "1", say=lambda m: None)
        assert p.seen[:4] == expect and len(p.seen) == 10 and p.now() == pytest.approx(1.0)


def test_trial_order_is_a_seeded_permutation():
    c = grid()
    a, b = trial_order(c, 0, "P01", "1"), trial_order(c, 0, "P02", "1")
    assert sorted(a) == sorted(c) and a == trial_order(c, 0, "P01", "1") and a != b


# ---------------------------------------------------------------- responses CSV

def test_append_never_loses_rows(tmp_path):
    path = tmp_path / "r.csv"
    cols = ["participant", "rating"]
    log = ResponseLog(path, cols)
    for k in range(3):
        log.append({"participant": f"P{k}", "rating": k + 1})
    before = path.read_bytes()
    ResponseLog(path, cols).append({"participant": "P9", "rating": 7})   # a later session appends
    assert path.read_bytes().startswith(before) and [r["participant"] for r in _rows(path)] == ["P0", "P1", "P2", "P9"]

    other = tmp_path / "other.csv"
    other.write_text("participant,score\nP0,3\n")
    with pytest.raises(ConfigError, match="header 'participant,score' does not match"):
        ResponseLog(other, cols)
    assert other.read_text() == "participant,score\nP0,3\n"
    torn = tmp_path / "torn.csv"
    torn.write_text("participant,rating\nP0,3\nP1,")
    with pytest.raises(ConfigError, match="last line is incomplete"):
        ResponseLog(torn, cols)
    assert torn.read_text() == "participant,rating\nP0,3\nP1,"


# ---------------------------------------------------------------- fit

def test_fit_simple_inputs():
    mus, deltas = np.array([10.0, 20, 30, 40, 50]), np.array([0.0, 10, 20])
    flat = CellMeans(mus, deltas, np.tile(mus / 10, (3, 1)), np.ones((3, 5), int), 1)   # score = mu / 10
    r = fit_ptpe(flat)
    assert r["a"] == pytest.approx(40.0) and r["b"] == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(np.array(r["contours"]["5.0"])[:, 1], 50.0)
    d5 = np.array([0.0, 5, 10, 15, 20])
    exact = 4 + 0.3 * (mus[None, :] - PAPER_A * np.exp(PAPER_B * d5)[:, None])
    cm = CellMeans(mus, d5, np.clip(exact, 1, 7), np.ones((5, 5), int), 1)
    r = fit_ptpe(cm)                                                   # noise-free: only the bilinear error is left
    assert r["a"] == pytest.approx(PAPER_A, rel=2e-3) and r["b"] == pytest.approx(PAPER_B, abs=2e-4)
    never = CellMeans(mus, deltas, np.full((3, 5), 2.0), np.ones((3, 5), int), 1)
    assert len(contour(never, 4.0)) == 0
    with pytest.raises(ConfigError, match="do not cross 4"):
        fit_ptpe(never)


@pytest.mark.parametrize("seed", range(4))
def test_fit_recovers_paper_a_b_from_16_synthetic_participants(seed):
    """Tolerance: the 99th percentile over 500 seeds is 5.7 % for a and 0.0031 for b (docs/decisions/ptpe-fit.md)."""
    r = _fit_rows(synthetic_rows(16, PAPER_A, PAPER_B, seed=seed))
    assert abs(r["a"] - PAPER_A) / PAPER_A < 0.06 and abs(r["b"] - PAPER_B) < 0.004


def test_fit_is_unbiased_and_converges():
    fits = np.array([[f["a"], f["b"]] for f in (_fit_rows(synthetic_rows(16, seed=100 + s)) for s in range(12))])
    assert fits[:, 0].mean() == pytest.approx(PAPER_A, rel=0.025) and fits[:, 1].mean() == pytest.approx(PAPER_B, abs=1e-3)
    r = _fit_rows(synthetic_rows(64, 30.0, 0.03, seed=0))           # other constants, more participants: tighter
    assert r["a"] == pytest.approx(30.0, rel=0.03) and r["b"] == pytest.approx(0.03, abs=0.002)


def test_bad_rows_name_line_and_field(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rows = synthetic_rows(1)[:6]

    def write(mutate=None, header=PTPE_COLUMNS):
        with open("responses.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            for k, r in enumerate(rows):
                r = dict(r)
                if k == 5 and mutate:
                    r.update(mutate)
                w.writerow([r.get(c, "") for c in header])
        return "responses.csv"

    with pytest.raises(ConfigError) as e:
        read_responses(write({"rating": 9}))
    assert str(e.value) == "responses.csv line 7: rating: expected an integer 1..7, got '9'"
    for bad, msg in [({"rating": "4.5"}, "line 7: rating"), ({"mu": "fast"}, "line 7: mu: expected a number > 0"),
                     ({"delta": -5}, "line 7: delta: expected a number >= 0"), ({"participant": " "}, "line 7: participant")]:
        with pytest.raises(ConfigError, match=msg):
            read_responses(write(bad))
    with pytest.raises(ConfigError, match="line 1: header lacks the column"):
        read_responses(write(header=["participant", "mu", "delta"]))
    assert main(["study", "fit", write({"rating": 0}), "--out", "fit"]) == 2
    assert not (tmp_path / "fit").exists()


# ---------------------------------------------------------------- commands end to end

def test_ptpe_session_then_fit_end_to_end(tmp_path, capsys):
    frames = _png_dir(tmp_path / "run" / "frames")
    out = tmp_path / "responses.csv"
    base = ["study", "ptpe", "--source", f"frames:{frames.parent}", "--responses", str(out), "--duration", "2",
            "--mu", "10,30", "--delta", "0,10", "--quiet"]
    assert main(base + ["--participant", "P01", "--responder", "scripted:3,5"]) == 0
    rows = _rows(out)
    assert list(rows[0]) == PTPE_COLUMNS and len(rows) == 4
    assert [r["rating"] for r in rows] == ["3", "5", "3", "5"] and [int(r["trial"]) for r in rows] == [1, 2, 3, 4]
    assert {(r["mu"], r["delta"]) for r in rows} == {("10", "0"), ("10", "10"), ("30", "0"), ("30", "10")}
    for r in rows:
        assert float(r["realised_mu"]) == pytest.approx(float(r["mu"]), rel=1e-5)
        assert float(r["realised_delta"]) == pytest.approx(float(r["delta"]), abs=1e-4)
        assert float(r["realised_s"]) >= 2.0
    assert main(base + ["--participant", "P01", "--dry-run"]) == 0 and len(_rows(out)) == 4    # all answered: skipped
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    assert main(base[:5] + [str(bad), "--participant", "P02", "--dry-run"]) == 2
    assert "does not match" in capsys.readouterr().err and bad.read_text() == "a,b\n1,2\n"

    # the calibration pipeline: 16 simulated participants rate the paper's grid, then the fit
    full = tmp_path / "pilot.csv"
    for p in range(16):
        assert main(["study", "ptpe", "--source", "pattern", "--responses", str(full), "--participant", f"S{p:02d}",
                     "--responder", "observer", "--quiet"]) == 0
    assert len(_rows(full)) == 16 * 25
    assert main(["study", "fit", str(full), "--out", str(tmp_path / "fit"), "--bootstrap", "20"]) == 0
    r = json.loads((tmp_path / "fit" / "fit.json").read_text())
    assert abs(r["a"] - PAPER_A) / PAPER_A < 0.06 and abs(r["b"] - PAPER_B) < 0.004
    assert r["bootstrap"]["a_95"][0] < r["a"] < r["bootstrap"]["a_95"][1]
    t = tomllib.loads((tmp_path / "fit" / "ptpe.toml").read_text())["temporal"]
    assert t["ptpe_a"] == pytest.approx(r["a"], abs=1e-4) and t["ptpe_b"] == pytest.approx(r["b"], abs=1e-5)
    assert (tmp_path / "fit" / "figure6-ptpe-heatmap.png").stat().st_size > 10_000


def test_synth_ptpe_refuses_an_existing_file(tmp_path):
    out = tmp_path / "s.csv"
    assert main(["study", "synth-ptpe", "--out", str(out), "--participants", "2"]) == 0
    assert len(_rows(out)) == 50
    assert main(["study", "synth-ptpe", "--out", str(out)]) == 2 and len(_rows(out)) == 50


def _session(tmp_path, task):
    for m in ("lo", "ours", "hi"):
        if not (tmp_path / m).exists():
            _png_dir(tmp_path / m / "frames")
    (tmp_path / "ours" / "frames.csv").write_text("frame,wall_ms\n" + "".join(f"{k},{25 + k}\n" for k in range(4)))
    conds = "".join(f'[[condition]]\nblock = "{b}"\ngroup = "{g}"\nmethod = "{m}"\nframes = "{d}"\n{extra}\n'
                    for b, g in (("dam16", "16k"), ("jet16", "16k"))
                    for m, d, extra in (("LoRes", "lo", ""), ("Ours", "ours", 'timing = "recorded"'), ("HiRes", "hi", "fps = 30")))
    path = tmp_path / f"{task}.toml"
    path.write_text(f'task = "{task}"\nduration_s = 1.0\nrest_s = 2\nblock_rest_s = 5\n{conds}')
    return path


def test_compare_sessions_end_to_end(tmp_path):
    likert = _session(tmp_path, "likert")
    out = tmp_path / "likert.csv"
    for p in ("P1", "P2"):
        assert main(["study", "compare", str(likert), "--participant", p, "--responses", str(out),
                     "--responder", "scripted:6,2", "--quiet"]) == 0
    rows = _rows(out)
    assert list(rows[0]) == COMPARE_COLUMNS and len(rows) == 2 * 6 * 2          # 2 participants, 6 trials, 2 questions
    assert {r["question"]: r["points"] for r in rows} == {"realism": "7", "cybersickness": "4"}
    assert [r["method"] for r in rows[:12:2]] != [r["method"] for r in rows[12::2]]   # orders differ by participant
    assert main(["study", "compare", str(likert), "--participant", "P1", "--responses", str(out), "--dry-run"]) == 0
    assert len(_rows(out)) == 24                                                     # nothing left to ask

    afc = _session(tmp_path, "2afc")
    s = load_session(afc)
    plan = schedule(s, "P1", "1")
    assert len(plan) == 6 and all(len(stim) == 2 for _, stim in plan)              # 3 pairs in each of 2 blocks
    blocks = [b for b, _ in plan]
    assert blocks == [blocks[0]] * 3 + [blocks[3]] * 3 and blocks[0] != blocks[3]             # blocks kept together
    out2 = tmp_path / "afc.csv"
    assert main(["study", "compare", str(afc), "--participant", "P1", "--responses", str(out2),
                 "--responder", "scripted:1,2", "--quiet"]) == 0
    rows = _rows(out2)
    assert len(rows) == 6 and all(r["response"] in (r["method"], r["method_b"]) for r in rows)
    assert main(["study", "analyze", str(out2), "--out", str(tmp_path / "an")]) == 0
    assert (tmp_path / "an" / "figure10-2afc.png").exists() and (tmp_path / "an" / "summary.md").exists()


def test_session_file_errors_are_one_line(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('task = "likert"\n[[condition]]\nmethod = "A"\nframes = "x"\nvideo = "y.mp4"\n')
    with pytest.raises(ConfigError, match="exactly one of frames, video, live"):
        load_session(p)
    p.write_text('task = "rank"\n[[condition]]\nmethod = "A"\nframes = "x"\n')
    with pytest.raises(ConfigError, match="field 'task'"):
        load_session(p)
    p.write_text('task = "likert"\n[[condition]]\nmethod = "A"\nframes = "missing"\n')
    assert main(["study", "compare", str(p), "--participant", "P1", "--responses", str(tmp_path / "r.csv"),
                 "--dry-run"]) == 2
    assert not (tmp_path / "r.csv").exists()


def _synthetic_compare(path, effect_likert, prefer_rate, n=20, seed=0):
    """Likert ratings with Ours `effect_likert` points above FovFluid, and 2AFC choices of Ours at
    `prefer_rate` against FovFluid and at 1/2 against HiRes."""
    rng = np.random.default_rng(seed)
    log = ResponseLog(path, COMPARE_COLUMNS)
    base = {"session": "1", "block": "dam", "group": "32k", "started_utc": "", "answered_utc": ""}
    for p in range(n):
        bias = rng.normal(0, 0.8)
        for k, (m, shift) in enumerate((("FovFluid", 0.0), ("Ours", effect_likert), ("HiRes", effect_likert))):
            v = int(np.clip(np.rint(4 + bias + shift + rng.normal(0, 0.5)), 1, 7))
            log.append({**base, "participant": f"P{p}", "task": "likert", "trial": k + 1, "method": m, "method_b": "",
                        "question": "realism", "points": 7, "response": v})
        for k, (a, b, rate) in enumerate((("Ours", "FovFluid", prefer_rate), ("Ours", "HiRes", 0.5))):
            pick = a if rng.random() < rate else b
            log.append({**base, "participant": f"P{p}", "task": "2afc", "trial": k + 1, "method": a, "method_b": b,
                        "question": "preference", "points": 2, "response": pick})


def test_analysis_detects_a_known_preference_and_not_an_equal_one(tmp_path):
    path = tmp_path / "c.csv"
    _synthetic_compare(path, effect_likert=1.5, prefer_rate=0.9)
    res = analyze(read_compare(path), order=["FovFluid", "Ours", "HiRes"])
    tests = {(t["a"], t["b"]): t for t in res["likert"][0]["tests"]}
    assert tests[("FovFluid", "Ours")]["p"] < 0.001 and tests[("FovFluid", "Ours")]["mean_diff"] < 0
    assert tests[("Ours", "HiRes")]["p"] > 0.05
    afc = {(r["a"], r["b"]): r for r in res["afc"]}
    assert afc[("FovFluid", "Ours")]["p"] < 0.05 and afc[("FovFluid", "Ours")]["proportion_a"] < 0.3
    assert afc[("Ours", "HiRes")]["p"] > 0.05
    assert main(["study", "analyze", str(path), "--out", str(tmp_path / "an"), "--order", "FovFluid,Ours,HiRes"]) == 0
    md = (tmp_path / "an" / "summary.md").read_text()
    assert "| FovFluid | Ours |" in md and "***" in md
    assert (tmp_path / "an" / "figure9-likert.png").exists() and (tmp_path / "an" / "figure10-2afc.png").exists()

    rows = _rows(path)
    for k, (field, value) in enumerate((("response", "8"), ("response", "Nobody"), ("task", "rank"))):
        bad = tmp_path / f"bad{k}.csv"
        with open(bad, "w", newline="") as f:
            w = csv.DictWriter(f, COMPARE_COLUMNS)
            w.writeheader()
            w.writerows(rows[:2] + [{**rows[2 if k == 0 else 3], field: value}])
        with pytest.raises(ConfigError, match=f"bad{k}.csv line 4: {field}: expected"):
            read_compare(bad)


def test_window_presenter_headless_smoke(tmp_path):
    """ti.GUI with show_gui=False needs no display: a frame goes up the right way round, letterboxed."""
    w = WindowPresenter(size=(40, 20), visible=False)
    img = np.zeros((10, 10, 3), np.uint8)
    img[0] = 255                                       # top row white
    g = w._fit(img)
    assert g.shape == (40, 20, 3) and g[20, 19].max() == 255 and g[20, 0].max() == 0 and g[0, 10].max() == 0
    w.show(img)
    w.close()
