"""Rig kinematics: a desired (θl, φl, θv, φv) in the sample frame <-> device positions, and back.

A rig is described in a TOML file (built-ins: ``bonn``, ``curet``, ``yale`` in
``btfstudio/resources/rigs``). World frame: right-handed, +z up. Three parts:

``[light]``
    ``mode = "fixed"`` with ``direction`` (world, from the sample towards the lamp), or ``mode = "arm"``: a
    two-axis arm (``axes = [azimuth, elevation]``) putting the lamp at world direction
    (cos e cos a, cos e sin a, sin e). The light is directional (a Fresnel lens makes its rays parallel).
``[camera]``
    ``mode = "rail"``: the camera rides a circular rail about ``rail_axis``; at rail angle r it looks at
    the sample from ``cos r * rail_zero + sin r * (rail_axis x rail_zero)`` at ``radius_mm``; optional
    ``stops`` restrict it to discrete positions (CUReT). ``mode = "fixed"``: at ``direction``.
``[robot]``
    The sample robot: ``axes`` with an intrinsic Euler ``sequence`` (scipy notation; three axes "ZYX" or
    two axes "ZY") and a ``mount`` matrix whose columns are the world directions of the sample's x, y, z
    axes with every robot axis at zero. The sample-to-world rotation is ``R = Euler(angles) @ mount``.

Inverse kinematics (:meth:`Rig.positions`)
------------------------------------------
* Fixed light + rail + 3-axis robot (Bonn, CUReT): the angle γ between the light and view directions is
  preserved by any rotation, so the rail angle solves ``L . V(r) = cos γ`` (two roots, the one within the
  limits nearest to home wins). The rotation then maps the sample-frame pair (l, v) onto the world pair
  (L, V(r)) exactly: ``R = F_w F_s^T`` with orthonormal frames built from the bisector and the
  difference of each pair (well conditioned for every γ; for l = v the spin is free and set to the
  value nearest zero). The Euler angles of ``R @ mount^T`` give the robot axes (both Tait-Bryan branches
  are tried against the limits).
* Arm light + fixed camera + 2-axis "ZY" robot (Yale): pan and tilt turn the sample's view direction onto
  the fixed camera direction (closed form, two tilt roots), and the arm points at ``R l``.

A request the rig cannot reach raises :class:`Unreachable` (an :class:`InputError`) naming the rig, the
direction pair and the reason (beyond the horizon, beyond a limit, no camera stop, lamp behind the camera).
Forward kinematics (:meth:`Rig.angles`) maps positions back to the four angles; the round trip is exact to
~1e-12 rad.
"""
from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..core.errors import InputError
from ..core.geometry import sph_to_vec_deg, vec_to_sph_deg

__all__ = ["Rig", "Unreachable", "load_rig", "builtin_rigs", "Pose"]


class Unreachable(InputError):
    """A direction pair the configured rig cannot reach."""


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    if not n > 0:
        raise InputError("rig geometry", "a non-zero direction vector", str(v.tolist()))
    return v / n


