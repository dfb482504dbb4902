"""One state (issue 33 item 3): save -> load -> 30 frames gives the bits of the run that never
stopped, for every method, vip-tsp on the model clock with particles unsolved; the registry
says what is saved and how each field is reset; the run's --state-every / --resume; an old eval
checkpoint loads as a partial state."""
import hashlib
import json

import numpy as np
import pytest

from vipfluid import Simulation
from vipfluid.cli import main
from vipfluid.config import ConfigError
from vipfluid.state import State

# two threads even under an xdist worker: the bits must not depend on the threads' order
# (vip-tsp's reactions and coarse grids were float atomics, different in every run)
TAICHI_THREADS = 2
FRESH_RUNTIME_PER_TEST = True

# vip-tsp's model clock at 200 ms a frame: tau < 0 from the second frame, particles unsolved
TSP_SLOW_CLOCK = {"clock_c0_ms": 200.0}


def _bits(sim) -> str:
    st = sim.state()
    return hashlib.md5(st["x"].tobytes() + st["v"].tobytes() + st["level"].tobytes()).hexdigest()


def _key(f):
    return (f.particles, f.substeps, f.iterations, f.max_speed, f.splits, f.merges, f.active_fraction, f.tau)


@pytest.mark.slow   # 30-50 s a method: make test-all
@pytest.mark.parametrize("method", ["hires", "lores", "fovfluid", "vip", "vip-tsp"])
def test_save_load_30_frames_gives_the_bits_of_the_run_that_never_stopped(method, tmp_path):
    kw = {"temporal": TSP_SLOW_CLOCK} if method == "vip-tsp" else {}
    sim = Simulation("faucet", n_star=250, method=method, seed=0, **kw)   # an emitter: its phase is state too
    sim.run(8)
    path = sim.get_state().save(tmp_path / "state.npz")
    ran = sim.run(30)
    want = _bits(sim)
    if method == "vip-tsp":
        assert min(f.active_fraction for f in ran) < 0.9      # the unsolved particles were exercised
    sim.set_state(State.load(path))                  # the same object, 30 frames later: everything put back
    again = sim.run(30)
    assert [_key(f) for f in again] == [_key(f) for f in ran]
    assert _bits(sim) == want
    if method in ("hires", "vip-tsp"):               # a fresh Simulation from the file alone
        fresh = Simulation.from_state(path)
        assert fresh.frame == 8
        fresh.run(30)
        assert _bits(fresh) == want


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_the_registry_says_what_is_saved_and_how_each_field_is_reset():
    sim = Simulation("single-dam", n_star=250, method="vip-tsp", seed=0, temporal=TSP_SLOW_CLOCK)
    rows = {d["name"]: d for d in sim.particles.fields.describe()}
    assert not rows["xp"]["saved"] and all(d["saved"] for k, d in rows.items() if k != "xp")
    assert rows["tsp_paused"]["reset"] == 0 and rows["wabs"]["reset"] == 0 and rows["active"]["reset"] == 1
    assert rows["hist_pid"]["reset"] == -1 and rows["x"]["reset"] == "computed"
    sim.run(6)
    n = sim.particles.n
    assert sim.particles.fields["tsp_paused"].field.to_numpy()[:n].any()    # some were unsolved
    st = sim.get_state()
    assert set(st.fields) == {k for k, d in rows.items() if d["saved"]}
    sim.load_state({k: st.fields[k] for k in ("x", "v", "level")}, convert=False)
    # the pause marks were never reset before (pause_splits read them on the first frame)
    for name, d in rows.items():
        if isinstance(d["reset"], (int, float)):
            a = sim.particles.fields[name].field.to_numpy()
            assert np.all(a == d["reset"]), name


def test_a_state_is_refused_by_another_simulation_or_when_partial(tmp_path):
    sim = Simulation("single-dam", n_star=250, method="hires", seed=0)
    sim.run(2)
    st = sim.get_state()
    other = Simulation("single-dam", n_star=300, method="hires", seed=0)
    with pytest.raises(ConfigError, match="state: n_star 250 does not match"):
        other.set_state(st)
    old = tmp_path / "checkpoint.npz"          # an eval checkpoint before state files
    np.savez(old, time=sim.time, frame=sim.frame, x=st.fields["x"], v=st.fields["v"], level=st.fields["level"])
    part = State.load(old)
    assert not part.complete and part.frame == 2 and part.n == sim.particles.n
    with pytest.raises(ConfigError, match="partial state"):
        sim.set_state(part)
    sim.load_state(old, convert=False)               # a conversion reads it
    assert sim.frame == 2 and sim.particles.n == part.n
    (tmp_path / "junk.npz").write_bytes(b"not a state")
    with pytest.raises(ConfigError, match="state: cannot read"):
        State.load(tmp_path / "junk.npz")


@pytest.mark.slow
def test_a_cli_run_resumed_from_its_state_gives_the_frames_of_the_run_that_never_stopped(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    common = ["--frames", "6", "--save-every", "3", "--quiet"]
    assert main(["run", "--scene", "single-dam", "--method", "vip", "--n-star", "250", "--seed", "2",
                 "--state-every", "3", "--out", str(a), *common]) == 0
    assert sorted(p.name for p in (a / "state").iterdir()) == ["frame_00003.npz", "frame_00006.npz"]
    assert main(["run", "--resume", str(a / "state" / "frame_00003.npz"), "--out", str(b), "--frames", "3",
                 "--save-every", "3", "--quiet"]) == 0
    za, zb = np.load(a / "particles" / "frame_00006.npz"), np.load(b / "particles" / "frame_00006.npz")
    assert "h" in za.files                           # every snapshot field of the registry
    for k in za.files:
        np.testing.assert_array_equal(za[k], zb[k])
    man = json.loads((b / "manifest.json").read_text())
    assert man["resumed_from"]["frame"] == 3 and man["config"]["seed"] == 2
    capsys.readouterr()
    assert main(["run", "--resume", str(a / "state" / "frame_00003.npz"), "--method", "hires",
                 "--out", str(tmp_path / "c"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["vipfluid: error: --resume: the state's own configuration is used; drop --method"]
