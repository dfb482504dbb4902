"""The saliency model evaluated once on a simulation's current state (for the evaluation's
reference saliency and the figures). The per-frame saliency of a run lives in
``Simulation._targets``: it keeps its model (and its running normalisation) between frames."""
from __future__ import annotations

from .config import SaliencyConfig
from .model import SaliencyModel


def saliency_of_state(sim, gaze_sample, config: SaliencyConfig | None = None, width: int | None = None,
                      height: int | None = None):
    """A fresh :class:`SaliencyModel` (``config``, default the paper's) computed on ``sim``'s
    particles and densities, with a G-buffer of ``width`` x ``height`` (default the run's view)
    drawn now from the scene camera. Returns (model, G-buffer renderer, camera): the model's
    fields hold s, F, f_a, ... for the live particles, the renderer's ``gbuffer.particle_id``
    maps pixels to particles."""
    from ..render.scene_view import camera_for, renderer_for
    N = sim.cfg.n_levels
    w, h = int(width or sim.view_size[0]), int(height or sim.view_size[1])
    cam = camera_for(sim.scene, w, h)
    gb = renderer_for(sim.scene, "normal", False, w, h, N, share_buffers=False, gbuffer_only=True)
    p, n = sim.particles, sim.particles.n
    gb.render_fields(p.x, p.r, n=n, level=p.level)
    model = SaliencyModel(config or SaliencyConfig(n_levels=N), sim.capacity, sim.scene.domain.min,
                          sim.scene.domain.max, sim.table)
    model.set_level_range(0, N - 1)
    model.compute(p, n, sim.solver.rho, gb.gbuffer, cam, gaze_sample)
    return model, gb, cam
