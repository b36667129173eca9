"""``btfstudio render``: a material on a 3D object, headless (standalone EGL), to a PNG with its scene.

    btfstudio render DATASET_OR_MODEL [--source original|lm|plm|plmc|mrf|plain] [--mesh armrest|sphere|...|FILE]
                     [--camera θ,φ[,distance]] [--light θ,φ,distance] [--directional] [--size WxH] --out a.png [--json]
    btfstudio render --scene scene.json [--source NAME] --out a.png
    btfstudio render --scene compare.scene.json --panes [--size WxH] --out panes.png   (the Compare panel's panes)

DATASET_OR_MODEL is a dataset (the source defaults to ``original``; a model kind takes the dataset's latest
model of that kind) or a model folder (its own kind). The PNG carries the scene in its text chunks
(``btfstudio-scene``), so ``btfstudio render --scene a.png`` renders it again. ``--save-scene`` writes
the scene JSON. Defaults come from :class:`btfstudio.render.scene.ViewOptions`.
"""
from __future__ import annotations

from pathlib import Path

from ..core.errors import InputError


def register(sub):
    from ..cli import add_json_flag
    from ..render.scene import SOURCES, ViewOptions
    d = ViewOptions()
    p = sub.add_parser("render", help="render a dataset or model on a 3D object (headless OpenGL) to a PNG")
    p.add_argument("target", nargs="?", help="dataset folder or model folder (not needed with --scene)")
    p.add_argument("--scene", help="a scene file (JSON, or a snapshot PNG carrying its scene)")
    p.add_argument("--source", default=None,
                   help=f"source: {'|'.join(SOURCES)} (default: original for a dataset, the model's kind for a "
                        f"model); with --scene the name of one of its materials")
    p.add_argument("--model", default=None, help="with a DATASET: use this model folder for --source (checked "
                                                 "against the dataset's size)")
    p.add_argument("--mesh", default=d.mesh, help="armrest|sphere|cylinder|torus|plane or a mesh file (OBJ, PLY, glTF)")
    p.add_argument("--mesh-unit", type=float, default=d.mesh_unit_mm, help="mm per unit of a mesh file (default 1)")
    p.add_argument("--camera", default=None, help="camera θ,φ[,distance mm] about the object (default "
                                                  f"{d.camera[0]:g},{d.camera[1]:g}; distance 0 fits the mesh)")
    p.add_argument("--light", default=None, help=f"light θ,φ,distance mm (default {','.join(f'{x:g}' for x in d.light)})")
    p.add_argument("--directional", action="store_true", help="a directional light (distance ignored)")
    p.add_argument("--intensity", type=float, default=d.intensity, help="light factor at the object (default 1)")
    p.add_argument("--size", default=f"{d.size[0]}x{d.size[1]}", help="picture WIDTHxHEIGHT (default 800x600)")
    p.add_argument("--exposure", type=float, default=None, help="exposure in stops (default 0)")
    p.add_argument("--fov", type=float, default=d.fov_deg, help="vertical field of view in degrees (default 30)")
    p.add_argument("--relight", default=d.relight, choices=["parallax", "bump", "displacement", "none"],
                   help="MRF range-map relighting (default parallax)")
    p.add_argument("--tiles", type=int, default=d.tiles, help="tiles cut for the enlargement (0: none; default 4)")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--out", required=True, help="output PNG (8-bit sRGB, scene in its metadata) or .npy (linear)")
    p.add_argument("--save-scene", default=None, help="also write the scene as JSON")
    p.add_argument("--panes", action="store_true",
                   help="with --scene: draw the file's Compare panes side by side (its 'compare' section, as "
                        "the Compare panel saves it: 1, 2 or 4 panes, split and difference panes; without one, "
                        "each object's material in a pane of its own) into one picture of --size")
    add_json_flag(p)
    p.set_defaults(func=run)


def _angles(text, what, n_min=2):
    try:
        vals = [float(x) for x in str(text).split(",")]
    except ValueError:
        vals = []
    if not n_min <= len(vals) <= 3:
        raise InputError(what, "θ,φ[,distance] (degrees, degrees, mm)", repr(text))
    return vals


