"""Batch plans: which materials, which stages, which options (a TOML file).

A plan is data, read from TOML (:func:`load_plan`) or built in code (:func:`plan_from_dict`)::

    workdir = "lab.batch"            # parts, journal, datasets made here (default: <plan stem>.batch)

    [options]                        # BatchOptions: how the work is cut and run
    threads = 0                      # numba/BLAS threads per task (0: cores / workers)
    frames_per_task = 32             # rectification: frames per task
    views_per_block = 1              # segmentation features: views (all their lights) per task

    [[sources]]                      # a virtual material, simulated
    name = "leather"
    virtual = "leather"              # a preset of btfstudio.core.materials
    size = 64
    directions = "bonn81"            # or view_directions / light_directions
    seed = 0

    [[sources]]                      # a capture session (journal.jsonl + frames/), rectified
    name = "run-03"
    session = "captures/run-03"

    [[sources]]                      # an existing dataset: its products are added to it
    name = "wool"
    dataset = "data/wool.btfd"

    [[sources]]                      # an importable folder or file (UTIA, UBO2003, UBO2014)
    name = "wood"
    import = "downloads/wood"        # format detected, or format = "utia"

    [stages.segment]                 # stages in any order; they run in pipeline order
    clusters = "auto"
    [stages.plm]
    refine = 3
    [stages.mrf]
    kind = "car2d"
    [stages.render]
    models = ["plm", "mrf"]
    frames = [[0, 0, 45, 90], [60, 0, 45, 270]]    # θv, φv, θl, φl in degrees

Relative paths are relative to the plan file. Every option of a stage is checked here, before any
work starts, against the options of the core function it runs (an unknown key is an
:class:`~btfstudio.core.errors.InputError` naming the plan and the key).
"""
from __future__ import annotations

import os
import re
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from ..core.errors import InputError
from ..core.options import as_dict

#: Stages a plan may list, in the order they run for a material (the source stage comes first).
STAGES = ("segment", "lm", "plm", "plmc", "mrf", "render")
#: The first stage of a material, by source kind.
SOURCE_STAGES = {"virtual": "simulate", "session": "rectify", "dataset": "check", "import": "import"}
SOURCE_KINDS = tuple(SOURCE_STAGES)
#: Option tables that configure a source stage instead of adding a stage.
SOURCE_OPTION_TABLES = ("simulate", "rectify", "import")
FIT_KINDS = ("lm", "plm", "plmc")
MRF_KINDS = ("car2d", "car3d", "gmrf")

_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")

_SEGMENT_KEYS = ("mask", "clusters", "bins", "ranges", "window", "step", "scale", "pca_window", "energy", "eigen_power",
                 "auto_method", "k_min", "k_max", "max_size", "variance_fraction", "seed", "n_init", "max_iter")
_MRF_KEYS = ("kind", "kinds", "n_levels", "orders", "psis", "gmrf_radius", "gmrf_method", "domain", "match",
             "structure", "range_tile", "range_tiles", "tiling_method", "relight", "relight_strength", "seed")
_RENDER_KEYS = ("models", "frames", "size", "seed", "tiles", "exposure")
_SIMULATE_KEYS = ("shadows", "masking", "subsurface", "interreflection", "step_px", "shadow_softness_px", "dtype")
_RECTIFY_EXTRA = ("demosaic", "colour", "flat", "dark", "normalise_exposure", "views", "lights", "dtype",
                  "material", "direction_tol_deg", "orientation_margin", "lens")
_IMPORT_KEYS = ("size", "resize", "dtype", "quality", "remove_cosine", "apply_rgb_scale", "light_batch")


