"""Session designs: conditions (material × source × scene), a protocol, and each observer's trials.

A design is data (a JSON file, :func:`load_design`)::

    {"name": "leather models", "protocol": "2afc-reference",
     "materials": [{"id": "leather", "dataset": "material.btfd",
                    "sources": [{"id": "original", "kind": "original"},
                                {"id": "plm", "kind": "model", "model": "material.btfd/derived/model-plm/001"}]}],
     "scenes": [{"id": "s0", "view": [30, 0], "light": [45, 90], "size": 128}],
     "trials": 60, "pairs": "balanced", "catch": 4, "catch_kind": "wrong", "practice": 2, "seed": 0}

A scene is the flat sample seen from ``view`` and lit from ``light`` (both [θ, φ] in degrees), ``size``
pixels square (or [W, H]); a scene that names a ``mesh`` (a shape of the viewport: armrest, sphere,
cylinder, torus, plane, a dict ``{"kind": shape, ...}``, or an OBJ/PLY/glTF file) is a 3D object instead:
the camera at ``view`` (or ``camera``: [θ, φ] or [θ, φ, distance mm]; no distance fits the object in the
picture), a point light from ``light`` at ``light_distance`` mm (default 600; ``"directional": true``
for a distant light), on the ``background`` (linear RGB). Such designs are rendered by the 'scene'
renderer (the viewport's, registered by the command line and the workstation) unless they name another.

Conditions are every material × source × scene (id ``material/source/scene``); a **group** is one
material × scene, and a trial only ever compares conditions of one group. The reference source (default
``original``) is the reference image of its group.

Protocols (:data:`PROTOCOLS`):

* ``2afc-reference``: the reference above two candidates, "which matches the reference better?"; the
  candidates are all the group's sources, the original too (a hidden reference, which anchors 0 JOD);
* ``2afc-noreference``: two images, "which one is the real material?", the original against one model;
* ``rating``: the reference beside one stimulus, rated 1 (very different) to 5 (identical).

Pairs are ``balanced`` (every pair of a group equally often per observer, the remainder drawn per
observer) or ``asap`` (active selection by expected information gain, :mod:`.active`). Left/right and
order are randomised per observer from :func:`observer_seed` (design seed × observer id). Catch trials
(``catch_kind``): ``wrong`` shows the original against a grossly distorted copy (one right answer: an
attentive observer never misses it); ``identical`` shows one stimulus twice (no right answer; measures
side bias); ``both`` alternates.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["PROTOCOLS", "PAIR_MODES", "CATCH_KINDS", "SOURCE_KINDS", "DesignOptions", "Condition", "Group",
           "Design", "Trial", "load_design", "design_from_dict", "observer_seed", "plan_trials",
           "balanced_items", "RATING_LEVELS", "size_wh", "scene_has_mesh"]

PROTOCOLS = ("2afc-reference", "2afc-noreference", "rating")
PAIR_MODES = ("balanced", "asap")
CATCH_KINDS = ("wrong", "identical", "both")
SOURCE_KINDS = ("original", "model", "distorted")
RATING_LEVELS = (1, 2, 3, 4, 5)

PROMPTS = {"2afc-reference": "Which of the two lower images matches the reference above better?",
           "2afc-noreference": "Which of the two images is the real material?",
           "rating": "How well does the right image match the reference on the left? 1 = very different, "
                     "5 = identical"}
KEYS = {"2afc-reference": "←  left     → right", "2afc-noreference": "←  left     → right",
        "rating": "keys 1 2 3 4 5"}


@dataclass
class DesignOptions:
    """Defaults of a session design (the CLI, the Sessions panel and :func:`design_from_dict` share them).

    Attributes
    ----------
    protocol : one of :data:`PROTOCOLS`.
    trials : test trials per observer (catch and practice trials come on top).
    pairs : 'balanced' or 'asap'.
    asap_batch : trials planned at once by the active selection.
    catch : catch trials per observer; catch_kind one of :data:`CATCH_KINDS`.
    catch_distortion : how the grossly wrong catch stimulus is made (:data:`.stimuli.DISTORTIONS`).
    practice : practice trials at the start (stored, never analysed).
    seed : seed of every random step of the design (per-observer seeds derive from it).
    size : stimulus side in pixels when a scene gives none (None: the material's measured size; the
        measured original is centre-cropped to a smaller size, never enlarged); [W, H] for a rectangle.
    reference : the source id that is the reference / original.
    renderer : the stimulus renderer (:func:`.stimuli.get_renderer`); 'sample' = the flat sample;
        a design whose scenes name a mesh and that names no renderer gets 'scene' (the viewport's).
    render : 'ahead' (every stimulus rendered by ``session new``) or 'live' (rendered at the trial,
        the frame time logged).
    blank_ms : blank (grey) interval between trials.
    time_limit_ms : presentation time limit (None: until the answer).
    surround : the neutral grey of the surround, 8-bit sRGB code.
    """

    protocol: str = "2afc-reference"
    trials: int = 60
    pairs: str = "balanced"
    asap_batch: int = 5
    catch: int = 4
    catch_kind: str = "wrong"
    catch_distortion: str = "scramble"
    practice: int = 2
    seed: int = 0
    size: int | None = None
    reference: str = "original"
    renderer: str = "sample"
    render: str = "ahead"
    blank_ms: int = 500
    time_limit_ms: int | None = None
    surround: int = 128


@dataclass
class Condition:
    id: str
    material: str
    source: str
    scene: str
    group: str
    spec: dict              # {"material": {...}, "source": {...}, "scene": {...}} handed to the renderer
    is_reference: bool = False


@dataclass
class Group:
    id: str
    material: str
    scene: str
    conditions: list        # condition ids, the reference first
    reference: str          # condition id of the reference


@dataclass
class Design:
    name: str
    options: DesignOptions
    materials: list
    scenes: list
    conditions: dict = field(default_factory=dict)   # id -> Condition (ordered)
    groups: dict = field(default_factory=dict)       # id -> Group
    instructions: str = ""
    base: str = ""                                   # folder relative paths were resolved against

    @property
    def protocol(self) -> str:
        return self.options.protocol

    def to_dict(self) -> dict:
        return {"name": self.name, **asdict(self.options), "materials": self.materials, "scenes": self.scenes,
                "instructions": self.instructions}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, sort_keys=True)

    def prompt(self) -> str:
        return PROMPTS[self.protocol]

    def items(self) -> list[tuple]:
        """The test items of one round: (group, a, b) condition-id pairs, or (group, a, None) for rating."""
        out = []
        for g in self.groups.values():
            ref = g.reference
            others = [c for c in g.conditions if c != ref]
            if self.protocol == "2afc-reference":
                cs = g.conditions
                out += [(g.id, cs[i], cs[j]) for i in range(len(cs)) for j in range(i + 1, len(cs))]
            elif self.protocol == "2afc-noreference":
                out += [(g.id, ref, c) for c in others]
            else:
                out += [(g.id, c, None) for c in g.conditions]
        return out


@dataclass
class Trial:
    """One planned trial of one observer. ``left``/``right`` are condition ids (``right`` None for a rating
    trial), ``reference`` the reference condition shown (None without reference). ``kind`` is 'test',
    'catch-wrong' or 'catch-identical'; ``block`` 'practice' or 'main'; ``correct`` the right answer of a
    wrong-catch trial and, without reference, the side of the original ('left'/'right'), else None."""

    observer: str
    index: int
    block: str
    kind: str
    group: str
    left: str
    right: str | None
    reference: str | None
    correct: str | None = None

    def to_row(self) -> dict:
        return asdict(self)


def _fail(src, expected, found):
    raise InputError(src, expected, found)


def _num(v, src, what, lo=None, hi=None, integer=False):
    try:
        x = int(v) if integer else float(v)
        if integer and float(v) != x:
            raise ValueError
    except (TypeError, ValueError):
        _fail(src, f"{what}: {'an integer' if integer else 'a number'}", repr(v))
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        _fail(src, f"{what} in [{lo}, {hi}]", repr(v))
    return x


def _pair(v, src, what):
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        _fail(src, f"{what}: [θ, φ] in degrees", repr(v))
    t = _num(v[0], src, f"{what} θ", 0, 90)
    p = _num(v[1], src, f"{what} φ")
    return [t, p]


def _resolve(path, base: Path) -> str:
    p = Path(path).expanduser()
    return str(p if p.is_absolute() else (base / p).resolve())


def _size(v, src, what):
    """A stimulus size: a side (int) or [W, H]."""
    if isinstance(v, (list, tuple)):
        if len(v) != 2:
            _fail(src, f"{what}: a side in pixels or [W, H]", repr(v))
        return [_num(v[0], src, f"{what} W", 8, 4096, True), _num(v[1], src, f"{what} H", 8, 4096, True)]
    return _num(v, src, what, 8, 4096, True)


def size_wh(size) -> tuple[int, int] | None:
    """(W, H) of a scene's ``size`` (a side or [W, H]); None for none."""
    if size is None:
        return None
    if isinstance(size, (list, tuple)):
        return int(size[0]), int(size[1])
    return int(size), int(size)


def _mesh(v, src, what, base: Path):
    """A scene's mesh: a shape name (kept), a file (resolved), or a dict (its 'path' resolved)."""
    if isinstance(v, dict):
        m = dict(v)
        if m.get("path"):
            m["path"] = _resolve(m["path"], base)
        return m
    if not isinstance(v, str) or not v:
        _fail(src, f"{what}: a shape name, a mesh file or a dict", repr(v))
    return _resolve(v, base) if (Path(v).suffix or "/" in v) else v


def scene_has_mesh(scene: dict) -> bool:
    return scene.get("mesh") is not None


def design_from_dict(d: dict, base=".", source: str = "design") -> Design:
    """Validate a design dict (see the module doc) and expand its conditions and groups.

    Relative paths are resolved against ``base``; errors name ``source`` (the design file)."""
    if not isinstance(d, dict):
        _fail(source, "a JSON object", type(d).__name__)
    base = Path(base)
    known = {f.name for f in fields(DesignOptions)} | {"name", "materials", "scenes", "instructions"}
    unknown = sorted(set(d) - known)
    if unknown:
        _fail(source, f"only the keys {sorted(known)}", f"unknown {unknown}")
    opts = DesignOptions()
    for f in fields(DesignOptions):
        if f.name in d and d[f.name] is not None:
            setattr(opts, f.name, d[f.name])
    if opts.protocol not in PROTOCOLS:
        _fail(source, f"protocol one of {PROTOCOLS}", repr(opts.protocol))
    if opts.pairs not in PAIR_MODES:
        _fail(source, f"pairs one of {PAIR_MODES}", repr(opts.pairs))
    if opts.catch_kind not in CATCH_KINDS:
        _fail(source, f"catch_kind one of {CATCH_KINDS}", repr(opts.catch_kind))
    if opts.render not in ("ahead", "live"):
        _fail(source, "render 'ahead' or 'live'", repr(opts.render))
    if opts.pairs == "asap" and opts.protocol == "rating":
        _fail(source, "pairs 'balanced' for the rating protocol (active selection picks pairs)", "'asap'")
    opts.trials = _num(opts.trials, source, "trials", 1, 100000, True)
    opts.catch = _num(opts.catch, source, "catch", 0, 10000, True)
    opts.practice = _num(opts.practice, source, "practice", 0, 1000, True)
    opts.asap_batch = _num(opts.asap_batch, source, "asap_batch", 1, 1000, True)
    opts.seed = _num(opts.seed, source, "seed", 0, 2 ** 63 - 1, True)
    if opts.size is not None:
        opts.size = _size(opts.size, source, "size")
    opts.blank_ms = _num(opts.blank_ms, source, "blank_ms", 0, 60000, True)
    opts.surround = _num(opts.surround, source, "surround", 0, 255, True)
    if opts.time_limit_ms is not None:
        opts.time_limit_ms = _num(opts.time_limit_ms, source, "time_limit_ms", 1, 10 ** 7, True)
    from .stimuli import DISTORTIONS
    if opts.catch_distortion not in DISTORTIONS:
        _fail(source, f"catch_distortion one of {sorted(DISTORTIONS)}", repr(opts.catch_distortion))

    mats = d.get("materials")
    if not isinstance(mats, list) or not mats:
        _fail(source, "'materials': a non-empty list", repr(mats))
    scenes = d.get("scenes") or [{"id": "s0", "view": [0, 0], "light": [45, 0]}]
    if not isinstance(scenes, list):
        _fail(source, "'scenes': a list", repr(scenes))
    materials_out, scenes_out = [], []
    for k, sc in enumerate(scenes):
        if not isinstance(sc, dict):
            _fail(source, f"scene {k}: an object", repr(sc))
        s = dict(sc)
        s["id"] = str(s.get("id", f"s{k}"))
        s["view"] = _pair(s.get("view", [0, 0]), source, f"scene {s['id']} view")
        s["light"] = _pair(s.get("light", [45, 0]), source, f"scene {s['id']} light")
        sz = s.get("size", opts.size)
        s["size"] = None if sz is None else _size(sz, source, f"scene {s['id']} size")
        if "exposure" in s and s["exposure"] is not None:
            s["exposure"] = _num(s["exposure"], source, f"scene {s['id']} exposure (stops)", -30, 30)
        if s.get("mesh") is not None:
            s["mesh"] = _mesh(s["mesh"], source, f"scene {s['id']} mesh", base)
            if s.get("camera") is not None:
                c = s["camera"]
                if not isinstance(c, (list, tuple)) or len(c) not in (2, 3):
                    _fail(source, f"scene {s['id']} camera: [θ, φ] or [θ, φ, distance mm]", repr(c))
                s["camera"] = [_num(c[0], source, f"scene {s['id']} camera θ", 0, 179),
                               _num(c[1], source, f"scene {s['id']} camera φ")] + \
                              ([_num(c[2], source, f"scene {s['id']} camera distance", 0, 1e7)] if len(c) == 3 else [])
            if s.get("light_distance") is not None:
                s["light_distance"] = _num(s["light_distance"], source, f"scene {s['id']} light_distance (mm)",
                                           1e-3, 1e7)
            if s.get("background") is not None:
                b = s["background"]
                if not isinstance(b, (list, tuple)) or len(b) != 3:
                    _fail(source, f"scene {s['id']} background: linear [r, g, b]", repr(b))
                s["background"] = [_num(x, source, f"scene {s['id']} background", 0, 1e3) for x in b]
        else:
            extra = sorted(k for k in ("camera", "light_distance", "directional", "background") if k in s)
            if extra:
                _fail(source, f"scene {s['id']}: {extra} only with a 'mesh' (a flat-sample scene has view and "
                      f"light)", "no mesh")
        scenes_out.append(s)
    if len({s["id"] for s in scenes_out}) != len(scenes_out):
        _fail(source, "unique scene ids", str([s["id"] for s in scenes_out]))
    if d.get("renderer") is None and any(scene_has_mesh(s) for s in scenes_out):
        opts.renderer = "scene"   # objects need the viewport's renderer
    conditions, groups = {}, {}
    for k, m in enumerate(mats):
        if not isinstance(m, dict):
            _fail(source, f"material {k}: an object", repr(m))
        m = dict(m)
        m["id"] = str(m.get("id", f"m{k}"))
        if m.get("dataset"):
            m["dataset"] = _resolve(m["dataset"], base)
        elif m.get("preset"):
            from ..materials import PRESETS
            if m["preset"] not in PRESETS:
                _fail(source, f"material {m['id']}: preset one of {PRESETS}", repr(m["preset"]))
            m["seed"] = _num(m.get("seed", 0), source, f"material {m['id']} seed", 0, 2 ** 31, True)
            m["size"] = _num(m.get("size", 64), source, f"material {m['id']} size", 8, 4096, True)
        else:
            _fail(source, f"material {m['id']}: a 'dataset' path or a procedural 'preset'", "neither")
        srcs = m.get("sources") or []
        if not isinstance(srcs, list) or len(srcs) < 2:
            _fail(source, f"material {m['id']}: 'sources', a list of at least two (the original and a model)",
                  repr(srcs))
        out_src = []
        for j, s in enumerate(srcs):
            if not isinstance(s, dict):
                _fail(source, f"material {m['id']} source {j}: an object", repr(s))
            s = dict(s)
            s["id"] = str(s.get("id", f"src{j}"))
            kind = s.get("kind", "original" if s["id"] == opts.reference else "model")
            if kind not in SOURCE_KINDS:
                _fail(source, f"source {s['id']}: kind one of {SOURCE_KINDS}", repr(kind))
            s["kind"] = kind
            if kind == "model":
                if not s.get("model"):
                    _fail(source, f"source {s['id']}: 'model', a model folder", "none")
                s["model"] = _resolve(s["model"], base)
            if kind == "distorted":
                if s.get("distortion") not in DISTORTIONS:
                    _fail(source, f"source {s['id']}: distortion one of {sorted(DISTORTIONS)}",
                          repr(s.get("distortion")))
                s["strength"] = _num(s.get("strength", 1.0), source, f"source {s['id']} strength", 0, 100)
                s.setdefault("of", opts.reference)
            out_src.append(s)
        ids = [s["id"] for s in out_src]
        if len(set(ids)) != len(ids):
            _fail(source, f"material {m['id']}: unique source ids", str(ids))
        if opts.reference not in ids:
            _fail(source, f"material {m['id']}: the reference source {opts.reference!r} among its sources", str(ids))
        ref_src = next(s for s in out_src if s["id"] == opts.reference)
        if ref_src["kind"] != "original":
            _fail(source, f"reference source {opts.reference!r} of kind 'original'", repr(ref_src["kind"]))
        for s in out_src:
            if s["kind"] == "distorted" and s["of"] not in ids:
                _fail(source, f"source {s['id']}: 'of' naming a source of {m['id']}", repr(s["of"]))
        m["sources"] = out_src
        materials_out.append(m)
        mat_spec = {k2: v for k2, v in m.items() if k2 != "sources"}
        order = [opts.reference] + [i for i in ids if i != opts.reference]
        for sc in scenes_out:
            gid = f"{m['id']}/{sc['id']}"
            members = []
            for sid in order:
                s = next(x for x in out_src if x["id"] == sid)
                cid = f"{m['id']}/{sid}/{sc['id']}"
                spec = {"material": mat_spec, "source": s, "scene": sc}
                if s["kind"] == "distorted":
                    spec["base_source"] = next(x for x in out_src if x["id"] == s["of"])
                conditions[cid] = Condition(cid, m["id"], sid, sc["id"], gid, spec, sid == opts.reference)
                members.append(cid)
            groups[gid] = Group(gid, m["id"], sc["id"], members, members[0])
    if len({m["id"] for m in materials_out}) != len(materials_out):
        _fail(source, "unique material ids", str([m["id"] for m in materials_out]))
    des = Design(str(d.get("name", "session")), opts, materials_out, scenes_out, conditions, groups,
                 str(d.get("instructions", "")), str(base))
    if not des.items():
        _fail(source, "at least one trial item", "none")
    return des


def load_design(path) -> Design:
    """Read and validate a design JSON file (relative paths are relative to its folder)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, "a session design JSON file", "no such file") from None
    except (OSError, ValueError) as exc:
        raise InputError(path, "a session design JSON file", f"unreadable ({exc})") from None
    return design_from_dict(d, path.resolve().parent, str(path))


def observer_seed(design_seed: int, observer: str) -> int:
    """The seed of one observer's randomisation: a hash of (design seed, observer id)."""
    h = hashlib.sha256(f"{int(design_seed)}:{observer}".encode()).digest()
    return int.from_bytes(h[:8], "little") >> 1


def catch_condition_ids(design: Design, group: str) -> dict:
    """Ids of a group's catch stimuli: {'wrong': id} (the distorted original)."""
    g = design.groups[group]
    return {"wrong": f"{g.material}/catch-{design.options.catch_distortion}/{g.scene}"}


def balanced_items(items: list, n: int, rng: np.random.Generator) -> list:
    """``n`` items drawn as balanced as possible: every item ⌊n/len⌋ times, the remainder without
    replacement at random; the order shuffled."""
    reps, rem = divmod(n, len(items))
    out = list(items) * reps
    if rem:
        out += [items[k] for k in rng.choice(len(items), rem, replace=False)]
    order = rng.permutation(len(out))
    return [out[k] for k in order]


def _sides(a, b, swap: bool):
    return (b, a) if swap else (a, b)


def make_trial(design: Design, observer: str, index: int, block: str, item: tuple, swap: bool) -> Trial:
    gid, a, b = item
    g = design.groups[gid]
    if design.protocol == "rating":
        return Trial(observer, index, block, "test", gid, a, None, g.reference)
    left, right = _sides(a, b, swap)
    ref = g.reference if design.protocol == "2afc-reference" else None
    correct = None
    if design.protocol == "2afc-noreference":
        correct = "left" if left == g.reference else "right"
    return Trial(observer, index, block, "test", gid, left, right, ref, correct)


def make_catch(design: Design, observer: str, index: int, block: str, gid: str, kind: str,
               rng: np.random.Generator) -> Trial:
    g = design.groups[gid]
    wrong = catch_condition_ids(design, gid)["wrong"]
    ref = g.reference if design.protocol in ("2afc-reference", "rating") else None
    if design.protocol == "rating":
        # a rating catch: the grossly wrong stimulus (an attentive observer rates it 1 or 2)
        return Trial(observer, index, block, "catch-wrong", gid, wrong, None, ref, "low")
    if kind == "identical":
        return Trial(observer, index, block, "catch-identical", gid, g.reference, g.reference, ref, None)
    swap = bool(rng.integers(2))
    left, right = _sides(g.reference, wrong, swap)
    return Trial(observer, index, block, "catch-wrong", gid, left, right, ref,
                 "left" if left == g.reference else "right")


def catch_plan(design: Design, observer: str) -> tuple[set, list]:
    """Positions (in the main block, 0-based among all main trials) and kinds of the catch trials."""
    o = design.options
    rng = np.random.default_rng([observer_seed(o.seed, observer), 1])
    total = o.trials + o.catch
    if o.catch == 0:
        return set(), []
    lo = min(2, total - o.catch)   # no catch trial among the first two main trials
    pos = sorted(int(p) for p in rng.choice(np.arange(lo, total), o.catch, replace=False))
    kinds = [("wrong" if k % 2 == 0 else "identical") if o.catch_kind == "both" else o.catch_kind
             for k in range(o.catch)]
    groups = list(design.groups)
    gsel = [groups[int(k)] for k in rng.integers(0, len(groups), o.catch)]
    return set(pos), list(zip(pos, kinds, gsel))


def plan_practice(design: Design, observer: str) -> list[Trial]:
    o = design.options
    rng = np.random.default_rng([observer_seed(o.seed, observer), 2])
    items = design.items()
    out = []
    for k in range(o.practice):
        item = items[int(rng.integers(len(items)))]
        out.append(make_trial(design, observer, k, "practice", item, bool(rng.integers(2))))
    return out


def plan_trials(design: Design, observer: str) -> list[Trial]:
    """Every trial of one observer for a balanced design: practice, then test and catch trials in a
    per-observer random order with randomised sides. Deterministic in (design, observer id)."""
    o = design.options
    if o.pairs != "balanced":
        raise InputError("plan_trials", "a balanced design (asap trials are planned as answers arrive)",
                         repr(o.pairs))
    trials = plan_practice(design, observer)
    rng = np.random.default_rng([observer_seed(o.seed, observer), 0])
    items = balanced_items(design.items(), o.trials, rng)
    # sides: each pair alternates between its presentations, the first side random
    first = {}
    swaps = []
    for it in items:
        key = it
        if key not in first:
            first[key] = bool(rng.integers(2))
            swaps.append(first[key])
        else:
            first[key] = not first[key]
            swaps.append(first[key])
    pos, catches = catch_plan(design, observer)
    cmap = {p: (k, g) for p, k, g in catches}
    main, it = [], iter(zip(items, swaps))
    crng = np.random.default_rng([observer_seed(o.seed, observer), 3])
    for p in range(o.trials + o.catch):
        idx = len(trials) + p
        if p in cmap:
            kind, g = cmap[p]
            main.append(make_catch(design, observer, idx, "main", g, kind, crng))
        else:
            item, swap = next(it)
            main.append(make_trial(design, observer, idx, "main", item, swap))
    return trials + main


def dataset_sources(dataset_path) -> list[dict]:
    """The sources a dataset offers a session: its original and the latest version of every stored model
    of a registered kind (``derived/model-*``), as design source entries."""
    from ..models.registry import kind_of_meta
    from ..store import open_dataset
    out = [{"id": "original", "kind": "original", "label": "original (measured)"}]
    with open_dataset(dataset_path) as ds:
        for name in ds.derived_names():
            if not name.startswith("model-"):
                continue
            versions = ds.derived_versions(name)
            if not versions:
                continue
            d = ds.load_derived(name, versions[-1])
            k = kind_of_meta(d.meta)
            if k is None:
                continue
            out.append({"id": name[len("model-"):], "kind": "model", "model": str(d.path),
                        "label": f"{name} v{versions[-1]} ({k.name})"})
    return out


def design_for_dataset(dataset_path, sources: list[dict], options: DesignOptions, *, view=(0.0, 0.0),
                       light=(45.0, 0.0), name: str = "session", material: str | None = None,
                       instructions: str = "", mesh=None) -> dict:
    """A design dict over one dataset and one scene (what the Sessions panel builds): the flat sample, or
    with ``mesh`` (a shape name or file) that object seen from ``view`` (the 'scene' renderer)."""
    d = asdict(options)
    scene = {"id": "s0", "view": [float(view[0]), float(view[1])], "light": [float(light[0]), float(light[1])]}
    if mesh:
        scene["mesh"] = mesh
        scene["id"] = Path(str(mesh)).stem if (Path(str(mesh)).suffix or "/" in str(mesh)) else str(mesh)
        if options.renderer == DesignOptions.renderer:
            d["renderer"] = "scene"
    d.update(name=name, instructions=instructions,
             materials=[{"id": material or Path(dataset_path).stem, "dataset": str(Path(dataset_path).resolve()),
                         "sources": [{k: v for k, v in s.items() if k != "label"} for s in sources]}],
             scenes=[scene])
    return d
