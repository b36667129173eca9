"""Trade stage ``photometric``: photometric stereo and integration settings against the true surface.

Each point runs :func:`btfstudio.core.rangemap.range_map_from_dataset` (what ``btfstudio rangemap`` runs,
unsaved) on the head-on view of a simulated material, whose ground truth knows the heights and normals:
``normal_error_deg`` (mean angle to the true normals over every pixel, cast shadows included) and
``height_rmse_relative`` (RMS height error after removing both means, over the true heights' standard
deviation). ``bytes``: the arrays ``rangemap`` stores (normals, valid, albedo, heights).
"""
from __future__ import annotations

import numpy as np

from ..sweep import PointOutput, Stage, register


def grid(quick: bool) -> list[dict]:
    if quick:
        ps = [{"robust": False}, {"robust": True, "iterations": 6}]
        return [dict(p, method=m, max_theta=None) for p in ps for m in ("dct", "local")]
    ps = [{"robust": False}, {"robust": True, "iterations": 2}, {"robust": True, "iterations": 6}]
    return [dict(p, method=m, max_theta=t) for p in ps for m in ("dct", "fc", "local") for t in (None, 60.0)]


def label(s: dict) -> str:
    ps = f"robust×{s['iterations']}" if s.get("robust") else "least squares"
    th = f", θl ≤ {s['max_theta']:g}°" if s.get("max_theta") is not None else ""
    return f"{ps}, {s['method']}{th}"


class Inputs:
    def __init__(self, ds):
        self.ds = ds


def prepare(ds, quick, seed):
    from ...rangemap import load_ground_truth
    if load_ground_truth(ds) is None:
        from ...errors import DatasetError
        raise DatasetError(ds.path, "a dataset with ground truth (a simulated material) for the photometric sweep",
                           "no ground_truth product")
    return Inputs(ds)


def _options(s):
    o = {"robust": bool(s.get("robust", False)), "method": s.get("method", "dct"), "max_theta": s.get("max_theta")}
    if o["robust"]:
        o["iterations"] = int(s.get("iterations", 6))
    return o


def _bytes(res) -> int:
    return int(sum(np.asarray(a).nbytes for a in (res.normals, res.valid, res.albedo, res.height)))


def point(inp: Inputs, s: dict) -> PointOutput:
    from ...rangemap import range_map_from_dataset
    from ..measure import metered
    res, meter, msgs = metered(range_map_from_dataset, inp.ds, view=(0.0, 0.0), save=False, **_options(s))
    e = res.errors
    m = {"normal_error_deg": e.get("mean_angular_error_deg", float("nan")),
         "height_rmse_relative": e.get("height_rmse_relative", float("nan")), "bytes": _bytes(res),
         "valid_fraction": float(np.mean(res.valid)), "wall_s": meter["wall_s"], "cpu_s": meter["cpu_s"],
         "peak_mb": meter["peak_mb"]}
    flags = list(res.warnings) + msgs
    return PointOutput(m, [res.normals, res.albedo, res.height], flags)


def _bumps(n: int, seed: int):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:n, 0:n] / n
    z = 0.05 * np.sin(2 * np.pi * 3 * x) * np.cos(2 * np.pi * 2 * y) + 0.01 * rng.standard_normal((n, n))
    gy, gx = np.gradient(z * n)
    nrm = np.stack([-gx, gy, np.ones_like(z)], axis=-1)
    return nrm / np.linalg.norm(nrm, axis=-1, keepdims=True), z


def extremes(quick: bool, seed: int) -> dict:
    from ...geometry import Sampling, bonn81
    from ...rangemap.photometric import render_lambertian
    n = 32
    nrm, z = _bumps(n, seed)
    alb = np.full((n, n, 3), 0.6)
    b81 = bonn81().angles_deg
    img = render_lambertian(nrm, alb, b81)
    graz = Sampling.from_rings("grazing", ((85, 4), (87, 4), (89, 4))).angles_deg
    near = np.array([[30.0, 0.0], [30.5, 0.0], [31.0, 0.0], [30.0, 1.0], [30.5, 1.0]])
    return {
        "black": (np.zeros_like(img), b81, nrm),
        "saturated": (np.minimum(img * 50.0, 1.0), b81, nrm),
        "constant": (np.full_like(img, 0.5), b81, nrm),
        "near_singular": (render_lambertian(nrm, alb, near), near, nrm),
        "grazing": (render_lambertian(nrm, alb, graz), graz, nrm),
    }


def extreme_point(x, s: dict) -> PointOutput:
    from ...rangemap import estimate_range_map
    from ...rangemap.photometric import angular_error_deg
    imgs, lights, nrm = x
    o = _options(s)
    o.pop("max_theta")
    lights = np.asarray(lights)
    if s.get("max_theta") is not None:
        keep = lights[:, 0] <= float(s["max_theta"]) + 1e-9
        if keep.sum() >= 3:
            imgs, lights = imgs[keep], lights[keep]
    res = estimate_range_map(imgs, lights, **o)
    m = {"normal_error_deg": float(np.mean(angular_error_deg(res.normals, nrm))),
         "height_rmse_relative": float("nan"), "valid_fraction": float(np.mean(res.valid))}
    flags = list(res.warnings)
    if m["valid_fraction"] < 1.0:
        flags.append(f"{100 * (1 - m['valid_fraction']):.0f}% of the pixels flagged invalid")
    m.pop("height_rmse_relative")
    return PointOutput(m, [res.normals, res.albedo, res.height], flags)


STAGE = register(Stage(
    name="photometric", title="Range maps: photometric stereo and integration",
    errors=("normal_error_deg", "height_rmse_relative"),
    error_labels={"normal_error_deg": "mean normal error (°)", "height_rmse_relative": "height RMSE / true std"},
    presets=("lambertian", "leather", "plaster", "wood"), quick_presets=("lambertian", "leather"),
    grid=grid, prepare=prepare, point=point, extremes=extremes, extreme_point=extreme_point, label=label,
    group=lambda s: "rangemap", targets={"rangemap": "rangemap"}, fast_slack=0.5, version=1))
