"""The "How to add ..." recipes of docs/architecture.md, each followed on a toy so that the recipe
cannot rot: a method (a Method in METHODS, run by a Simulation), a scene (a TOML file run by
--scene), a saliency term (the places the recipe names exist, with the signatures it describes);
the non-pressure force's recipe is tests/test_forces.py::test_recipe_a_force_added_to_the_velocity_pass."""
import inspect
import re
from pathlib import Path

import numpy as np
import pytest

from vipfluid import Simulation

ROOT = Path(__file__).resolve().parents[1]
ARCH = (ROOT / "docs" / "architecture.md").read_text()


def _recipe(title: str) -> str:
    m = re.search(r"\*\*" + re.escape(title) + r"\*\*(.*?)(?=\n\*\*A |\Z)", ARCH, re.S)
    assert m, f"docs/architecture.md has no recipe {title!r}"
    return m.group(1)


@pytest.mark.slow
def test_recipe_a_method(monkeypatch):
    from vipfluid import methods
    from vipfluid.methods import Method
    from vipfluid.metrics import tables
    text = _recipe("A method.")
    for name in ("METHODS", "methods.py", "Simulation._targets", "DISPLAY_NAMES", "METHOD_ORDER", "metrics/tables.py",
                 "tests/test_methods.py"):
        assert name in text, name
    assert hasattr(tables, "DISPLAY_NAMES") and hasattr(tables, "METHOD_ORDER")
    toy = Method("toy-coarse", "a toy: vip's saliency, every particle held coarse by its level range", "vip")
    monkeypatch.setitem(methods.METHODS, toy.name, toy)
    sim = Simulation("single-dam", n_star=100, method="toy-coarse", seed=0)
    m0 = sim.solver.total_mass()
    sim.run(3)
    assert sim.method.name == "toy-coarse" and sim.method.adaptive
    assert abs(sim.solver.total_mass() - m0) <= 1e-6 * m0
    assert sim.outside_domain() == 0


@pytest.mark.slow
def test_recipe_a_scene(tmp_path):
    text = _recipe("A scene.")
    for name in ("[domain]", "[fluid]", "[[fluid.blocks]]", "[camera]", "scenes/schema.py", "--scene", "tests/test_scenes.py"):
        assert name in text, name
    toml = tmp_path / "toy.toml"
    toml.write_text('name = "toy"\ndescription = "a toy cube of water in a small box"\n\n'
                    '[domain]\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, 1.0, 1.0]\n\n'
                    '[fluid]\nrest_density = 1000.0\n[[fluid.blocks]]\nmin = [0.0, 0.0, 0.0]\nmax = [0.4, 0.5, 0.4]\n\n'
                    '[camera]\neye = [0.5, 0.8, 2.5]\nlook_at = [0.5, 0.3, 0.5]\nfov_y_deg = 50.0\n')
    sim = Simulation(str(toml), n_star=200, method="hires", seed=0)
    m0 = sim.solver.total_mass()
    sim.run(3)
    st = sim.state()
    assert np.isfinite(st["v"]).all() and sim.outside_domain() == 0
    assert abs(sim.solver.total_mass() - m0) <= 1e-6 * m0


def test_recipe_a_saliency_term_names_real_places():
    from vipfluid.saliency import kernels, model, terms
    from vipfluid.saliency.config import SaliencyConfig
    text = _recipe("A saliency term.")
    for name in ("saliency/terms.py", "saliency/kernels.py", "SaliencyConfig", "SaliencyModel.compute", "_combine",
                 "tests/test_saliency.py"):
        assert name in text, name
    assert "temporal_raw" in dir(terms) and hasattr(kernels, "_kernel_temporal")
    assert hasattr(model.SaliencyModel, "_combine") and "gbuffer" in inspect.signature(model.SaliencyModel.compute).parameters
    assert SaliencyConfig.model_fields


def test_recipe_a_non_pressure_force_is_documented():
    text = _recipe("A non-pressure force.")
    for name in ("solver/forces.py", "NonPressureForce", "acc", "params", "pair", "finish", "correct", "add_force",
                 "tests/test_forces.py"):
        assert name in text, name
