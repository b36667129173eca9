"""Virtual materials: procedural samples and the ground-truth BTF renderer.

The virtual sample's optics for every later stage (rectification, photometric stereo,
segmentation, model fitting, the simulated rig): its truth is known, so they can be measured.

>>> from btfstudio.core.materials import make_material, render_image
>>> mat = make_material("leather", 64, seed=0)
>>> img = render_image(mat, 45, 90, 30, 0)      # θl, φl, θv, φv in degrees -> (64, 64, 3) float32

Modules: :mod:`.noise` (periodic resolution-independent fields), :mod:`.presets`,
:mod:`.material`, :mod:`.brdf` (the reciprocal, energy-conserving local kernel), :mod:`.render`
(masking/parallax, cast shadows, subsurface blur, inter-reflection; numba), :mod:`.simulate`
(datasets with ground truth, contact sheets).
"""
from .brdf import directional_albedo, eval_brdf
from .material import PARAM_NAMES, Material, normals_from_height
from .presets import DESCRIPTIONS, PRESETS, make_material
from .render import openness_map, prepare_view, render_image, render_images
from .simulate import DEFAULT_SHEET_PAIRS, contact_sheet, ground_truth, material_from_dataset, simulate_dataset, tone_map

__all__ = ["PRESETS", "DESCRIPTIONS", "PARAM_NAMES", "Material", "make_material", "normals_from_height",
           "render_image", "render_images", "prepare_view", "openness_map", "simulate_dataset",
           "ground_truth", "material_from_dataset", "contact_sheet", "tone_map", "DEFAULT_SHEET_PAIRS",
           "eval_brdf", "directional_albedo"]
