"""`vipfluid eval --merge`: an evaluation spread over machines or sessions, each running some of
the (scene, n*, seed) groups, merged through the small group files that scripts/publish_eval.py
commits (eval/groups.py). A module of its own so pytest-xdist runs it beside test_eval.py."""
import json
import shutil

import pytest

from vipfluid.config import ConfigError
from vipfluid.eval import eval_config
from vipfluid.eval.groups import merge as merge_groups
from vipfluid.eval.harness import run_eval
from vipfluid.eval.layout import job_dir
from vipfluid.eval.publish import main as publish

pytestmark = pytest.mark.slow   # eval --merge (several eval runs): make test-all

KW = dict(n_stars=[200], methods=["hires", "lores"], frames=6, checkpoint=3, compare_after=2, width=64, height=36,
          figure_every=3)


def _rows(d, table):
    return {r["method"]: r for r in json.loads((d / f"{table}.json").read_text())["rows"]}


def test_merged_groups_join_the_tables_and_are_not_run_again(tmp_path, capsys):
    a, b, c, pub = (tmp_path / x for x in ("a", "b", "c", "pub"))
    run_eval(eval_config("quick", seeds=[0], **KW), a, progress=False)          # machine 1: seed 0
    ga = json.loads((a / "runs" / "single-dam@200" / "seed0" / "group.json").read_text())
    assert ga["source"] == "local" and set(ga["table1"]) == {"hires", "lores"} and ga["runs"]["lores"]["run_s"] > 0
    assert publish(["--src", str(a), "--dst", str(pub)]) == 0
    assert (pub / "groups" / "single-dam@200" / "seed0.json").exists()
    assert "| single-dam@200 | 0 |" in (pub / "runs.md").read_text()
    # machine 2: seeds 0 and 1, seed 0 merged from the published directory: only seed 1 runs
    s = run_eval(eval_config("quick", seeds=[0, 1], **KW), b, progress=False, merge=[pub])
    assert s["merged"] == ["single-dam@200 seed 0"] and not s["missing"]
    assert not job_dir(b, "single-dam", 200, 0, "hires").exists()
    assert (job_dir(b, "single-dam", 200, 1, "lores") / "result.json").exists()
    g1 = json.loads((b / "runs" / "single-dam@200" / "seed1" / "group.json").read_text())
    t1, t2 = _rows(b, "table1"), _rows(b, "table2")
    for m in ("hires", "lores"):
        assert t1[m]["n_seeds"] == 2 and t1[m]["seeds"] == [0, 1]
        for t, key, tab in ((t1, "psnr_overall", "table1"), (t1, "flip_salient", "table1"), (t2, "ms_model", "table2")):
            if m == "hires" and key == "psnr_overall":
                continue                                     # capped for HiRes against itself
            want = (ga[tab][m][key] + g1[tab][m][key]) / 2
            assert t[m][key] == pytest.approx(want, rel=1e-12), (m, key)
    assert "**Merged:** 1 group(s)" in (b / "report.md").read_text()
    # a third place with no runs at all: the same tables bit for bit, and the merged figures
    assert publish(["--src", str(b), "--dst", str(pub)]) == 0
    s = run_eval(eval_config("quick", seeds=[0, 1], **KW), c, progress=False, merge=[pub])
    assert sorted(s["merged"]) == ["single-dam@200 seed 0", "single-dam@200 seed 1"]
    assert not list((c / "runs").glob("*/*/hires"))
    for table in ("table1", "table2"):
        assert _rows(c, table) == _rows(b, table), table
    report = (c / "report.md").read_text()
    for name in ("series.png", "figure7.jpg", "figure8.jpg", "figure6.png"):
        assert f"figures/single-dam@200-{name}" in report and (c / "figures" / f"single-dam@200-{name}").exists()
    # --report into a new directory with --merge: the merged groups' tables, nothing run, the
    # configuration's other groups said to be unfinished (publishing part of an evaluation)
    d = tmp_path / "d"
    s = run_eval(eval_config("quick", seeds=[0, 1, 2], **KW), d, progress=False, report_only=True, merge=[pub, b])
    assert sorted(s["merged"]) == ["single-dam@200 seed 0", "single-dam@200 seed 1"]
    assert any("seed 2" in m for m in s["missing"]) and not list((d / "runs").glob("*/seed2/*/result.json"))
    assert "; 0 run(s) computed in this invocation" in (d / "report.md").read_text()      # merged, none run
    for table in ("table1", "table2"):
        assert _rows(d, table) == _rows(b, table), table
    with pytest.raises(ConfigError, match="holds no evaluation"):
        run_eval(eval_config("quick", seeds=[0], **KW), tmp_path / "e", progress=False, report_only=True)
    took = merge_groups(eval_config("quick", seeds=[0, 1], **KW), tmp_path / "f", [pub, b], lambda *g: False)
    assert sorted(took) == ["single-dam@200 seed 0", "single-dam@200 seed 1"]          # in both: taken once
    # republishing what the destination holds already rewrites none of its group files or figures
    kept = {q: q.read_bytes() for d in ("groups", "figures") for q in (pub / d).rglob("*") if q.is_file()}
    assert publish(["--src", str(c), "--dst", str(pub)]) == 0
    assert {q: q.read_bytes() for q in kept} == kept
    # publishing a source that lacks a group the destination holds is refused (nothing is lost)
    before = (pub / "runs.md").read_text()
    with pytest.raises(SystemExit) as e:
        publish(["--src", str(a), "--dst", str(pub)])
    assert e.value.code == 2 and "single-dam@200/seed1" in capsys.readouterr().err
    assert (pub / "runs.md").read_text() == before
    # an earlier evaluation to count the claims beside that has no tables: refused before writing
    with pytest.raises(SystemExit) as e:
        publish(["--src", str(c), "--dst", str(pub), "--previous", str(tmp_path / "none")])
    assert e.value.code == 2 and "--previous:" in capsys.readouterr().err
    assert (pub / "runs.md").read_text() == before
    # a merged group whose runs were on two machines (another boot id): no wall-clock speed-up
    # for its seed, so none over the seeds; the model clock's stays (docs/decisions/eval-one-machine.md)
    two = tmp_path / "two"
    shutil.copytree(pub, two)
    p = two / "groups" / "single-dam@200" / "seed1.json"
    g = json.loads(p.read_text())
    g["runs"]["lores"]["boot_id"] = "another-boot"
    p.write_text(json.dumps(g))
    run_eval(eval_config("quick", seeds=[0, 1], **KW), tmp_path / "g", progress=False, report_only=True, merge=[two])
    t2 = _rows(tmp_path / "g", "table2")
    assert t2["lores"]["speedup_wall"] is None and t2["lores"]["speedup_model"] == _rows(c, "table2")["lores"]["speedup_model"]
    assert "No wall-clock speed-up for single-dam@200 seed 1" in (tmp_path / "g" / "table2.md").read_text()
    assert "(2 machines)" in publish_runs_md(two)