@dataclass
class BatchOptions:
    """How a batch is cut into tasks and run (the defaults of the CLI, the Batch panel and the plan).

    Attributes
    ----------
    threads : int
        Numba and BLAS threads of one task; 0 = the machine's cores divided by the workers on it (so
        workers × threads = cores); in process, all cores.
    frames_per_task : int
        Rectification: raw frames per task (one raw frame decoded at a time; the task holds only its
        rectified images).
    views_per_block : int
        Segmentation features: views per task (each view's reflectance field is one contiguous read).
    memory_limit : str
        Memory of one local worker (dask's ``memory_limit``; 'auto' = the machine's memory / workers).
    """

    threads: int = 0
    frames_per_task: int = 32
    views_per_block: int = 1
    memory_limit: str = "auto"

    def check(self, source="batch options") -> "BatchOptions":
        for k in ("frames_per_task", "views_per_block"):
            if int(getattr(self, k)) < 1:
                raise InputError(source, f"{k} ≥ 1", repr(getattr(self, k)))
        if int(self.threads) < 0:
            raise InputError(source, "threads ≥ 0 (0 = cores / workers)", repr(self.threads))
        return self


@dataclass
class Source:
    """One material of a plan: where its images come from."""

    name: str
    kind: str                      # virtual | session | dataset | import
    path: str | None = None        # session folder, dataset folder, import source (absolute)
    preset: str | None = None      # virtual: the material preset
    size: int = 64                 # virtual: pixels per sample width
    views: str = "bonn81"          # virtual: view sampling name
    lights: str = "bonn81"         # virtual: light sampling name
    seed: int = 0                  # virtual: material seed
    format: str | None = None      # import: utia | ubo2003 | ubo2014 (None: detected)
    out: str | None = None         # virtual, session, import: the dataset to make (default WORKDIR/NAME/NAME.btfd)

    @property
    def source_stage(self) -> str:
        return SOURCE_STAGES[self.kind]

    def describe(self) -> str:
        if self.kind == "virtual":
            return f"virtual {self.preset} {self.size}² {self.views}×{self.lights} seed {self.seed}"
        return f"{self.kind} {self.path}"


@dataclass
class Plan:
    """A batch plan: sources × stages with options, and where the work goes."""

    sources: list
    stages: dict                   # stage name -> options dict, in pipeline order
    workdir: str
    options: BatchOptions = field(default_factory=BatchOptions)
    source_options: dict = field(default_factory=dict)   # simulate / rectify / import options
    path: str | None = None        # the plan file

    @property
    def stage_names(self) -> list[str]:
        return list(self.stages)

    def columns(self) -> list[str]:
        """The report's stage columns: 'source' then the plan's stages."""
        return ["source"] + self.stage_names

    def to_dict(self) -> dict:
        return {"workdir": self.workdir, "options": asdict(self.options),
                "sources": [asdict(s) for s in self.sources], "stages": self.stages,
                "source_options": self.source_options, "path": self.path}


