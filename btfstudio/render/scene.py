"""The scene: objects (a mesh wearing a material), one camera, one light; saved as JSON.

Conventions (design.md): the world is in millimetres with +z up. Camera and light are placed by
(θ, φ, distance) about the camera's ``target``, with θ from +z and φ counter-clockwise from +x, in
degrees, so that for the default plane (normal +z, u along +x, v along +y) the camera's (θ, φ) *is*
the view direction (θv, φv) of the sample and the light's (θ, φ) the light direction (θl, φl).

The camera is a turntable: its right vector is horizontal, (−sin φ, cos φ, 0), so the picture never
rolls, and θ = 0 is well defined (seen from φ = 270° the plane shows +x to the right, +y up).

A point light's radiance factor is ``intensity · (distance / r)²`` at a surface point r away, i.e.
``intensity`` at the distance of the target; a directional light gives ``intensity`` everywhere.
Values are the BTF's (reflectance factors: a white Lambertian lit head-on is 1) times that factor.

Scene file (``btfstudio-scene`` version 1)::

    {"format": "btfstudio-scene", "version": 1,
     "objects": [{"mesh": "armrest" | {"kind": "sphere", "radius": 40} | {"kind": "file", "path": "a.obj"},
                  "material": "plm", "position": [0, 0, 0], "rotation_deg": [0, 0, 0], "scale": 1.0}],
     "materials": {"plm": {"source": "plm", "path": "DATASET/derived/model-plm/001", "options": {}}},
     "camera": {"theta": 55, "phi": 250, "distance": 420, "target": [0, 0, 0], "fov_deg": 30, "ortho": false},
     "light": {"theta": 40, "phi": 130, "distance": 600, "intensity": 1.0, "directional": false},
     "background": [0.08, 0.08, 0.09], "exposure": 0.0}

Relative paths in a scene file are relative to the file's folder.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.geometry import sph_to_vec_deg

__all__ = ["Camera", "Light", "Material", "SceneObject", "Scene", "SOURCES", "parse_triple", "parse_size"]

FORMAT = "btfstudio-scene"
VERSION = 1
#: source kinds a material can name
SOURCES = ("original", "lm", "plm", "plmc", "mrf", "plain")


@dataclass
class Camera:
    theta: float = 55.0        # degrees from +z
    phi: float = 250.0         # degrees from +x, counter-clockwise
    distance: float = 420.0    # mm from the target
    target: tuple = (0.0, 0.0, 0.0)
    fov_deg: float = 30.0      # vertical field of view (perspective)
    ortho: bool = False        # orthographic: ``ortho_height`` mm of the scene fill the picture's height
    ortho_height: float | None = None

    @property
    def direction(self) -> np.ndarray:
        """Unit vector from the target to the camera."""
        return sph_to_vec_deg(self.theta, self.phi)

    @property
    def position(self) -> np.ndarray:
        return np.asarray(self.target, np.float64) + self.distance * self.direction

    def basis(self):
        """(right, up, back) unit vectors of the camera in world space."""
        back = self.direction
        ph = np.radians(self.phi)
        right = np.array([-np.sin(ph), np.cos(ph), 0.0])
        up = np.cross(back, right)
        return right, up, back

    def view_matrix(self) -> np.ndarray:
        r, u, b = self.basis()
        M = np.eye(4)
        M[0, :3], M[1, :3], M[2, :3] = r, u, b
        M[:3, 3] = -M[:3, :3] @ self.position
        return M

    def projection_matrix(self, aspect: float, near: float, far: float) -> np.ndarray:
        P = np.zeros((4, 4))
        if self.ortho:
            h = float(self.ortho_height or 2 * self.distance * np.tan(np.radians(self.fov_deg) / 2))
            w = h * aspect
            P[0, 0], P[1, 1] = 2 / w, 2 / h
            P[2, 2], P[2, 3], P[3, 3] = -2 / (far - near), -(far + near) / (far - near), 1.0
            return P
        f = 1.0 / np.tan(np.radians(self.fov_deg) / 2)
        P[0, 0], P[1, 1] = f / aspect, f
        P[2, 2], P[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
        P[3, 2] = -1.0
        return P

    def orbit(self, dtheta: float = 0.0, dphi: float = 0.0, zoom: float = 1.0) -> "Camera":
        """A copy turned by (dθ, dφ) degrees and with the distance multiplied by ``zoom``."""
        return Camera(float(np.clip(self.theta + dtheta, 0.0, 179.0)), (self.phi + dphi) % 360.0,
                      self.distance * zoom, tuple(self.target), self.fov_deg, self.ortho, self.ortho_height)


@dataclass
class Light:
    theta: float = 40.0
    phi: float = 130.0
    distance: float = 600.0
    intensity: float = 1.0
    directional: bool = False

    @property
    def direction(self) -> np.ndarray:
        return sph_to_vec_deg(self.theta, self.phi)

    def position(self, target=(0.0, 0.0, 0.0)) -> np.ndarray:
        return np.asarray(target, np.float64) + self.distance * self.direction


@dataclass
class Material:
    """A source of appearance: ``source`` is a kind of :data:`SOURCES`, ``path`` its dataset or model."""

    source: str
    path: str | None = None
    options: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.source not in SOURCES:
            raise InputError("material source", f"one of {', '.join(SOURCES)}", repr(self.source))

    def key(self) -> str:
        return json.dumps({"source": self.source, "path": None if self.path is None else str(self.path),
                           "options": self.options}, sort_keys=True, default=str)


@dataclass
class SceneObject:
    mesh: object = "armrest"            # shape name, dict spec or file path
    material: str = "original"          # a key of Scene.materials
    position: tuple = (0.0, 0.0, 0.0)
    rotation_deg: tuple = (0.0, 0.0, 0.0)   # about x, then y, then z
    scale: float = 1.0

    def model_matrix(self) -> np.ndarray:
        ax, ay, az = np.radians(self.rotation_deg)
        cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
        Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
        Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        M = np.eye(4)
        M[:3, :3] = Rz @ Ry @ Rx * float(self.scale)
        M[:3, 3] = self.position
        return M


@dataclass
class Scene:
    objects: list = field(default_factory=lambda: [SceneObject()])
    materials: dict = field(default_factory=dict)   # name -> Material
    camera: Camera = field(default_factory=Camera)
    light: Light = field(default_factory=Light)
    background: tuple = (0.08, 0.08, 0.09)
    exposure: float = 0.0                            # stops
    base: Path | None = None                         # folder that relative paths refer to

    # ------------------------------------------------------------------ construction
    @classmethod
    def single(cls, mesh="armrest", material: Material | None = None, camera: Camera | None = None,
               light: Light | None = None, **kw) -> "Scene":
        """One object wearing one material (named after its source)."""
        mats = {} if material is None else {material.source: material}
        name = material.source if material is not None else "original"
        return cls([SceneObject(mesh, name)], mats, camera or Camera(), light or Light(), **kw)

    def material(self, name: str) -> Material:
        if name not in self.materials:
            raise InputError("scene", f"a material named {name!r} (one of {sorted(self.materials)})", "none")
        return self.materials[name]

    def resolve(self, path) -> Path:
        p = Path(path)
        return p if p.is_absolute() or self.base is None else (self.base / p)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        return {"format": FORMAT, "version": VERSION,
                "objects": [{"mesh": o.mesh if not hasattr(o.mesh, "source") else o.mesh.source,
                             "material": o.material, "position": list(map(float, o.position)),
                             "rotation_deg": list(map(float, o.rotation_deg)), "scale": float(o.scale)}
                            for o in self.objects],
                "materials": {k: {"source": m.source, "path": None if m.path is None else str(m.path),
                                  "options": dict(m.options)} for k, m in self.materials.items()},
                "camera": {**asdict(self.camera), "target": list(map(float, self.camera.target))},
                "light": asdict(self.light), "background": list(map(float, self.background)),
                "exposure": float(self.exposure)}

    @classmethod
    def from_dict(cls, d: dict, base=None, name: str = "scene") -> "Scene":
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise InputError(name, f"a scene file (format {FORMAT!r})", repr(d.get("format") if isinstance(d, dict) else d))
        if int(d.get("version", 0)) > VERSION:
            raise InputError(name, f"scene version ≤ {VERSION}", str(d.get("version")))
        try:
            objs = [SceneObject(o.get("mesh", "armrest"), o.get("material", "original"),
                                tuple(o.get("position", (0, 0, 0))), tuple(o.get("rotation_deg", (0, 0, 0))),
                                float(o.get("scale", 1.0))) for o in d.get("objects", [])]
            mats = {k: Material(m["source"], m.get("path"), dict(m.get("options", {})))
                    for k, m in d.get("materials", {}).items()}
            cam = dict(d.get("camera", {}))
            if "target" in cam:
                cam["target"] = tuple(cam["target"])
            scene = cls(objs, mats, Camera(**cam), Light(**d.get("light", {})),
                        tuple(d.get("background", (0.08, 0.08, 0.09))), float(d.get("exposure", 0.0)),
                        None if base is None else Path(base))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(name, "a valid scene description", f"{type(exc).__name__}: {exc}") from exc
        for o in scene.objects:
            scene.material(o.material)
        return scene

    def save(self, path) -> Path:
        from ..core import atomic
        path = Path(path)
        atomic.write_json(path, self.to_dict())
        return path

    @classmethod
    def load(cls, path) -> "Scene":
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(path, "a scene file (JSON)", "no such file") from None
        except (OSError, ValueError) as exc:
            raise InputError(path, "a scene file (JSON)", f"unreadable ({exc})") from exc
        return cls.from_dict(d, path.parent, str(path))


def parse_triple(text, what: str):
    """'θ,φ,distance' (degrees, degrees, mm) → three floats."""
    try:
        a, b, c = (float(x) for x in str(text).split(","))
    except ValueError:
        raise InputError(what, "θ,φ,distance (degrees, degrees, mm)", repr(text)) from None
    return a, b, c


def parse_size(text, what: str = "--size"):
    """'WxH' → (W, H)."""
    try:
        w, h = (int(x) for x in str(text).lower().split("x"))
    except ValueError:
        raise InputError(what, "WIDTHxHEIGHT in pixels (e.g. 1280x720)", repr(text)) from None
    if w <= 0 or h <= 0 or w > 16384 or h > 16384:
        raise InputError(what, "a size between 1x1 and 16384x16384", repr(text))
    return w, h


# --------------------------------------------------------------------------- options (CLI, panel, demo)

@dataclass
class ViewOptions:
    """Defaults of a viewport picture, shared by ``btfstudio render``, the Compare panel and the demo."""

    mesh: object = "armrest"
    mesh_unit_mm: float = 1.0
    camera: tuple = (55.0, 250.0, 0.0)     # θ, φ (degrees), distance (mm; 0 = fit the mesh in the picture)
    light: tuple = (40.0, 130.0, 600.0)    # θ, φ (degrees), distance (mm)
    directional: bool = False
    intensity: float = 1.0
    size: tuple = (800, 600)               # W, H pixels
    exposure: float = 0.0                  # stops
    fov_deg: float = 30.0
    relight: str = "parallax"              # MRF: parallax | bump | displacement | none
    tiles: int = 4                         # tiles cut for the enlargement (0: none)
    seed: int = 0
    background: tuple = (0.08, 0.08, 0.09)


#: default compare panes (issue 15: original | PLM | PLM-C | MRF)
COMPARE_SOURCES = ("original", "plm", "plmc", "mrf")


def _mesh_spec(opts: ViewOptions):
    m = opts.mesh
    if isinstance(m, str) and Path(m).suffix and float(opts.mesh_unit_mm) != 1.0:
        return {"kind": "file", "path": m, "unit_mm": float(opts.mesh_unit_mm)}
    return m


def material_options(source: str, opts: ViewOptions, dataset=None) -> dict:
    """The source options a :class:`ViewOptions` implies."""
    o: dict = {}
    if source in ("original", "lm", "plm", "plmc"):
        o["tiles"] = int(opts.tiles)
        o["seed"] = int(opts.seed)
    if source == "mrf":
        o["relight"] = opts.relight
        o["seed"] = int(opts.seed)
    if dataset is not None and source in ("lm", "plm", "plmc", "mrf"):
        o["dataset"] = str(dataset)
    return o


def build_scene(materials: dict, opts: ViewOptions | None = None, material: str | None = None) -> Scene:
    """A one-object scene wearing ``material`` (default: the first of ``materials``) set up by ``opts``;
    a camera distance of 0 fits the mesh in the picture."""
    from .mesh import make_mesh
    opts = opts or ViewOptions()
    spec = _mesh_spec(opts)
    th, ph, dist = (float(x) for x in opts.camera)
    if dist <= 0:
        m = make_mesh(spec)
        centre = m.bounds().mean(0)
        r_, u_, b_ = Camera(th, ph, 1.0).basis()
        q = m.positions.astype(np.float64) - centre
        x, y, z = np.abs(q @ r_).max(), np.abs(q @ u_).max(), np.abs(q @ b_).max()
        tv = np.tan(np.radians(opts.fov_deg) / 2)
        th_ = tv * opts.size[0] / opts.size[1]
        dist = 1.1 * (max(x / th_, y / tv) + z)
        centre = tuple(float(c) for c in centre)
    else:
        centre = (0.0, 0.0, 0.0)
    cam = Camera(th, ph, dist, centre, float(opts.fov_deg))
    lt, lp, ld = (float(x) for x in opts.light)
    light = Light(lt, lp, ld, float(opts.intensity), bool(opts.directional))
    name = material or next(iter(materials), "original")
    return Scene([SceneObject(spec, name)], dict(materials), cam, light, tuple(opts.background), float(opts.exposure))


def compare_scene(dataset, sources=COMPARE_SOURCES, opts: ViewOptions | None = None) -> tuple[Scene, list]:
    """A scene whose materials are ``sources`` of one dataset (its latest model of each kind), each model
    checked against the dataset's size. Returns (scene, [(source, reason) skipped for want of a model])."""
    from .sources import _model_dir
    opts = opts or ViewOptions()
    ds = Path(dataset)
    mats, skipped = {}, []
    for s in sources:
        if s in ("original", "plain"):
            mats[s] = Material(s, str(ds), material_options(s, opts))
            continue
        try:
            d = _model_dir(ds, s)
        except InputError as exc:
            skipped.append((s, str(exc)))
            continue
        mats[s] = Material(s, str(d), material_options(s, opts, ds))
    return build_scene(mats, opts), skipped