def scene_from_args(args):
    """(scene, source name) from the command line."""
    from ..render.scene import Material, Scene, ViewOptions, build_scene, material_options, parse_size
    from ..render.sources import _kind_of
    size = parse_size(args.size)
    if args.scene:
        path = Path(args.scene)
        if path.suffix.lower() == ".png":
            from ..render.snapshot import read_png_scene
            scene = read_png_scene(path)
        else:
            scene = Scene.load(path)
        if args.camera:
            c = _angles(args.camera, "--camera")
            scene.camera.theta, scene.camera.phi = c[0], c[1]
            if len(c) == 3:
                scene.camera.distance = c[2]
        if args.light:
            t, ph, dist = _angles(args.light, "--light", 3)
            scene.light.theta, scene.light.phi, scene.light.distance = t, ph, dist
        if args.directional:
            scene.light.directional = True
        if args.exposure is not None:
            scene.exposure = args.exposure
        source = args.source
        if source is not None and source not in scene.materials:
            kinds = [k for k, m in scene.materials.items() if m.source == source]
            if not kinds:
                raise InputError(args.scene, f"a material named or of kind {source!r} (materials: "
                                 f"{', '.join(sorted(scene.materials))})", "none")
            source = kinds[0]
        return scene, source, size
    if not args.target:
        raise InputError("btfstudio render", "a DATASET or MODEL folder, or --scene", "neither")
    target = Path(args.target)
    if not target.exists():
        raise InputError(target, "a dataset or model folder", "no such folder")
    is_ds = (target / "btf.json").exists()
    source = args.source
    if source is None:
        if is_ds:
            source = "original"
        else:
            k = _kind_of(target)
            if k is None and target.is_dir():
                vs = sorted(q for q in target.iterdir() if q.is_dir() and q.name.isdigit())
                k = _kind_of(vs[-1]) if vs else None
            if k is None:
                raise InputError(target, "a dataset or a model folder (meta.json)", "neither")
            source = "mrf" if k in ("mrf", "car2d", "car3d", "gmrf") else k
    cam = _angles(args.camera, "--camera") if args.camera else list(ViewOptions().camera)
    opts = ViewOptions(mesh=args.mesh, mesh_unit_mm=args.mesh_unit,
                       camera=(cam[0], cam[1], cam[2] if len(cam) == 3 else 0.0),
                       light=tuple(_angles(args.light, "--light", 3)) if args.light else ViewOptions().light,
                       directional=args.directional, intensity=args.intensity, size=size,
                       exposure=args.exposure or 0.0, fov_deg=args.fov, relight=args.relight, tiles=args.tiles,
                       seed=args.seed)
    path = Path(args.model) if args.model else target
    dataset = target if (is_ds and source not in ("original", "plain")) else None
    mat = Material(source, str(path.resolve()), material_options(source, opts, dataset.resolve() if dataset else None))
    return build_scene({source: mat}, opts, source), source, size


def run_panes(args):
    """``--scene S --panes``: the scene's Compare panes in one picture (render.compare)."""
    from ..render.compare import compare_dict, load_compare, render_panes
    from ..render.renderer import Renderer
    from ..render.snapshot import write_png_with_scene
    if not args.scene:
        raise InputError("--panes", "a --scene file (its Compare panes)", "no --scene")
    _, layout = load_compare(args.scene)
    scene, _, size = scene_from_args(args)
    r = Renderer()
    try:
        img8, panes = render_panes(r, scene, layout, size)
    finally:
        r.release()
    out = Path(args.out)
    if out.suffix.lower() == ".npy":
        raise InputError(out, "a PNG for --panes (the panes are display-encoded)", "a .npy name")
    info = {"panes": [{"keys": q["keys"], "mode": q["mode"], "size": q["size"], "ms": round(q["ms"] or 0.0, 2)}
                      for q in panes], "size": list(size), "split": layout.split, "gain": layout.gain}
    write_png_with_scene(out, img8, compare_dict(scene, layout), info)
    if args.save_scene:
        from ..core import atomic
        atomic.write_json(Path(args.save_scene), compare_dict(scene, layout))
    if not args.json:
        print(f"wrote {out} ({size[0]}x{size[1]}, {len(panes)} panes)")
    return {"out": str(out), **info}


def run(args):
    import numpy as np
    if getattr(args, "panes", False):
        return run_panes(args)
    from ..core import atomic
    from ..render.renderer import Renderer
    from ..render.snapshot import write_png_with_scene
    scene, source, size = scene_from_args(args)
    r = Renderer()
    try:
        frame = r.draw(scene, source, size)
        lin, mask = frame.read()
        img8 = r.present(frame, exposure=scene.exposure, background=scene.background)
        srcs = {o.material if source is None else source for o in scene.objects}
        fetches = {s: r.source(scene, s).fetches for s in srcs}
        kinds = {s: r.source(scene, s).kind for s in srcs}
    finally:
        r.release()
    out = Path(args.out)
    info = {"source": source, "kinds": kinds, "size": list(size), "ms": round(frame.ms, 2), "fetches": fetches}
    if out.suffix.lower() == ".npy":
        atomic.write_npy(out, lin.astype(np.float32))
    else:
        write_png_with_scene(out, img8, scene.to_dict(), info)
    if args.save_scene:
        scene.save(args.save_scene)
    res = {"out": str(out), **info, "coverage": float(mask.mean()),
           "mean": float(lin[mask].mean()) if mask.any() else 0.0,
           "camera": [scene.camera.theta, scene.camera.phi, scene.camera.distance],
           "light": [scene.light.theta, scene.light.phi, scene.light.distance], "directional": scene.light.directional}
    if args.save_scene:
        res["scene"] = str(args.save_scene)
    if not args.json:
        print(f"wrote {out} ({size[0]}x{size[1]}, {source}, {frame.ms:.0f} ms)")
    return res