def load_plan(path) -> Plan:
    """Read and check a TOML plan (see the module docstring)."""
    try:
        import tomllib
    except ModuleNotFoundError:   # Python 3.10
        import tomli as tomllib
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "a batch plan (TOML file)", "no such file" if not p.exists() else "a folder")
    try:
        data = tomllib.loads(p.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(p, "a batch plan in TOML", f"unreadable TOML ({exc})") from exc
    return plan_from_dict(data, base=p.parent, source=str(p), default_workdir=p.with_suffix(".batch"))


def _abs(base: Path, value) -> str:
    q = Path(os.path.expanduser(str(value)))
    return str((q if q.is_absolute() else base / q).resolve())


def plan_from_dict(data: dict, *, base=".", source: str = "batch plan", default_workdir=None) -> Plan:
    """A :class:`Plan` from its dict form (the TOML's content); relative paths against ``base``."""
    base = Path(base)
    if not isinstance(data, dict):
        raise InputError(source, "a table of workdir, options, sources and stages", type(data).__name__)
    unknown = sorted(set(data) - {"workdir", "options", "sources", "stages"})
    if unknown:
        raise InputError(source, "top-level keys workdir, options, sources, stages", ", ".join(unknown))
    opts = data.get("options", {}) or {}
    known = {f.name for f in fields(BatchOptions)}
    bad = sorted(set(opts) - known)
    if bad:
        raise InputError(f"{source} [options]", f"keys among {', '.join(sorted(known))}", ", ".join(bad))
    options = BatchOptions(**opts).check(f"{source} [options]")
    raw_sources = data.get("sources") or []
    if not isinstance(raw_sources, list) or not raw_sources:
        raise InputError(source, "at least one [[sources]] entry", "none")
    sources, names = [], set()
    for i, s in enumerate(raw_sources):
        src = _source(s, base, f"{source} [[sources]] #{i + 1}")
        if src.name in names:
            raise InputError(f"{source} [[sources]] #{i + 1}", "a name used by no other source", repr(src.name))
        names.add(src.name)
        sources.append(src)
    raw_stages = data.get("stages", {}) or {}
    if not isinstance(raw_stages, dict):
        raise InputError(source, "a [stages] table", type(raw_stages).__name__)
    bad = sorted(set(raw_stages) - set(STAGES) - set(SOURCE_OPTION_TABLES))
    if bad:
        raise InputError(f"{source} [stages]", f"stages among {', '.join(STAGES + SOURCE_OPTION_TABLES)}",
                         ", ".join(bad))
    stages = {}
    for name in STAGES:
        if name in raw_stages:
            stages[name] = check_stage_options(name, raw_stages[name] or {}, f"{source} [stages.{name}]", base)
    src_opts = {name: check_stage_options(name, raw_stages[name] or {}, f"{source} [stages.{name}]", base)
                for name in SOURCE_OPTION_TABLES if name in raw_stages}
    if "render" in stages:
        for m in stages["render"]["models"]:
            if m not in stages:
                raise InputError(f"{source} [stages.render] models", "model stages that the plan runs "
                                 f"(among {', '.join(s for s in stages if s in FIT_KINDS + ('mrf',))})", repr(m))
    workdir = data.get("workdir")
    workdir = _abs(base, workdir) if workdir else str(Path(default_workdir or base / "batch").resolve())
    return Plan(sources, stages, workdir, options, src_opts, path=None if source == "batch plan" else source)


def _source(s, base: Path, where: str) -> Source:
    if not isinstance(s, dict):
        raise InputError(where, "a table", type(s).__name__)
    kinds = [k for k in SOURCE_KINDS if k in s]
    if len(kinds) != 1:
        raise InputError(where, f"exactly one of {', '.join(SOURCE_KINDS)}", ", ".join(kinds) or "none")
    kind = kinds[0]
    allowed = {"name", kind} | ({"out"} if kind != "dataset" else set())
    if kind == "virtual":
        allowed |= {"size", "directions", "view_directions", "light_directions", "seed"}
    if kind == "import":
        allowed |= {"format"}
    bad = sorted(set(s) - allowed)
    if bad:
        raise InputError(where, f"keys among {', '.join(sorted(allowed))}", ", ".join(bad))
    if kind == "virtual":
        from ..core.geometry import sampling
        from ..core.materials import PRESETS
        preset = str(s["virtual"])
        if preset not in PRESETS:
            raise InputError(where, f"a virtual material among {', '.join(PRESETS)}", repr(preset))
        d = str(s.get("directions", "bonn81"))
        vd, ld = str(s.get("view_directions", d)), str(s.get("light_directions", d))
        sampling(vd), sampling(ld)     # raise for a bad name now
        size = int(s.get("size", 64))
        if not 4 <= size <= 8192:
            raise InputError(where, "a size between 4 and 8192 px", repr(size))
        src = Source(str(s.get("name", preset)), kind, preset=preset, size=size, views=vd, lights=ld,
                     seed=int(s.get("seed", 0)), out=_abs(base, s["out"]) if s.get("out") else None)
    else:
        path = _abs(base, s[kind])
        name = str(s.get("name", Path(path).stem))
        fmt = s.get("format")
        if fmt is not None:
            from ..core.formats import IMPORTERS
            if fmt not in IMPORTERS:
                raise InputError(where, f"format among {', '.join(IMPORTERS)}", repr(fmt))
        src = Source(name, kind, path=path, format=fmt, out=_abs(base, s["out"]) if s.get("out") else None)
    if not _NAME_RE.match(src.name):
        raise InputError(where, "a name of letters, digits, '_', '-', '.'", repr(src.name))
    return src


def _plain(v):
    """An option's default as plan (TOML/JSON) data: tuples become lists."""
    return [_plain(x) for x in v] if isinstance(v, (tuple, list)) else v


def _mask_option(mask, base: Path):
    """A mask option: 'dataset' (the dataset's stored mask, if any), 'none', or a mask file (made absolute)."""
    if mask is None or mask in ("dataset", "none"):
        return "none" if mask is None else mask
    return _abs(base, mask)


def check_stage_options(stage: str, opts: dict, where: str, base: Path = Path(".")) -> dict:
    """The complete options of ``stage`` (defaults filled in), checked against the core functions'."""
    if not isinstance(opts, dict):
        raise InputError(where, "a table of options", type(opts).__name__)
    opts = dict(opts)

    def only(keys):
        bad = sorted(set(opts) - set(keys))
        if bad:
            raise InputError(where, f"options among {', '.join(keys)}", ", ".join(bad))

    if stage in FIT_KINDS:
        from ..core.models.reflectance.fitting import settings_for
        mask = opts.pop("mask", "dataset")
        return dict(settings_for(stage, **opts), mask=_mask_option(mask, base))
    if stage == "segment":
        from ..core.segment.options import SegmentOptions
        only(_SEGMENT_KEYS)
        out = {k: _plain(v) for k, v in as_dict(SegmentOptions()).items() if k in _SEGMENT_KEYS}
        out.update(opts)
        out["mask"] = _mask_option(out["mask"], base)
        c = out["clusters"]
        if not (c == "auto" or (isinstance(c, int) and c >= 1)):
            raise InputError(where, "clusters 'auto' or a positive integer", repr(c))
        if not (out["scale"] == "auto" or isinstance(out["scale"], (int, float))):
            raise InputError(where, "scale 'auto' or a number", repr(out["scale"]))
        return out
    if stage == "mrf":
        from ..core.models.mrf.options import MRFOptions
        only(_MRF_KEYS)
        out = {"kind": "car2d", **{k: _plain(v) for k, v in as_dict(MRFOptions()).items()}}
        out.update(opts)
        if out["kind"] not in MRF_KINDS:
            raise InputError(where, f"kind among {', '.join(MRF_KINDS)}", repr(out["kind"]))
        for k in out.get("kinds") or []:
            if k not in MRF_KINDS:
                raise InputError(where, f"kinds among {', '.join(MRF_KINDS)}", repr(k))
        return out
    if stage == "render":
        only(_RENDER_KEYS)
        out = {"models": [], "frames": [[0, 0, 45, 90]], "size": None, "seed": 0, "tiles": 4, "exposure": 1.0}
        out.update(opts)
        frames = out["frames"]
        if not (isinstance(frames, list) and frames and all(isinstance(f, list) and len(f) == 4 for f in frames)):
            raise InputError(where, "frames as a list of [θv, φv, θl, φl] in degrees", repr(frames))
        out["frames"] = [[float(x) for x in f] for f in frames]
        if not out["models"]:
            raise InputError(where, "models: the model stages to render (e.g. ['plm', 'mrf'])", "none")
        return out
    if stage == "simulate":
        only(_SIMULATE_KEYS)
        return opts
    if stage == "import":
        only(_IMPORT_KEYS)
        return opts
    if stage == "rectify":
        from ..core.rectify.options import RectifyParams
        keys = tuple(f.name for f in fields(RectifyParams)) + _RECTIFY_EXTRA
        only(keys)
        for k in ("flat", "dark"):
            if opts.get(k):
                opts[k] = _abs(base, opts[k])
        if opts.get("lens") not in (None, "session", "none"):
            opts["lens"] = _abs(base, opts["lens"])
        RectifyParams(**{k: v for k, v in opts.items() if k in {f.name for f in fields(RectifyParams)}}).check()
        return opts
    raise InputError(where, f"a stage among {', '.join(STAGES)}", repr(stage))
