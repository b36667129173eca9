"""The options of the reflectance fits ``btfstudio fit lm|plm|plmc`` (the Models panel,
:func:`btfstudio.core.models.reflectance.fitting.fit_model`): one definition each, see
:mod:`btfstudio.core.options`. :class:`LMOptions` ⊂ :class:`PLMOptions` ⊂ :class:`PLMCOptions`: each kind adds
its own settings to the one it extends."""
from __future__ import annotations

from dataclasses import dataclass

from ...options import option
from .choices import DOMAINS, MAPPINGS

__all__ = ["LMOptions", "PLMOptions", "PLMCOptions", "ReflectanceRunOptions", "OPTIONS", "START_MODES"]

#: Start strategies of the Levenberg-Marquardt fits.
START_MODES = ("fixed", "median", "peak", "peak+median")


@dataclass(frozen=True)
class LMOptions:
    """The one-lobe Lafortune model per reflectance field (thesis eq. 8.11) and its Levenberg-Marquardt fit."""

    start_mode: str = option("peak+median", "LM start strategy ('median' is the thesis's two stages)",
                             choices=START_MODES, flag="--start")
    init_sample: int = option(4096, "stage-1 fits per channel")
    max_iter: int = option(40, "LM iteration budget per fit")
    tol: float = option(1e-6, "relative cost decrease for early exit")
    saturation: float | None = option(None, "values >= this are clipped samples (one-sided residual)",
                                      kind="float")
    n_max: float = option(1e4, "largest Lafortune exponent", cli=False)
    retry_rel: float = option(0.3, "refit from another start when the relative residual exceeds this", cli=False)
    n_peak: float = option(0.0, "exponent of the peak start", cli=False)
    white: float = option(1.0, "value encoded as 8-bit 255 for the mappings and the MAE")
    seed: int = option(0, "seed of every random step")


@dataclass(frozen=True)
class PLMOptions(LMOptions):
    """The polynomial extension of the one-lobe Lafortune model (eqs 8.12-8.13)."""

    degree: int = option(5, "mapping polynomial degree n_p")
    mapping: str = option("best", "mapping fit: Alg. 4 histogram matching (thesis), per-pixel regression, or best "
                                  "(both, the lower-error one per image and channel)", choices=MAPPINGS)
    keep_identity: bool = option(True, "the identity guard: keep the identity mapping of an image where the fitted "
                                       "one would raise its MAE", flag="--no-identity-guard")
    refine: int = option(3, "rounds of joint lobe/mapping refinement (0 = the thesis's two steps)")
    refine_domain: str = option("both", "how the refinement refits lobes: plain least squares (linear), on the 8-bit "
                                        "codes (encoded: L2, encoded-l1: reweighted L1), or both per pixel",
                                choices=DOMAINS)
    refine_max_iter: int | None = option(None, "LM iteration budget of the refinement's lobe refits (default: max_iter; "
                                               "the refits start from the current lobes)", kind="int")


@dataclass(frozen=True)
class PLMCOptions(PLMOptions):
    """The clustered PLM: index images, cluster lobes and mappings (8.2.4)."""

    clusters: int = option(256, "clusters per reflectance field")
    n_subset: int = option(10, "images chosen by Jeffrey divergence for the features", flag="--subset")
    index_mode: str = option("rgb", "one index per pixel (rgb) or per pixel and channel (thesis)",
                             choices=("rgb", "channel"))
    features: str = option("subset", "clustering features: Alg. 5 image subset (thesis) or PCA of all images",
                           choices=("subset", "pca"))
    pca_dims: int = option(24, "PCA dimensions of the 'pca' features", cli=False)
    table_dtype: str = option("float16", "dtype of the cluster tables and mappings", choices=("float16", "float32"))
    kmeans_sample: int = option(20000, "pixels K-means is fitted on", cli=False)
    reassign: bool = option(True, "refinement moves pixels to the nearest modelled cluster (else it keeps the "
                                  "K-means clusters)", flag="--no-reassign")


@dataclass(frozen=True)
class ReflectanceRunOptions:
    """How a reflectance fit runs (not settings of the model)."""

    views: tuple | None = option(None, "view indices to model (default: all reflectance fields)", kind="ints")
    resume: bool = option(True, "resume an interrupted run from its checkpoint (else discard it)", flag="--no-resume")
    mask: str | object = option("dataset", "pixels fitted: 'dataset' (default: the dataset's stored mask, if any), "
                                           "'none' or a mask file (image, non-zero inside, or .npy); outside, the "
                                           "model is zero and the MAE is computed inside only; in core also a bool "
                                           "(H, W) array")


#: The options class of each reflectance kind.
OPTIONS = {"lm": LMOptions, "plm": PLMOptions, "plmc": PLMCOptions}
