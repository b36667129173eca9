"""The simulated camera's optics and sensor: what a raw frame of the virtual sample looks like.

Image formation, for the rig's actual device positions:

1. The sample's rectified BTF image for the true (θl, φl, θv, φv) comes from the material renderer
   (:func:`btfstudio.core.materials.render_image`, reflectance-factor units) or any callable with that
   signature.
2. It is mounted on the printed holder (:mod:`btfstudio.core.rectify.holder`): the board is Lambertian, so its
   radiance is ``albedo * cos θl``; the lamp's output level scales everything.
3. A pinhole camera at ``radius_mm`` along the view direction looks at the sample centre with the world
   +z up in the image. The holder plane maps to the raw frame by the homography
   ``H = K [r1 r2 t]`` (holder mm -> raw px, OpenCV pixel centres), recorded as the frame's truth.
   The texture is warped with ``supersample``-times oversampling, then area-averaged.
   With ``distortion`` (k1, k2, p1, p2, k3; OpenCV's Brown-Conrady model, :mod:`btfstudio.core.rectify.lens`)
   the lens bends the image: each raw pixel shows what the ideal pinhole camera sees at its undistorted
   position, so the holder's straight edges come out curved (the truth homography stays the ideal one,
   and the truth records the distortion).
4. Vignetting: natural cos⁴ fall-off of the off-axis angle, scaled by ``vignetting`` (0 = none).
5. Sensor: per-filter gains (native camera RGB = ``diag(channel_gains)`` x linear RGB), RGGB Bayer
   mosaic, electrons = signal x exposure x ``sensitivity``, Poisson shot noise, Gaussian read noise
   (DN), black level offset, 12-bit quantisation and clipping at the white level.
   Noise comes from ``numpy.random.default_rng([seed, frame_id])``: the same frame id gives the same bytes.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ...core.rectify.holder import HolderSpec, render_holder
from ..kinematics import Pose

__all__ = ["SensorSpec", "Scene", "intrinsics", "look_at", "camera_matrices", "holder_homography", "render_raw"]


@dataclass
class SensorSpec:
    """The simulated camera's sensor and optics.

    Parameters
    ----------
    width, height : int
        Raw frame size (even).
    cfa : str
        Bayer pattern, row by row.
    black_level, white_level : int
        Sensor levels in DN (12-bit: white 4095).
    full_well_e : float
        Electrons at the white level.
    read_noise_dn : float
        Gaussian read noise (DN).
    sensitivity : float
        Electrons per second per unit of radiance (reflectance-factor units at lamp level 1).
    channel_gains : tuple
        Relative R, G, B filter sensitivities.
    vignetting : float
        Strength of the cos⁴ fall-off (0 none, 1 natural).
    fill : float
        Fraction of the shorter frame side the holder spans head-on (sets the focal length).
    supersample : int
        Oversampling of the warp (anti-aliasing; 1 is fastest).
    background : float
        Radiance of the dark surroundings.
    distortion : tuple
        Lens distortion (k1, k2, p1, p2, k3) in OpenCV's model, in the normalised coordinates of the
        camera matrix :func:`intrinsics` (all zero: an ideal pinhole).
    """

    width: int = 480
    height: int = 360
    cfa: str = "RGGB"
    black_level: int = 256
    white_level: int = 4095
    full_well_e: float = 12000.0
    read_noise_dn: float = 1.5
    sensitivity: float = 36000.0
    channel_gains: tuple = (0.55, 1.0, 0.75)
    vignetting: float = 1.0
    fill: float = 0.85
    supersample: int = 2
    background: float = 0.005
    distortion: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self):
        if self.width % 2 or self.height % 2 or self.width < 8 or self.height < 8:
            raise ValueError(f"frame size must be even and at least 8x8, got {self.width}x{self.height}")

    def to_dict(self) -> dict:
        from dataclasses import asdict
        d = asdict(self)
        d["channel_gains"] = list(self.channel_gains)
        d["distortion"] = [float(v) for v in self.distortion]
        return d


def intrinsics(sensor: SensorSpec, holder: HolderSpec, radius_mm: float) -> np.ndarray:
    """Pinhole intrinsics K (3x3): the holder spans ``sensor.fill`` of the shorter side head-on."""
    f = sensor.fill * min(sensor.width, sensor.height) * radius_mm / (2.0 * holder.half_mm)
    return np.array([[f, 0.0, (sensor.width - 1) / 2.0], [0.0, f, (sensor.height - 1) / 2.0], [0.0, 0.0, 1.0]])


def look_at(camera_pos_mm, up=(0.0, 0.0, 1.0)):
    """World->camera rotation (rows: right, down, forward; OpenCV) and centre of a camera at
    ``camera_pos_mm`` looking at the origin with world ``up`` up in the image."""
    C = np.asarray(camera_pos_mm, float)
    fwd = -C / np.linalg.norm(C)
    up = np.asarray(up, float)
    right = np.cross(fwd, up)
    if np.linalg.norm(right) < 1e-9:          # looking along the up direction: use world +y as up
        right = np.cross(fwd, np.array([0.0, 1.0, 0.0]))
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    return np.stack([right, down, fwd]), C


def camera_matrices(sensor: SensorSpec, pose: Pose, holder: HolderSpec, radius_mm: float, up=(0.0, 0.0, 1.0)):
    """Intrinsics K (3x3), world->camera rotation (3x3) and centre (3,) mm (OpenCV: x right, y down)."""
    K = intrinsics(sensor, holder, radius_mm)
    Rwc, C = look_at(pose.camera_pos_mm, up)
    return K, Rwc, C


def holder_homography(K, Rwc, C, R_sample, origin_mm=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Homography holder mm (x right, y up, z = 0 plane of the sample) -> raw px, normalised H[2,2] = 1.

    ``R_sample`` holds the world directions of the holder's x, y, z axes; ``origin_mm`` is the world position
    of the holder's centre (the rig's centre of rotation when the sample is mounted exactly)."""
    o = np.asarray(origin_mm, float)
    M = np.column_stack([Rwc @ R_sample[:, 0], Rwc @ R_sample[:, 1], Rwc @ (o - C)])
    H = K @ M
    return H / H[2, 2]