def _cross(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross is slow on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap180(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


@dataclass
class Pose:
    """The world geometry of one set of device positions.

    Attributes
    ----------
    R : (3, 3) sample-to-world rotation (columns: world directions of the sample x, y, z).
    light : (3,) world direction from the sample to the lamp.
    view : (3,) world direction from the sample to the camera.
    camera_pos_mm : (3,) camera centre in the world (mm).
    """

    R: np.ndarray
    light: np.ndarray
    view: np.ndarray
    camera_pos_mm: np.ndarray

    def to_dict(self) -> dict:
        return {"R": self.R.tolist(), "light": self.light.tolist(), "view": self.view.tolist(),
                "camera_pos_mm": self.camera_pos_mm.tolist()}


class Rig:
    """A configured gonioreflectometer (see the module docstring for the TOML layout).

    Parameters
    ----------
    config : dict
        The parsed TOML.
    source : str
        Where the configuration came from (for error messages).
    """

    def __init__(self, config: dict, source: str = "rig"):
        self.config = copy.deepcopy(config)
        self.source = source
        self.name = str(config.get("name", Path(source).stem))
        try:
            self._parse(config)
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(source, "a rig description with [light], [camera] and [robot] tables "
                             "(see btfstudio.hardware.kinematics)", f"{type(exc).__name__}: {exc}") from None

    # ------------------------------------------------------------------ configuration
    def _parse(self, c: dict) -> None:
        self.max_theta = float(c.get("max_theta_deg", 89.0))
        lt, cam, rob = c["light"], c["camera"], c["robot"]
        self.light_mode = lt.get("mode", "fixed")
        self.camera_mode = cam.get("mode", "rail")
        self.robot_device = rob.get("device", "robot")
        self.robot_axes = [str(a) for a in rob["axes"]]
        self.sequence = str(rob.get("sequence", "ZYX"))
        if len(self.sequence) != len(self.robot_axes):
            raise ValueError(f"robot sequence {self.sequence!r} does not match axes {self.robot_axes}")
        self.mount = np.asarray(rob.get("mount", np.eye(3)), dtype=np.float64)
        if self.mount.shape != (3, 3) or not np.allclose(self.mount.T @ self.mount, np.eye(3), atol=1e-9) \
                or np.linalg.det(self.mount) < 0:
            raise ValueError("robot mount must be a 3x3 rotation matrix")
        self.devices: dict[str, dict] = {}   # device -> {axis: (lo, hi, speed, home)}
        self.devices[self.robot_device] = {
            a: (*map(float, rob["limits"][a]), float(rob["speeds_deg_s"][a]), float(rob.get("home", {}).get(a, 0.0)))
            for a in self.robot_axes}
        self.light_distance = float(lt.get("distance_mm", 2000.0))
        self.min_sep = float(lt.get("min_separation_deg", cam.get("min_separation_deg", 0.0)))
        if self.light_mode == "fixed":
            self.light_dir = _unit(lt["direction"])
            self.light_device = None
        elif self.light_mode == "arm":
            self.light_device = lt.get("device", "arm")
            self.light_axes = [str(a) for a in lt["axes"]]
            if len(self.light_axes) != 2:
                raise ValueError("a lamp arm has two axes [azimuth, elevation]")
            self.devices[self.light_device] = {
                a: (*map(float, lt["limits"][a]), float(lt["speeds_deg_s"][a]), 0.0) for a in self.light_axes}
        else:
            raise ValueError(f"light mode {self.light_mode!r} (expected 'fixed' or 'arm')")
        self.radius = float(cam.get("radius_mm", 1000.0))
        if self.camera_mode == "rail":
            self.rail_device = cam.get("device", "rail")
            self.rail_name = cam.get("axis", "angle")
            ax = _unit(cam.get("rail_axis", [0, 0, 1]))
            z0 = np.asarray(cam.get("rail_zero", [1, 0, 0]), dtype=np.float64)
            z0 = _unit(z0 - ax * (z0 @ ax))
            self.rail_axis, self.rail_zero, self.rail_y = ax, z0, _cross(ax, z0)
            lo, hi = map(float, cam["limits"])
            self.devices[self.rail_device] = {self.rail_name: (lo, hi, float(cam["speed_deg_s"]),
                                                               float(cam.get("home_deg", 0.0)))}
            self.stops = [float(s) for s in cam.get("stops", [])]
            self.stop_tol = float(cam.get("stop_tolerance_deg", 1e-6))
        elif self.camera_mode == "fixed":
            self.rail_device = None
            self.camera_dir = _unit(cam["direction"])
        else:
            raise ValueError(f"camera mode {self.camera_mode!r} (expected 'rail' or 'fixed')")
        if self.light_mode == "fixed" and self.camera_mode == "rail":
            if len(self.robot_axes) != 3:
                raise ValueError("a fixed lamp with a rail camera needs a 3-axis robot")
            self.kind = "rail"
        elif self.light_mode == "arm" and self.camera_mode == "fixed":
            if self.sequence.upper() != "ZY":
                raise ValueError("a lamp arm with a fixed camera needs a 2-axis 'ZY' (pan, tilt) robot")
            self.kind = "arm"
        else:
            raise ValueError(f"unsupported combination light={self.light_mode}, camera={self.camera_mode} "
                             "(supported: fixed+rail, arm+fixed)")
        t = c.get("timing", {})
        self.timing = {"settle_s": float(t.get("settle_s", 0.5)), "exposure_s": float(t.get("exposure_s", 0.1)),
                       "readout_s": float(t.get("readout_s", 1.0)),
                       "lamp_warmup_s": float(t.get("lamp_warmup_s", 30.0)),
                       "overlap_readout": bool(t.get("overlap_readout", True))}
        self.device_urls = dict(c.get("devices", {}))

    @property
    def axis_keys(self) -> list[tuple[str, str]]:
        """(device, axis) pairs in a fixed order (the columns of :meth:`position_array`)."""
        return [(d, a) for d, axes in self.devices.items() for a in axes]

    @property
    def speeds(self) -> np.ndarray:
        return np.array([self.devices[d][a][2] for d, a in self.axis_keys])

    def home_positions(self) -> dict:
        return {d: {a: v[3] for a, v in axes.items()} for d, axes in self.devices.items()}

    def to_toml_text(self) -> str:
        """The configuration as TOML text (for the session folder)."""
        return _dump_toml(self.config)

    # ------------------------------------------------------------------ forward
    def _rail_dir(self, r_deg: float) -> np.ndarray:
        r = np.radians(r_deg)
        return np.cos(r) * self.rail_zero + np.sin(r) * self.rail_y

    def _euler(self, angles) -> np.ndarray:
        if self.sequence == "ZYX":      # closed form of the common case (scipy is slow per call)
            a, b, c = np.radians(angles)
            return _rz(a) @ _ry(b) @ _rx(c)
        if self.sequence == "ZY":
            a, b = np.radians(angles)
            return _rz(a) @ _ry(b)
        return Rotation.from_euler(self.sequence, angles, degrees=True).as_matrix()

    def _as_euler(self, E) -> np.ndarray:
        if self.sequence == "ZYX":      # E = Rz(a) Ry(b) Rx(c)
            a = np.arctan2(E[1, 0], E[0, 0])
            b = np.arctan2(-E[2, 0], np.hypot(E[0, 0], E[1, 0]))
            c = np.arctan2(E[2, 1], E[2, 2])
            if np.hypot(E[0, 0], E[1, 0]) < 1e-12:   # gimbal lock: put everything on the first axis
                a, c = np.arctan2(-E[0, 1], E[1, 1]), 0.0
            return np.degrees([a, b, c])
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            return Rotation.from_matrix(E).as_euler(self.sequence, degrees=True)

    def pose(self, positions: dict) -> Pose:
        """World geometry of device ``positions`` ({device: {axis: degrees}})."""
        try:
            rob = positions[self.robot_device]
            R = self._euler([float(rob[a]) for a in self.robot_axes]) @ self.mount
            if self.light_mode == "fixed":
                L = self.light_dir
            else:
                arm = positions[self.light_device]
                az, el = np.radians(float(arm[self.light_axes[0]])), np.radians(float(arm[self.light_axes[1]]))
                L = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            V = self._rail_dir(float(positions[self.rail_device][self.rail_name])) if self.camera_mode == "rail" \
                else self.camera_dir
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"rig {self.name}", f"positions for {self.axis_keys}", f"{positions!r} ({exc})") from None
        return Pose(R, L, V, V * self.radius)

    def angles(self, positions: dict) -> tuple[float, float, float, float]:
        """(θl, φl, θv, φv) in degrees, in the sample frame, of device ``positions``."""
        p = self.pose(positions)
        l = p.R.T @ p.light
        v = p.R.T @ p.view
        tl, pl = vec_to_sph_deg(l)
        tv, pv = vec_to_sph_deg(v)
        return float(tl), float(pl), float(tv), float(pv)

    # ------------------------------------------------------------------ inverse
    def positions(self, theta_l: float, phi_l: float, theta_v: float, phi_v: float) -> dict:
        """Device positions ({device: {axis: degrees}}) that show the sample with light (θl, φl) and view
        (θv, φv) (degrees, sample frame).

        Raises
        ------
        Unreachable
            When the rig cannot reach the pair (horizon, limits, camera stops, occlusion).
        """
        req = f"(θl={theta_l:g}, φl={phi_l:g}, θv={theta_v:g}, φv={phi_v:g})"
        for name, t in (("θl", theta_l), ("θv", theta_v)):
            if not (0.0 <= t <= self.max_theta):
                raise Unreachable(f"rig {self.name}", f"{name} within [0, {self.max_theta:g}]°",
                                  f"{t:g}° in {req}")
        l = sph_to_vec_deg(theta_l, phi_l)
        v = sph_to_vec_deg(theta_v, phi_v)
        if self.kind == "rail":
            return self._inverse_rail(l, v, req)
        return self._inverse_arm(l, v, req)

    def _in_limits(self, device: str, axis: str, value: float) -> bool:
        lo, hi = self.devices[device][axis][:2]
        return lo - 1e-9 <= value <= hi + 1e-9

    def _inverse_rail(self, l, v, req) -> dict:
        cg = float(np.clip(l @ v, -1.0, 1.0))
        gamma = np.degrees(np.arctan2(np.linalg.norm(_cross(l, v)), l @ v))
        if gamma < self.min_sep - 1e-9:
            raise Unreachable(f"rig {self.name}", f"light and view at least {self.min_sep:g}° apart "
                              "(the camera would shadow the sample)", f"{gamma:.4g}° in {req}")
        a, b = self.light_dir @ self.rail_zero, self.light_dir @ self.rail_y
        A = np.hypot(a, b)
        if A < 1e-12 or abs(cg) > A + 1e-12:
            raise Unreachable(f"rig {self.name}", "a light-view angle the rail can make", f"{gamma:.4g}° in {req}")
        r0 = np.degrees(np.arctan2(b, a))
        # d = arccos(cos γ / A), computed as atan2 of sine and cosine for accuracy near γ = 0:
        # A² = 1 - (L·axis)², so sin² d · A² = sin² γ - (L·axis)².
        sg = np.linalg.norm(_cross(l, v))
        la = self.light_dir @ self.rail_axis
        d = np.degrees(np.arctan2(np.sqrt(max(0.0, sg * sg - la * la)), float(l @ v)))
        lo, hi, _, home = self.devices[self.rail_device][self.rail_name]
        cands = []
        for r in (r0 + d, r0 - d):
            for k in (-1, 0, 1):
                rr = r + 360.0 * k
                if self._in_limits(self.rail_device, self.rail_name, rr):
                    cands.append(rr)
        if self.stops:
            cands = [min(self.stops, key=lambda s: abs(s - r)) for r in cands
                     if min(abs(s - r) for s in self.stops) <= self.stop_tol]
            if not cands:
                raise Unreachable(f"rig {self.name}", f"a light-view angle at one of the camera stops {self.stops}",
                                  f"{gamma:.4g}° in {req}")
        if not cands:
            raise Unreachable(f"rig {self.name}", f"a rail angle within [{lo:g}, {hi:g}]°",
                              f"{r0 + d:.4g}° or {r0 - d:.4g}° for {req}")
        errors = []
        for r in sorted(set(cands), key=lambda x: abs(x - home)):
            V = self._rail_dir(r)
            R = _align_pairs(l, v, self.light_dir, V)
            try:
                rob = self._robot_angles(R, req)
            except Unreachable as exc:
                errors.append(exc)
                continue
            return {self.robot_device: rob, self.rail_device: {self.rail_name: float(r)}}
        raise errors[0]

    def _robot_angles(self, R, req) -> dict:
        e = self._as_euler(R @ self.mount.T)
        branches = [e]
        if self.sequence[0] != self.sequence[2]:   # Tait-Bryan: (a, b, c) ~ (a+180, 180-b, c+180)
            branches.append(np.array([e[0] + 180.0, 180.0 - e[1], e[2] + 180.0]))
        else:                                       # proper Euler: (a, b, c) ~ (a+180, -b, c+180)
            branches.append(np.array([e[0] + 180.0, -e[1], e[2] + 180.0]))
        best = None
        for br in branches:
            br = np.array([_wrap180(x) for x in br])
            ok = True
            vals = {}
            for ax, val in zip(self.robot_axes, br):
                # try the value and its 360° aliases inside the limits, nearest to home first
                home = self.devices[self.robot_device][ax][3]
                opts = sorted((val + 360.0 * k for k in (-1, 0, 1)), key=lambda x: abs(x - home))
                opts = [o for o in opts if self._in_limits(self.robot_device, ax, o)]
                if not opts:
                    ok = False
                    break
                vals[ax] = float(opts[0])
            if ok:
                cost = sum(abs(vals[a]) for a in self.robot_axes)
                if best is None or cost < best[0]:
                    best = (cost, vals)
        if best is None:
            lim = {a: self.devices[self.robot_device][a][:2] for a in self.robot_axes}
            raise Unreachable(f"rig {self.name}", f"robot axes within {lim}",
                              f"{dict(zip(self.robot_axes, np.round(e, 3).tolist()))} for {req}")
        return best[1]

    def _inverse_arm(self, l, v, req) -> dict:
        C = self.camera_dir
        u = self.mount @ v                      # view direction at zero pan/tilt
        A = np.hypot(u[0], u[2])
        if A < 1e-12 or abs(C[2]) > A + 1e-12:
            raise Unreachable(f"rig {self.name}", "a view direction the pan/tilt head can turn to the camera", req)
        delta = np.arctan2(u[0], u[2])
        acc = np.arccos(np.clip(C[2] / A, -1, 1))
        errors = []
        sols = []
        for t in (-delta + acc, -delta - acc):
            Ry = _ry(t)
            w = Ry @ u
            p = np.arctan2(C[1], C[0]) - np.arctan2(w[1], w[0])
            pan, tilt = _wrap180(np.degrees(p)), _wrap180(np.degrees(t))
            sols.append((pan, tilt))
        pan_ax, tilt_ax = self.robot_axes
        for pan, tilt in sorted(sols, key=lambda s: abs(s[0]) + abs(s[1])):
            if not (self._in_limits(self.robot_device, pan_ax, pan) and self._in_limits(self.robot_device, tilt_ax, tilt)):
                errors.append(Unreachable(f"rig {self.name}", f"pan/tilt within the limits",
                                          f"pan={pan:.4g}°, tilt={tilt:.4g}° for {req}"))
                continue
            R = self._euler([pan, tilt]) @ self.mount
            L = R @ l
            sep = np.degrees(np.arccos(np.clip(L @ C, -1, 1)))
            if sep < self.min_sep - 1e-9:
                errors.append(Unreachable(f"rig {self.name}", f"the lamp at least {self.min_sep:g}° from the camera",
                                          f"{sep:.4g}° for {req}"))
                continue
            az, el = np.degrees(np.arctan2(L[1], L[0])), np.degrees(np.arcsin(np.clip(L[2], -1, 1)))
            a_ax, e_ax = self.light_axes
            if not (self._in_limits(self.light_device, a_ax, az) and self._in_limits(self.light_device, e_ax, el)):
                errors.append(Unreachable(f"rig {self.name}", "lamp arm within its limits",
                                          f"azimuth={az:.4g}°, elevation={el:.4g}° for {req}"))
                continue
            return {self.robot_device: {pan_ax: float(pan), tilt_ax: float(tilt)},
                    self.light_device: {a_ax: float(az), e_ax: float(el)}}
        raise errors[0]

    # ------------------------------------------------------------------ motion time
    def position_vector(self, positions: dict) -> np.ndarray:
        return np.array([float(positions[d][a]) for d, a in self.axis_keys])

    def vector_to_positions(self, vec) -> dict:
        out: dict = {}
        for (d, a), x in zip(self.axis_keys, vec):
            out.setdefault(d, {})[a] = float(x)
        return out

    def motion_time(self, p_from, p_to) -> np.ndarray:
        """Seconds to move between position vectors (..., K): all axes move at once, each at its speed."""
        d = np.abs(np.asarray(p_to, dtype=np.float64) - np.asarray(p_from, dtype=np.float64))
        return np.max(d / self.speeds, axis=-1)


def _pair_frame(a, b) -> np.ndarray:
    """Orthonormal frame (columns) from two unit vectors: bisector, difference, normal."""
    s, d = a + b, a - b
    ns, nd = np.linalg.norm(s), np.linalg.norm(d)
    e1 = s / ns if ns > 1e-12 else _perp(a)
    if nd > 1e-12:
        e2 = d / nd
    else:
        e2 = _perp(e1)
    e2 = e2 - e1 * (e1 @ e2)
    e2 /= np.linalg.norm(e2)
    return np.stack([e1, e2, _cross(e1, e2)], axis=1)


def _perp(a) -> np.ndarray:
    t = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    p = _cross(a, t)
    return p / np.linalg.norm(p)


def _align_pairs(l, v, L, V) -> np.ndarray:
    """The rotation taking the pair (l, v) onto (L, V) (equal angles assumed)."""
    return _pair_frame(L, V) @ _pair_frame(l, v).T


# ---------------------------------------------------------------------- loading

def builtin_rigs() -> list[str]:
    d = resources.files("btfstudio") / "resources" / "rigs"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def load_rig(spec="bonn") -> Rig:
    """A rig from a TOML path or a built-in name (``bonn``, ``curet``, ``yale``), or a dict."""
    if isinstance(spec, Rig):
        return spec
    if isinstance(spec, dict):
        return Rig(spec, source=str(spec.get("name", "rig")))
    s = str(spec)
    path = Path(s)
    if not path.exists() and s in builtin_rigs():
        text = (resources.files("btfstudio") / "resources" / "rigs" / f"{s}.toml").read_text()
        return Rig(_loads(text, s), source=f"built-in rig {s}")
    if not path.exists():
        raise InputError(s, f"a rig TOML file or one of {builtin_rigs()}", "no such file")
    return Rig(_loads(path.read_text(), s), source=s)


def _loads(text: str, source: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(source, "valid TOML", str(exc)) from None


def _dump_toml(d: dict, prefix: str = "") -> str:
    """A minimal TOML writer for rig configurations (tables, numbers, strings, lists, inline tables)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(float(v)) if isinstance(v, float) else str(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        raise TypeError(type(v))
    lines = [f"{k} = {val(v)}" for k, v in d.items() if not isinstance(v, dict)]
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in d.items():
        if isinstance(v, dict):
            out += f"\n[{prefix}{k}]\n" + "".join(f"{kk} = {val(vv)}\n" for kk, vv in v.items())
    return out
