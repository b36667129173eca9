"""Measurement plans: which (view, light) pairs to capture, in which order, and how long it takes.

A plan is data (after Bluesky): the view and light samplings, the list of pairs in capture order, their
(θl, φl, θv, φv) and the device positions the rig's kinematics gives for each. Plans are

* ``bonn81`` (81 x 81 = 6561 frames), ``medium``, ``sparse`` (15 x 15) or ``rings:θ/n,...``: all pairs of a
  sampling with itself; ``VIEWS:LIGHTS`` (``sparse:bonn81``) pairs two samplings;
* a *subset* of those (``subset=n``: n pairs drawn with a seed, or ``stride=k``: every k-th pair);
* a custom list of (θl, φl, θv, φv) rows (a CSV/JSON file or an array).

Ordering
--------
Devices move at once, each axis at its own speed, so a step costs the *slowest* axis:
``t(a, b) = max_k |p_a,k - p_b,k| / speed_k``. The order minimises the summed motion time: greedy nearest
neighbour from the home position, then 2-opt (segment reversal) passes within a time budget (numba).
The naive order (views outer, lights inner, in sampling order) is the baseline the plan reports beside.

Duration
--------
``motion_s`` (sum of steps, from home) + per frame ``settle_s + exposure_s + readout_s`` (the rig's
``[timing]``) + the lamp warm-up + homing. With ``overlap_readout`` (default) the move to the next frame
runs during the camera readout, so a frame costs ``settle + exposure + max(readout, next move)``.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.geometry import Sampling, sampling
from .kinematics import Rig, Unreachable, load_rig

__all__ = ["Plan", "make_plan", "order_pairs", "route_time", "PLAN_NAMES"]

PLAN_NAMES = ("bonn81", "medium", "sparse")


@dataclass
class Plan:
    """A capture plan (see the module docstring).

    Attributes
    ----------
    name : str
    angles : (N, 4) float (θl, φl, θv, φv) degrees, in capture order
    view_index, light_index : (N,) int indices into ``views`` / ``lights`` (-1 for custom lists)
    positions : (N, K) device positions (columns: ``axis_keys``)
    axis_keys : list of (device, axis)
    views, lights : Sampling or None
    skipped : list of dicts, unreachable requests left out (with the reason)
    """

    name: str
    angles: np.ndarray
    view_index: np.ndarray
    light_index: np.ndarray
    positions: np.ndarray
    axis_keys: list
    views: Sampling | None = None
    lights: Sampling | None = None
    skipped: list = field(default_factory=list)
    ordering: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.angles.shape[0])

    def position_dict(self, k: int) -> dict:
        out: dict = {}
        for (d, a), x in zip(self.axis_keys, self.positions[k]):
            out.setdefault(d, {})[a] = float(x)
        return out

    def duration(self, rig: Rig, home=None) -> dict:
        """Planned duration in seconds (physical, before any simulator time scale)."""
        tm = rig.timing
        home = rig.position_vector(rig.home_positions()) if home is None else np.asarray(home, float)
        motion = route_time(rig, self.positions, home)
        per = tm["settle_s"] + tm["exposure_s"] + tm["readout_s"]
        homing = float(np.max(np.abs(home) / rig.speeds)) if len(home) else 0.0
        sequential = motion + len(self) * per
        if tm.get("overlap_readout", True) and len(self):
            # the move to the next frame runs during the readout: each frame costs settle + exposure +
            # max(readout, next move); the first move (from home) is not hidden
            p = np.vstack([home[None], self.positions])
            steps = rig.motion_time(p[:-1], p[1:])
            nxt = np.append(steps[1:], 0.0)
            capture = float(steps[0] + len(self) * (tm["settle_s"] + tm["exposure_s"])
                            + np.sum(np.maximum(tm["readout_s"], nxt)))
        else:
            capture = sequential
        total = capture + tm["lamp_warmup_s"] + homing
        return {"frames": len(self), "motion_s": motion, "per_frame_s": per, "frames_s": len(self) * per,
                "sequential_s": sequential, "overlap_readout": bool(tm.get("overlap_readout", True)),
                "warmup_s": tm["lamp_warmup_s"], "total_s": total, "total_h": total / 3600.0}

    def to_dict(self) -> dict:
        d = {"name": self.name, "angles": self.angles.tolist(), "view_index": self.view_index.tolist(),
             "light_index": self.light_index.tolist(), "positions": self.positions.tolist(),
             "axis_keys": [list(k) for k in self.axis_keys], "skipped": self.skipped, "ordering": self.ordering}
        for key in ("views", "lights"):
            s = getattr(self, key)
            d[key] = None if s is None else {"name": s.name, "angles": s.angles_deg.tolist()}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Plan":
        def samp(x):
            return None if x is None else Sampling.from_angles(x["name"], x["angles"])
        return cls(d["name"], np.asarray(d["angles"], float).reshape(-1, 4),
                   np.asarray(d["view_index"], int), np.asarray(d["light_index"], int),
                   np.asarray(d["positions"], float).reshape(len(d["angles"]), -1),
                   [tuple(k) for k in d["axis_keys"]], samp(d.get("views")), samp(d.get("lights")),
                   list(d.get("skipped", [])), dict(d.get("ordering", {})))


def route_time(rig: Rig, positions: np.ndarray, home=None) -> float:
    """Summed motion time of visiting ``positions`` (N, K) in order, starting from ``home``."""
    p = np.asarray(positions, float)
    if len(p) == 0:
        return 0.0
    if home is not None:
        p = np.vstack([np.asarray(home, float)[None], p])
    return float(np.sum(rig.motion_time(p[:-1], p[1:])))


def _nn_order(P: np.ndarray, inv_speed: np.ndarray, start: np.ndarray) -> np.ndarray:
    from ._route import nearest_neighbour
    return nearest_neighbour(np.ascontiguousarray(P * inv_speed), np.ascontiguousarray(start * inv_speed))


def _two_opt(Ps: np.ndarray, order: np.ndarray, time_limit_s: float) -> np.ndarray:
    from ._route import two_opt_pass
    route = np.ascontiguousarray(Ps[order])
    idx = order.copy()
    t_end = time.monotonic() + time_limit_s
    while time.monotonic() < t_end:
        improved, route, idx = two_opt_pass(route, idx)
        if not improved:
            break
    return idx


def order_pairs(rig: Rig, positions: np.ndarray, *, method: str = "optimize", time_limit_s: float = 5.0,
                home=None) -> np.ndarray:
    """A visiting order of ``positions`` (N, K) minimising motion time.

    Parameters
    ----------
    method : ``"optimize"`` (nearest neighbour + 2-opt), ``"nn"`` (nearest neighbour only) or ``"given"``.
    time_limit_s : float
        Budget of the 2-opt passes (speed vs a shorter route).
    """
    n = len(positions)
    if method == "given" or n < 3:
        return np.arange(n)
    inv = 1.0 / rig.speeds
    home = rig.position_vector(rig.home_positions()) if home is None else np.asarray(home, float)
    order = _nn_order(np.asarray(positions, float), inv, home)
    if method == "nn":
        return order
    if method != "optimize":
        raise InputError("plan order", "'optimize', 'nn' or 'given'", repr(method))
    Ps = np.vstack([home[None] * inv, np.asarray(positions, float) * inv])
    seq = np.concatenate([[0], order + 1]).astype(np.int64)
    res = _two_opt(Ps, seq, time_limit_s)   # res[0] stays 0: the route starts at home
    return res[1:] - 1


def _read_custom(path: Path) -> np.ndarray:
    try:
        if path.suffix.lower() == ".json":
            arr = np.asarray(json.loads(path.read_text()), float)
        else:
            arr = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise InputError(path, "a list of (θl, φl, θv, φv) rows in degrees (CSV or JSON)", str(exc)) from None
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise InputError(path, "rows of 4 numbers (θl, φl, θv, φv)", f"shape {arr.shape}")
    return arr


def make_plan(rig="bonn", plan="sparse", *, angles=None, subset: int | None = None, stride: int | None = None,
              seed: int = 0, order: str = "optimize", time_limit_s: float = 5.0,
              skip_unreachable: bool = False) -> Plan:
    """Build a plan for a rig.

    Parameters
    ----------
    rig : str or Rig
    plan : str
        ``bonn81`` / ``medium`` / ``sparse`` / ``rings:...`` (a sampling with itself), ``VIEWS:LIGHTS``
        (two samplings, e.g. ``sparse:bonn81``), or a CSV/JSON file of (θl, φl, θv, φv) rows.
    angles : array (N, 4), optional
        A custom list instead of ``plan`` (its name becomes ``plan``).
    subset : int, optional
        Keep n pairs drawn at random with ``seed``.
    stride : int, optional
        Keep every k-th pair (in view-major order).
    order : ``optimize`` | ``nn`` | ``given``
    skip_unreachable : bool
        Leave out pairs the rig cannot reach (listed in ``plan.skipped``) instead of raising.
    """
    rig = load_rig(rig)
    views = lights = None
    if angles is not None:
        A = np.asarray(angles, float).reshape(-1, 4)
        vi = li = -np.ones(len(A), int)
        name = str(plan)
    elif Path(str(plan)).suffix.lower() in (".csv", ".json", ".txt") or Path(str(plan)).is_file():
        A = _read_custom(Path(plan))
        vi = li = -np.ones(len(A), int)
        name = Path(plan).name
    else:
        name = str(plan)
        if ":" in name and not name.startswith("rings:"):
            vname, lname = name.split(":", 1)
        else:
            vname = lname = name
        views, lights = sampling(vname), sampling(lname)
        V, L = np.meshgrid(np.arange(len(views)), np.arange(len(lights)), indexing="ij")
        vi, li = V.ravel(), L.ravel()
        A = np.stack([lights.theta_deg[li], lights.phi_deg[li], views.theta_deg[vi], views.phi_deg[vi]], axis=1)
    vi, li = np.asarray(vi), np.asarray(li)
    keep = np.arange(len(A))
    if stride:
        keep = keep[:: int(stride)]
    if subset:
        rng = np.random.default_rng(seed)
        keep = np.sort(rng.choice(keep, size=min(int(subset), len(keep)), replace=False))
    A, vi, li = A[keep], vi[keep], li[keep]
    rows, ok, skipped = [], [], []
    for k, (tl, pl, tv, pv) in enumerate(A):
        try:
            pos = rig.positions(tl, pl, tv, pv)
        except Unreachable as exc:
            if not skip_unreachable:
                raise
            skipped.append({"theta_l": tl, "phi_l": pl, "theta_v": tv, "phi_v": pv, "reason": str(exc)})
            continue
        rows.append(rig.position_vector(pos))
        ok.append(k)
    if not ok:
        raise InputError(f"plan {name}", "at least one pair the rig can reach", f"none of {len(A)}")
    P = np.asarray(rows)
    A, vi, li = A[ok], vi[ok], li[ok]
    naive = route_time(rig, P, rig.position_vector(rig.home_positions()))
    t0 = time.monotonic()
    o = order_pairs(rig, P, method=order, time_limit_s=time_limit_s)
    assert sorted(o.tolist()) == list(range(len(P)))
    p = Plan(name, A[o], vi[o], li[o], P[o], rig.axis_keys, views, lights, skipped)
    p.ordering = {"method": order, "naive_motion_s": naive,
                  "motion_s": route_time(rig, p.positions, rig.position_vector(rig.home_positions())),
                  "seconds": time.monotonic() - t0}
    return p
