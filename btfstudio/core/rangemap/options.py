"""The options of the range-map step (``btfstudio rangemap``, the Range maps panel,
:func:`btfstudio.core.rangemap.range_map_from_dataset` and :func:`~btfstudio.core.rangemap.sfs_from_dataset`):
one definition each, see :mod:`btfstudio.core.options`."""
from __future__ import annotations

from dataclasses import dataclass

from ..options import option

__all__ = ["RangeMapOptions", "METHODS", "FC_KERNELS"]

#: The normal integrators of :func:`btfstudio.core.rangemap.integrate.integrate`.
METHODS = ("dct", "fc", "local")

#: Derivative models of the Frankot-Chellappa integrator.
FC_KERNELS = ("spectral", "central")


@dataclass(frozen=True)
class RangeMapOptions:
    """Which view and lights, photometric stereo (thesis 5.2.3), integration and shape from shading (Alg. 2)."""

    view: tuple | int = option((0.0, 0.0), "view direction θ,φ in degrees (nearest sampled)", kind="angles",
                               metavar="θ,φ")
    method: str = option("dct", "integration: dct (Poisson, Neumann), fc (Frankot-Chellappa), local (four scans)",
                         choices=METHODS)
    fc_kernel: str = option("spectral", "derivative model of --method fc: spectral (iω) or central differences",
                            choices=FC_KERNELS)
    robust: bool = option(False, "reject shadowed and specular readings per pixel (recommended on real or glossy "
                                 "data)")
    lights: tuple | None = option(None, "light indices to use (default: all written)", kind="ints")
    max_theta: float | None = option(None, "leave out lights beyond this θ (degrees)", kind="float")
    saturation: float | str | None = option("auto", "readings at or above this are clipped and unused ('auto', "
                                                    "'none' or a number)", kind="auto_none_float")
    iterations: int = option(6, "robust reweighting passes")
    mask: str | object = option("dataset", "pixels solved, integrated and compared: 'dataset' (default: the dataset's "
                                           "stored mask, if any), 'none' (every pixel) or a mask file (image, "
                                           "non-zero inside, or .npy); in core also a bool (H, W) array")
    lam: float = option(0.5, "λ of shape from shading (eq. 5.6): larger = smaller steps")
    sfs_max_iter: int = option(500, "iterations of shape from shading", cli=False)
