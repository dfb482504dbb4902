"""`vipfluid eval --executor dask`: the same tables as the local executor (issue 16), in a module
of its own so that pytest-xdist can run it beside the quick-preset evaluation of test_eval.py."""
import json
import time

import pytest

from vipfluid.eval import eval_config
from vipfluid.eval.harness import run_eval
from vipfluid.eval.layout import job_dir

pytestmark = pytest.mark.slow   # the Dask executor (a local cluster): make test-all


def test_dask_executor_gives_the_local_tables(tmp_path):
    """A reduced evaluation (one scene, n* = 200, 6 frames, 64x36 px, HiRes and LoRes, seed 1) on a
    2-worker Dask LocalCluster: the same Table 1 and model-clock rows of Table 2 as the local
    executor, bit for bit. The Dask run also holds a half-written job (redone) and a scene whose
    HiRes fails: one line, its LoRes not started, the other runs kept for the report."""
    pytest.importorskip("distributed", reason="dask is in the test extra; install .[test]")
    from vipfluid.eval.harness import EvalError
    kw = dict(n_stars=[200], methods=["hires", "lores"], frames=6, checkpoint=3, compare_after=2, width=64, height=36,
              figure_every=3, seeds=[1])
    t0 = time.perf_counter()
    run_eval(eval_config("quick", **kw), tmp_path / "local", progress=False)
    t_local = time.perf_counter() - t0
    dcfg = eval_config("quick", scenes=["single-dam", "no-such-scene"], **kw)
    half = job_dir(tmp_path / "dask", "single-dam", 200, 1, "lores")
    (tmp_path / "dask").mkdir()
    from vipfluid.eval.harness import prepare
    prepare(dcfg, tmp_path / "dask", force=False)
    half.mkdir(parents=True)
    (half / "frames.npy").write_bytes(b"half")                       # an interrupted job: no result.json
    with pytest.raises(EvalError) as err:
        run_eval(dcfg, tmp_path / "dask", progress=False, executor="dask", workers=2)
    msg = str(err.value)
    assert "no-such-scene@200 seed 1 hires failed" in msg and "\n" not in msg and "1 more job(s) not finished" in msg
    assert not job_dir(tmp_path / "dask", "no-such-scene", 200, 1, "lores").exists()   # waited for its HiRes
    assert not (half / "frames.npy").exists() and (half / "result.json").exists()
    s = run_eval(dcfg, tmp_path / "dask", report_only=True)
    assert s["missing"] == ["no-such-scene@200 seed 1"]
    res = json.loads((half / "result.json").read_text())
    assert res["seed"] == 1 and res["config"]["seed"] == 1              # the job ran with its seed
    for table, same in (("table1", lambda k: True), ("table2", lambda k: "_wall" not in k)):
        a, b = (json.loads((tmp_path / d / f"{table}.json").read_text())["rows"] for d in ("local", "dask"))
        assert [r["method"] for r in a] == [r["method"] for r in b] == ["lores", "hires"]
        for ra, rb in zip(a, b, strict=True):
            assert {k: v for k, v in ra.items() if same(k)} == {k: v for k, v in rb.items() if same(k)}, table
    print(f"local executor {t_local:.1f} s, whole test {time.perf_counter() - t0:.1f} s")
