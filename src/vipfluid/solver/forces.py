"""Non-pressure forces of the velocity pass, each its own piece (SPlisHSPlasH's pluggable
``NonPressureForceBase``): XSPH viscosity, vorticity confinement (Alg. 1 l. 22) and the wall
friction. The solver composes them (``PBFSolver.forces``) in its one velocity pass, after the
density projection; the pass walks each particle's neighbour list once and hands every pair to
every force (docs/architecture.md, "Add a non-pressure force").

A force declares

- ``acc``: the per-particle sums it collects over the pair walk (name -> Taichi type; the names
  are shared by all forces of a solver, so prefix them with the force's), zeroed per particle;
- ``params``: the :class:`~vipfluid.config.SolverConfig` fields it reads, copied to its
  ``param`` field before every substep (``update``), so a changed configuration needs no compile;

and implements, as ``ti.func``\\ s, any of

- ``pair(i, pr, ret)``: one neighbour j of particle i; ``pr`` holds the pair's geometry
  (``j, d = x_i - x_j, r2, w = W(x_ij, h_ij), gw = ∇_i W, mj, vij = v_j - v_i``), ``ret`` the
  particle's values (``xi, vi, hi, ihi, mi, dt, rho0``) and every force's sums;
- ``finish(i, ret)``: after the walk; adds an acceleration to ``ret.a`` (m/s^2, times dt) or a
  velocity change to ``ret.dv`` (m/s);
- ``correct(i, ret, v) -> v``: a filter of the new velocity (the wall friction's implicit drag).

The new velocity is ``v_i + dt (a - f_scorr / ρ0) + dv``, then each force's ``correct`` in order.
Forces see the velocities of the projection (``v = (x* - x)/dt``) and write none: the pass is a
Jacobi step, so the order of the forces does not change the result but for ``correct``.
"""

import numpy as np
import taichi as ti

vec3 = ti.types.vector(3, ti.f32)


@ti.data_oriented
class NonPressureForce:
    """A non-pressure force of the velocity pass; the base class does nothing (a no-op force)."""

    name = "none"
    acc: dict = {}
    params: tuple = ()

    def __init__(self, solver):
        self.s = solver
        self.param = ti.field(ti.f32, max(len(self.params), 1))
        self._last = None

    def values(self, cfg) -> list[float]:
        """This force's parameters now (the ``params`` fields of ``cfg``)."""
        return [float(getattr(cfg, k)) for k in self.params]

    def update(self, cfg) -> None:
        """Copy the parameters to the ``param`` field where they changed (before a substep)."""
        v = self.values(cfg)
        if v != self._last:
            self.param.from_numpy(np.asarray(v or [0.0], np.float32))
            self._last = v

    @ti.func
    def pair(self, i, pr: ti.template(), ret: ti.template()):
        pass

    @ti.func
    def finish(self, i, ret: ti.template()):
        pass

    @ti.func
    def correct(self, i, ret: ti.template(), v):
        return v


@ti.data_oriented
class XSPH(NonPressureForce):
    """XSPH viscosity (Schechter & Bridson 2012; Macklin & Müller 2013 Eq. 17) with symmetric
    weights, Δv_i = Σ_j ½(e_i + e_j) (m_j/ρ0) W_ij (v_j - v_i), so that Σ m_i Δv_i = 0. e_i is the
    particle's blend this substep (``solver.xsph_e``: c + the event boost, per substep or as a
    rate per dt_ref, docs/decisions/solver-timestep.md), set by the solver's velocity update."""

    name = "xsph"
    acc = {"xsph_dv": vec3}

    @ti.func
    def pair(self, i, pr: ti.template(), ret: ti.template()):
        ret.xsph_dv += (0.5 * (self.s.xsph_e[i] + self.s.xsph_e[pr.j])) * (pr.mj / ret.rho0) * pr.w * pr.vij

    @ti.func
    def finish(self, i, ret: ti.template()):
        ret.dv += ret.xsph_dv


@ti.data_oriented
class VorticityConfinement(NonPressureForce):
    """Vorticity confinement (Fedkiw et al. 2001; Macklin & Müller 2013 Eq. 15-16): ω_i =
    Σ_j (m_j/ρ_j) ∇_i W_ij × (v_j - v_i) = ∇ × v (Eq. 15's v_ij × ∇_{p_j} W_ij), f_i = ε (N × ω_i), N = η/|η|, η = ∇|ω|. η uses the
    neighbours' |ω| of the previous substep (``solver.wabs``), which saves a second walk
    (benchmarks/NOTES.md); ω goes to ``solver.omega`` for the next one."""

    name = "vorticity"
    acc = {"vort_w": vec3, "vort_eta": vec3}
    params = ("vorticity_epsilon",)

    @ti.func
    def pair(self, i, pr: ti.template(), ret: ti.template()):
        vol = pr.mj / self.s.rho[pr.j]
        ret.vort_w += vol * pr.gw.cross(pr.vij)      # ∇_i W × v_ij: the curl (docs/decisions/vorticity-sign.md)
        ret.vort_eta += vol * (self.s.wabs[pr.j] - self.s.wabs[i]) * pr.gw

    @ti.func
    def finish(self, i, ret: ti.template()):
        self.s.omega[i] = ret.vort_w
        eps_v = self.param[0]
        en = ret.vort_eta.norm()
        f = ti.Vector([0.0, 0.0, 0.0])
        if eps_v > 0.0 and en > 1e-9:
            f = eps_v * (ret.vort_eta / en).cross(ret.vort_w)
        ret.a += f


@ti.data_oriented
class WallFriction(NonPressureForce):
    """Friction at the solid walls: a particle within its support of a wall has its tangential
    velocity relative to the wall drawn down implicitly, v_t /= 1 + k dt (k = ``wall_friction``,
    1/s; ``Boundary.friction``, docs/decisions/wall-friction.md); the bed, whose normal is against
    gravity, is where it matters."""

    name = "wall_friction"
    params = ("wall_friction", "wall_friction_layer")

    def values(self, cfg) -> list[float]:
        return [float(cfg.wall_friction), 1.0 if cfg.wall_friction_layer == "level" else 0.0]

    @ti.func
    def correct(self, i, ret: ti.template(), v):
        k = self.param[0]
        out = v
        if k > 0.0:
            if self.param[1] > 0.0 and ret.hi != ret.h0:
                # "level": the layer within h_i of the floor is h_i/h_0 times level 0's, so its
                # rate is h_0/h_i of k: the same drag per unit of floor at every level
                k *= ret.h0 / ret.hi
            out = self.s.b.friction(ret.xi, v, ret.hi, k * ret.dt, ret.ghat, ret.n_planes, ret.n_boxes)
        return out


DEFAULT_FORCES = (XSPH, VorticityConfinement, WallFriction)

__all__ = ["DEFAULT_FORCES", "NonPressureForce", "VorticityConfinement", "WallFriction", "XSPH", "vec3"]
