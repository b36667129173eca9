"""The options of the probabilistic (MRF) BTF models ``btfstudio fit car2d|car3d|gmrf`` (the Models panel,
:func:`btfstudio.core.models.mrf.model.fit_btf_model`): one definition each, see :mod:`btfstudio.core.options`."""
from __future__ import annotations

from dataclasses import dataclass

from ...options import option

__all__ = ["MRFOptions", "MRFRunOptions", "RELIGHT"]

#: Range-map filters used at synthesis.
RELIGHT = ("bump", "displacement", "none")


@dataclass(frozen=True)
class MRFOptions:
    """Pyramid, neighbourhoods and range-map tiles of the probabilistic BTF model (thesis 7.3, 7.4)."""

    n_levels: int = option(3, "Gaussian-Laplacian pyramid levels (thesis 7.3.4)", flag="--levels")
    orders: tuple = option((1, 2, 3), "candidate causal neighbourhood orders for CAR, chosen by D_j (order 3 = 6 "
                                      "pixels)", kind="ints")
    psis: tuple = option((1.0,), "candidate forgetting factors for CAR", kind="floats")
    gmrf_radius: int = option(3, "GMRF candidate lag radius")
    relight: str = option("bump", "range-map filter used at synthesis", choices=RELIGHT)
    range_tile: int = option(64, "stored range-map tile size")
    range_tiles: int = option(4, "stored range-map tiles", cli=False)
    tiling_method: str = option("dp", "minimum-error cut of the range-map tiles (thesis 8.3.1)", choices=("dp", "oscillating"),
                                cli=False)
    relight_strength: float = option(1.0, "strength of the range-map filter", cli=False)
    seed: int = option(0, "seed of every random step")


@dataclass(frozen=True)
class MRFRunOptions:
    """Which kind each subspace gets (not a setting of the model)."""

    kinds: tuple | None = option(None, "comma-separated kind per subspace, overriding the fitted kind "
                                       "(e.g. car2d,gmrf,car2d)", kind="strs")
