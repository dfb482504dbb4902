"""A run rebuilt from its manifest's config gives the same bits (issue 14)."""
import json

import numpy as np
import pytest

from vipfluid import Simulation
from vipfluid.cli import main
from vipfluid.config import ConfigError

pytestmark = pytest.mark.slow   # a CLI run rebuilt from its manifest: make test-all


FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)

def test_a_cli_run_rebuilt_from_its_manifest_gives_the_same_bits(tmp_path):
    out = tmp_path / "run"
    rc = main(["run", "--scene", "single-dam", "--method", "vip", "--n-star", "250", "--frames", "6",
               "--save-every", "6", "--out", str(out), "--quiet", "--seed", "3", "--width", "160", "--height", "90",
               "--gaze", "fixed:0.4,0.2,0.3", "--set", "adaptivity.saliency_every=3",
               "--set", "adaptivity.level_hysteresis=0.25", "--set", "solver.xsph_c=0.02"])
    assert rc == 0
    man = json.loads((out / "manifest.json").read_text())
    cfg = man["config"]
    assert cfg["adaptivity"]["saliency_every"] == 3 and cfg["view_size"] == [160, 90]
    sim = Simulation.from_config(cfg)
    assert json.loads(json.dumps(sim.describe())) == cfg
    for _ in range(6):
        sim.step()
    z = np.load(out / "particles" / "frame_00006.npz")
    st = sim.state()
    for k in ("x", "v", "level", "pid"):
        np.testing.assert_array_equal(st[k], z[k])


def test_a_config_without_a_required_field_is_refused_in_one_line():
    with pytest.raises(ConfigError, match="config: missing field 'n_star'"):
        Simulation.from_config({"scene": {}, "method": "vip"})
