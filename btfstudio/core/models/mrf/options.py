"""The options of the probabilistic (MRF) BTF models ``btfstudio fit car2d|car3d|gmrf`` (the Models panel,
:func:`btfstudio.core.models.mrf.model.fit_btf_model`): one definition each, see :mod:`btfstudio.core.options`."""
from __future__ import annotations

from dataclasses import dataclass

from ...options import option

__all__ = ["MRFOptions", "MRFRunOptions", "RELIGHT", "DOMAINS", "MATCHES", "STRUCTURE_MODES", "GMRF_METHODS",
           "DEFAULT_ORDERS"]

#: Range-map filters used at synthesis.
RELIGHT = ("bump", "displacement", "none")
#: The domain the MRF models (:mod:`.marginals`).
DOMAINS = ("linear", "log")
#: Marginal matching after synthesis (:mod:`.marginals`).
MATCHES = ("none", "final", "levels")
#: The structure check of the fit (:func:`.subspace.fit_subspace`).
STRUCTURE_MODES = ("off", "check", "fallback")
#: GMRF estimators (:func:`.gmrf.fit_gmrf`).
GMRF_METHODS = ("ml", "ls")
#: Candidate CAR orders: hierarchical causal neighbourhoods up to η = 22 (radius √13).
DEFAULT_ORDERS = tuple(range(1, 9))


@dataclass(frozen=True)
class MRFOptions:
    """Pyramid, neighbourhoods and range-map tiles of the probabilistic BTF model (thesis 7.3, 7.4)."""

    n_levels: int | str = option("auto", "Gaussian-Laplacian pyramid levels (thesis 7.3.4), or 'auto' from the "
                                         "texture's correlation length", flag="--levels", kind="auto_int")
    orders: tuple = option(DEFAULT_ORDERS, "candidate causal neighbourhood orders for CAR, chosen by D_j among the "
                                           "stable ones (order 3 = 6 pixels, order 8 = 22)", kind="ints")
    psis: tuple = option((1.0,), "candidate forgetting factors for CAR", kind="floats")
    gmrf_radius: int = option(3, "GMRF candidate lag radius")
    gmrf_method: str = option("ml", "GMRF estimate: constrained exact likelihood (ml, always a valid GMRF) or "
                                    "the thesis's pseudo-likelihood (ls, shrunk to validity)", choices=GMRF_METHODS)
    match: str = option("levels", "marginal histogram matching after synthesis: every pyramid plane and the "
                                  "colour channels (levels), the colour channels only (final), none", choices=MATCHES)
    domain: str = option("linear", "domain the MRF models (log: log(x + 1% of the mean))", choices=DOMAINS)
    structure: str = option("fallback", "check each subspace's spectral peaks and orientation (check); also tile "
                                        "a subspace no MRF reproduces (fallback)", choices=STRUCTURE_MODES)
    relight: str = option("bump", "range-map filter used at synthesis", choices=RELIGHT)
    range_tile: int = option(64, "stored range-map tile size")
    range_tiles: int = option(4, "stored range-map tiles", cli=False)
    tiling_method: str = option("dp", "minimum-error cut of the range-map tiles (thesis 8.3.1)", choices=("dp", "oscillating"),
                                cli=False)
    relight_strength: float = option(1.0, "strength of the range-map filter", cli=False)
    seed: int = option(0, "seed of every random step")


@dataclass(frozen=True)
class MRFRunOptions:
    """Which kind each subspace gets and which stored inputs the fit uses (not settings of the model; the
    inputs are recorded in it, ``attrs["inputs"]``)."""

    kinds: tuple | None = option(None, "comma-separated kind per subspace, overriding the fitted kind "
                                       "(e.g. car2d,gmrf,car2d)", kind="strs")
    segmentation_version: int | None = option(None, "the stored segmentation version the subspaces come from "
                                                    "(default: the latest reviewed one, else the latest)",
                                              kind="int", metavar="N")
    range_map_version: int | None = option(None, "the stored range map version the model relights with "
                                                 "(default: the latest)", kind="int", metavar="N")
