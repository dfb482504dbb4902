"""Visual-perception saliency of particles (paper Sec. 3.2, Eq. 1-9).

:class:`SaliencyModel` computes, per particle, the visual acuity feature f_a (Eq. 3-4), the
manifold feature f_m (Eq. 5), the temporal feature f_T (Eq. 6-8), their combination F (Eq. 1-2),
the saliency s in [0, 1] and the target level l (Eq. 9), as Taichi kernels
(:mod:`.kernels`); :mod:`.terms` holds the numpy twins. Importing this package imports Taichi
but does not initialise it.
"""
from __future__ import annotations

from .config import SaliencyConfig
from .model import SaliencyModel
from .of_state import saliency_of_state

__all__ = ["SaliencyConfig", "SaliencyModel", "saliency_of_state"]
