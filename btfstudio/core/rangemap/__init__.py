"""Range maps of a BTF dataset: photometric stereo on one view's reflectance field, then integration.

This is the workflow step behind ``btfstudio rangemap``, the demo stage and the Range maps panel
(thesis 5.2.3 and 7.2: the probabilistic BTF models take their macrostructure from a range map
estimated from the BTF itself). The pieces are :mod:`.photometric`, :mod:`.integrate` and
:mod:`.sfs`; this module picks the images, runs them, compares with ground truth where the dataset
has one (simulated datasets carry a ``ground_truth`` derived product with ``height`` in sample widths,
``normals`` and ``albedo``), and stores three derived products with provenance:

``normal_map``  arrays ``normals`` (H, W, 3) float32 and ``valid`` (H, W) bool
``albedo``      array ``albedo`` (H, W, 3) float32
``range_map``   array ``height`` (H, W) float32, zero mean, in ``attrs['units']``

Masks
-----
``mask`` (default ``"dataset"``: the dataset's stored ``mask`` product, see :mod:`btfstudio.core.masks`)
limits everything to the object: photometric stereo solves only the pixels inside, the integration is
the least-squares Poisson problem on the masked grid graph (:func:`~.integrate.poisson_masked`, natural
boundaries along the mask's border; NaN heights outside), and the errors below are computed inside it.

How errors are computed
-----------------------
``normal_error_deg`` ``{"mean", "median", "pixels"}`` (also as ``mean_angular_error_deg`` and
``median_angular_error_deg``) is the angle between the estimated and true normals over the pixels
inside the mask (all pixels without one) where the truth is known (a zero true normal, the background
of a measured set, is unknown), cast-shadowed and masked ones included (they are in every reflectance
field; the robust estimator is meant to cope with them); ``mean_angular_error_valid_deg`` restricts it
to the pixels the estimator flagged valid. ``height_rmse`` is the RMS difference inside the mask after
removing both means (heights are defined up to a constant), in the range map's units;
``height_rmse_relative`` divides it by the true heights' standard deviation there.

The rooms: :mod:`.photometric` (photometric stereo), :mod:`.integrate` (normal integration), :mod:`.sfs`
(shape from shading), :mod:`.workflow` (this step on a dataset, stored), :mod:`.pictures` (the pictures of
the results and the panel's jobs) and :mod:`.options` (:class:`RangeMapOptions`, the step's options).
The public names of the workflow and the pictures are available from this package
(``from btfstudio.core import rangemap as R; R.range_map_from_dataset(...)``), imported when first used,
so that importing the package (or its options) stays cheap.
"""
from __future__ import annotations

from ..lazy import lazy_exports

_ROOMS = {
    "workflow": ("RangeMapResult", "estimate_range_map", "sfs_from_dataset", "compare_with_truth", "select_lights",
                 "range_map_from_dataset", "compare_methods", "load_ground_truth", "height_spacing"),
    "pictures": ("normal_rgb", "height_gray", "hillshade", "error_rgb", "relief_3d", "result_pictures"),
}
__getattr__, __dir__, __all__ = lazy_exports(__name__, globals(), _ROOMS)