def test_merge_refuses_another_configuration_and_broken_files(tmp_path):
    pub = tmp_path / "pub"
    g = pub / "groups" / "single-dam@200" / "seed0.json"
    g.parent.mkdir(parents=True)
    from vipfluid.eval.groups import GROUP_VERSION, runs_identity
    cfg = eval_config("quick", seeds=[0], **KW)
    ident = runs_identity(cfg) | {"width": 80}
    g.write_text(json.dumps({"group_version": GROUP_VERSION, "scene": "single-dam", "n_star": 200, "seed": 0,
                             "identity": ident, "table1": {}, "table2": {}}))
    out, empty = tmp_path / "e", tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ConfigError, match=r"'width' differs \(80 there, 64 here\)"):
        run_eval(cfg, out, progress=False, merge=[pub])
    g.write_text("{not json")
    with pytest.raises(ConfigError, match="seed0.json is not valid JSON"):
        run_eval(cfg, out, progress=False, merge=[pub])
    g.write_text(json.dumps({"scene": "single-dam"}))
    with pytest.raises(ConfigError, match="field 'group_version' is missing"):
        run_eval(cfg, out, progress=False, merge=[pub])
    with pytest.raises(ConfigError, match="holds no group files"):
        run_eval(cfg, out, progress=False, merge=[empty])
    assert not (out / "runs").exists()                    # nothing ran, nothing half-written


def test_a_group_is_reported_as_soon_as_it_finishes(tmp_path, monkeypatch):
    """An evaluation that stops in its second group (here a failure; a session's end alike) has
    already written the first group's file and a report with it: it can be published."""
    from vipfluid.eval import executors
    real = executors.run_job

    def run_job(cfg, out, scene, n_star, seed, method, threads=None):
        if seed == 1:
            assert (out / "runs" / "single-dam@200" / "seed0" / "group.json").exists()
            raise executors.EvalError("single-dam@200 seed 1 hires failed (exit 1): stopped here")
        return real(cfg, out, scene, n_star, seed, method, threads=threads)

    monkeypatch.setattr(executors, "run_job", run_job)
    out = tmp_path / "e"
    with pytest.raises(executors.EvalError, match="stopped here"):
        run_eval(eval_config("quick", seeds=[0, 1], **KW), out, progress=False)
    assert json.loads((out / "runs" / "single-dam@200" / "seed0" / "group.json").read_text())["seed"] == 0
    assert _rows(out, "table1")["lores"]["seeds"] == [0]
    assert "single-dam@200 seed 1" in (out / "report.md").read_text()
    assert publish(["--src", str(out), "--dst", str(tmp_path / "pub")]) == 0


def publish_runs_md(pub):
    from vipfluid.eval.groups import find_groups
    from vipfluid.eval.publish import runs_table
    return runs_table([g for _, g in find_groups(pub)])
