"""The compared conditions (§5.2) as presets of one pipeline.

* ``lores``: every particle at the coarsest level (n* particles);
* ``hires``: every particle at the finest level (2^(N-1) n*), the reference;
* ``fovfluid``: our re-implementation of FovFluid (ref. [42]): two levels, finest inside the
  fovea, coarsest outside, a transition band; eccentricity only;
* ``vip``: the full saliency model (Eq. 1-9) driving split and merge (Alg. 1-2);
* ``vip-tsp``: ``vip`` with the temporal acceleration (Eq. 11-14, Alg. 3): when the PTPE
  tolerance tau < 0 only a sampled set of particles is solved, the rest follow coarse grids.
"""
from __future__ import annotations

from dataclasses import dataclass

from .config import ConfigError


@dataclass(frozen=True)
class Method:
    name: str
    description: str
    policy: str  # "finest" | "coarsest" | "fovfluid" | "vip"
    temporal: bool = False  # Alg. 3 temporal acceleration (vip-tsp)

    @property
    def adaptive(self) -> bool:
        return self.policy in ("fovfluid", "vip")

    def initial_level(self, n_levels: int) -> int:
        # adaptive methods start from the baseline: n* coarse particles, refined where it matters
        return 0 if self.policy == "finest" else n_levels - 1

    def emit_level(self, n_levels: int) -> int:
        return self.initial_level(n_levels)

    def level_range(self, n_levels: int) -> tuple[int, int]:
        if self.adaptive:
            return 0, n_levels - 1
        l = self.initial_level(n_levels)
        return l, l


METHODS: dict[str, Method] = {
    "lores": Method("lores", "PBF, every particle at the coarsest level (n* particles)", "coarsest"),
    "hires": Method("hires", "PBF, every particle at the finest level (2^(N-1) n* particles), the reference", "finest"),
    "fovfluid": Method("fovfluid", "FovFluid [42]: finest in the fovea, coarsest outside, eccentricity only", "fovfluid"),
    "vip": Method("vip", "ViP-Fluid: spatio-temporal saliency (Eq. 1-9) drives split/merge (Alg. 1-2)", "vip"),
    "vip-tsp": Method("vip-tsp", "ViP-Fluid with the PTPE-guided temporal acceleration (Eq. 11-14, Alg. 3)", "vip",
                      temporal=True),
}


def get_method(name: str) -> Method:
    try:
        return METHODS[name]
    except KeyError:
        raise ConfigError(f"method: unknown method {name!r}; expected one of {', '.join(METHODS)}") from None