@dataclass
class Scene:
    """What the simulated camera looks at: the material, its holder and the optics.

    Parameters
    ----------
    renderer : callable(θl, φl, θv, φv) -> (h, w, 3) float32
        The sample's rectified radiance (degrees).
    holder : HolderSpec
    sensor : SensorSpec
    radius_mm : float
        Camera distance.
    seed : int
        Noise seed.
    """

    renderer: object
    holder: HolderSpec = field(default_factory=HolderSpec)
    sensor: SensorSpec = field(default_factory=SensorSpec)
    radius_mm: float = 1200.0
    seed: int = 0

    def __post_init__(self):
        s = self.sensor
        # texture resolution: the supersampled raw scale head-on (at least twice the raw scale)
        px_per_mm_raw = s.fill * min(s.width, s.height) / (2.0 * self.holder.half_mm)
        self.px_per_mm = max(1.0, px_per_mm_raw * max(2, int(s.supersample)))
        alb, self.T = render_holder(self.holder, np.zeros((4, 4, 3), np.float32), px_per_mm=self.px_per_mm,
                                    supersample=2)
        ones, _ = render_holder(self.holder, np.ones((4, 4, 3), np.float32), px_per_mm=self.px_per_mm,
                                supersample=2)
        self.albedo = alb[..., 0].astype(np.float32)
        self.frac = np.clip(ones[..., 0] - alb[..., 0], 0.0, 1.0).astype(np.float32)
        n = self.albedo.shape[0]
        a = self.holder.sample_mm / 2.0
        # texture px range of the sample square
        u0 = (self.holder.half_mm - a) * self.px_per_mm - 0.5
        self._sample_box = (u0, 2 * a * self.px_per_mm, n)

    def texture(self, sample_img: np.ndarray, cos_l: float) -> np.ndarray:
        """The holder texture (N, N, 3) with the sample image in place, holder lit with ``cos_l``."""
        img = np.asarray(sample_img, np.float32)
        u0, side, n = self._sample_box
        hs, ws = img.shape[:2]
        # texture px -> sample px (inverse map), pixel centres at integers on both sides
        sx, sy = ws / side, hs / side
        M = np.array([[sx, 0.0, -u0 * sx - 0.5], [0.0, sy, -u0 * sy - 0.5]])
        samp = cv2.warpAffine(img, M, (n, n), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)
        return (self.albedo[..., None] * np.float32(max(cos_l, 0.0)) + self.frac[..., None] * samp).astype(np.float32)


def render_raw(scene: Scene, pose: Pose, angles, *, lamp_level: float = 1.0, exposure_s: float = 0.25,
               frame_id: int = 0, origin_mm=(0.0, 0.0, 0.0)):
    """A raw Bayer frame (H, W) uint16 and its truth dict for the holder ``pose`` and true ``angles``.

    ``pose.R`` holds the world axes of the holder, ``origin_mm`` its centre in the world; ``angles`` are the
    true (θl, φl, θv, φv) in degrees in the holder frame (from the actual device positions).
    """
    s = scene.sensor
    tl, pl, tv, pv = (float(a) for a in angles)
    l_sample = pose.R.T @ pose.light
    v_sample = pose.R.T @ pose.view
    K, Rwc, C = camera_matrices(s, pose, scene.holder, scene.radius_mm)
    H = holder_homography(K, Rwc, C, pose.R, origin_mm)
    ss = max(1, int(s.supersample))
    W, Hh = s.width, s.height
    if v_sample[2] > 1e-6:
        sample = scene.renderer(min(tl, 89.9), pl, min(tv, 89.9), pv) if l_sample[2] > 0 else None
        if sample is None:
            sample = np.zeros((8, 8, 3), np.float32)
        tex = scene.texture(sample, float(l_sample[2]))
        Tinv = np.linalg.inv(scene.T)
        S = np.array([[ss, 0, (ss - 1) / 2.0], [0, ss, (ss - 1) / 2.0], [0, 0, 1.0]])
        Htex = S @ H @ Tinv
        if any(float(v) for v in s.distortion):
            from ...core.rectify.lens import LensModel, distorted_sample_map
            lens = LensModel.from_matrix(K, s.distortion, W, Hh)
            mx, my = distorted_sample_map(lens, 0, 0, W, Hh, ss)          # ideal raw px of each sub-pixel
            M = scene.T @ np.linalg.inv(H)                                  # ideal raw px -> texture px
            den = M[2, 0] * mx + M[2, 1] * my + M[2, 2]
            tx = ((M[0, 0] * mx + M[0, 1] * my + M[0, 2]) / den).astype(np.float32)
            ty = ((M[1, 0] * mx + M[1, 1] * my + M[1, 2]) / den).astype(np.float32)
            big = cv2.remap(tex, tx, ty, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                            borderValue=(-1.0, -1.0, -1.0))
        else:
            big = cv2.warpPerspective(tex, Htex, (W * ss, Hh * ss), flags=cv2.INTER_LINEAR,
                                      borderMode=cv2.BORDER_CONSTANT, borderValue=(-1.0, -1.0, -1.0))
        big = np.where(big < 0, np.float32(s.background), big)
    else:   # the camera sees the back of the holder: only the surroundings
        big = np.full((Hh * ss, W * ss, 3), s.background, np.float32)
    img = big.reshape(Hh, ss, W, ss, 3).mean(axis=(1, 3)) if ss > 1 else big
    # vignetting (cos^4 of the off-axis angle)
    yy, xx = np.mgrid[0:Hh, 0:W].astype(np.float64)
    r2 = ((xx - K[0, 2]) ** 2 + (yy - K[1, 2]) ** 2) / K[0, 0] ** 2
    vig = 1.0 - s.vignetting * (1.0 - 1.0 / (1.0 + r2) ** 2)
    img = img * vig[..., None] * float(lamp_level)
    # sensor
    pat = np.array([{"R": 0, "G": 1, "B": 2}[c] for c in s.cfa]).reshape(2, 2)
    ch = np.tile(pat, (Hh // 2, W // 2))
    gains = np.asarray(s.channel_gains, np.float64)
    signal = np.take_along_axis(img, ch[..., None], axis=2)[..., 0] * gains[ch]
    e = np.clip(signal * exposure_s * s.sensitivity, 0.0, None)
    rng = np.random.default_rng([int(scene.seed) & 0xFFFFFFFF, int(frame_id) & 0xFFFFFFFF])
    e = rng.poisson(np.minimum(e, 4 * s.full_well_e)).astype(np.float64)
    dn_per_e = (s.white_level - s.black_level) / s.full_well_e
    dn = s.black_level + e * dn_per_e + rng.normal(0.0, s.read_noise_dn, e.shape)
    mosaic = np.clip(np.round(dn), 0, s.white_level).astype(np.uint16)
    truth = {
        "homography_mm_to_px": H.tolist(),
        "K": K.tolist(),
        "distortion": [float(v) for v in s.distortion],
        "camera_R_world_to_cam": Rwc.tolist(),
        "pose": pose.to_dict(),
        "theta_l": tl, "phi_l": pl, "theta_v": tv, "phi_v": pv,
        "lamp_level": float(lamp_level),
        "exposure_s": float(exposure_s),
        "sensor": s.to_dict(),
        "holder": scene.holder.to_dict(),
        "linear_scale_dn": float(exposure_s * s.sensitivity * dn_per_e * lamp_level),
    }
    return mosaic, truth
