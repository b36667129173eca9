"""``btfstudio bench store``: stream-write an 81 × 81 dataset and time the three reads.

Figures: write time, the time to read one image, one reflectance field (81 lights of a view) and one
ABRDF (all 6561 images at one pixel), each as the median over several random picks, with the page
cache warm (the whole file read once before) and, where the kernel lets us drop it, cold (first touch
after dropping the page cache); the peak Python heap during
the run (tracemalloc) and the process's peak RSS growth, at two dataset sizes, to show memory does not
grow with the dataset. The Zarr baselines store the same data with the two natural chunkings
(one image per chunk; one view × 32² tile per chunk) and time the same three reads.

The **Zarr v3 sharded** trial (``zarr_sharded``) lays Zarr out like our tiles: one shard file per view
(all its lights), inner chunks of one 16² tile × all lights (our layout's unit), no compression; it
is written a view at a time (a shard is written whole; one image into an existing shard is a
read-modify-write of the shard, timed as ``stream_image_write_ms``), and our store is timed writing a
view at a time too (``ours.view_write_s``, :meth:`BTFDataset.write_reflectance_field`). ``decision``
keeps whichever store is within 1.5x of the better on every access pattern (image, reflectance field,
ABRDF, write of a view at a time) and says why. ``baseline`` is the sharded Zarr store and ``speedup``
the smallest, over the four patterns, of its time over ours (below 1: Zarr is faster on that pattern);
``speedups`` gives all four.
"""
from __future__ import annotations

import resource
import shutil
import statistics
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

STAGE = "store"
HELP = "dataset store: streaming write and the three reads on an 81 x 81 dataset"


def add_arguments(p):
    p.add_argument("--size", type=int, default=128, help="image size (default 128)")
    p.add_argument("--directions", default="bonn81")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--no-zarr", action="store_true", help="skip the Zarr baselines")
    p.add_argument("--no-plain-zarr", action="store_true",
                   help="skip the two plain Zarr chunkings (keep the sharded trial)")
    p.add_argument("--inner-per-light", action="store_true",
                   help="also try sharded Zarr with inner chunks of one tile × one light (slow to write)")
    p.add_argument("--dir", default=None, help="scratch folder (default: a temp folder)")


def _drop_caches() -> bool:
    try:
        import os
        os.sync()
        with open("/proc/sys/vm/drop_caches", "w") as fh:
            fh.write("1\n")
        return True
    except OSError:
        return False


def _median_time(fn, picks):
    ts = []
    for p in picks:
        t0 = time.perf_counter()
        fn(*p)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _image(v, l, size, rng_base):
    rng = np.random.default_rng(rng_base + v * 1000 + l)
    return rng.random((size, size, 3), dtype=np.float32)


def _bench_ours(root: Path, views, lights, size, repeats, seed):
    from ..core import store
    tracemalloc.start()
    rss0 = _rss_mb()
    t0 = time.perf_counter()
    ds = store.create_dataset(root / "bench.btfd", views, lights, size, size, material="bench")
    for v in range(len(views)):
        for l in range(len(lights)):
            ds.write_image(v, l, _image(v, l, size, seed))
    ds.close()
    t_write = time.perf_counter() - t0
    _, heap_peak_write = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    ds = store.open_dataset(root / "bench.btfd")
    rng = np.random.default_rng(seed)
    img_picks = [(int(rng.integers(len(views))), int(rng.integers(len(lights)))) for _ in range(repeats)]
    rf_picks = [(int(rng.integers(len(views))),) for _ in range(repeats)]
    px_picks = [(int(rng.integers(size)), int(rng.integers(size))) for _ in range(repeats)]
    cold = _drop_caches()
    res = {}
    if cold:
        res["cold_image_ms"] = _median_time(ds.read_image, img_picks[:1]) * 1e3
        _drop_caches()
        res["cold_reflectance_field_ms"] = _median_time(ds.read_reflectance_field, rf_picks[:1]) * 1e3
        _drop_caches()
        res["cold_abrdf_ms"] = _median_time(ds.read_abrdf, px_picks[:1]) * 1e3
    # warm: the whole image file in the page cache (the cold figures above are taken first)
    with open(root / "bench.btfd" / "images.raw", "rb") as fh:
        while fh.read(64 << 20):
            pass
    for fn, picks, key in ((ds.read_image, img_picks, "image_ms"),
                           (ds.read_reflectance_field, rf_picks, "reflectance_field_ms"),
                           (ds.read_abrdf, px_picks, "abrdf_ms")):
        fn(*picks[0])  # warm
        res[key] = _median_time(fn, picks) * 1e3
    # correctness of what was timed
    v, l = img_picks[0]
    assert np.array_equal(ds.read_image(v, l), _image(v, l, size, seed))
    y, x = px_picks[0]
    assert np.array_equal(ds.read_abrdf(y, x)[v, l], _image(v, l, size, seed)[y, x])
    _, heap_peak_read = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # a view at a time (the batch's simulation tasks; the granularity a Zarr shard is written with)
    fields = None
    t0 = time.perf_counter()
    vw = store.create_dataset(root / "bench-views.btfd", views, lights, size, size, material="bench")
    for v in range(len(views)):
        fields = np.stack([_image(v, l, size, seed) for l in range(len(lights))])
        vw.write_reflectance_field(v, fields)
    vw.close()
    res["view_write_s"] = time.perf_counter() - t0
    res["view_write_generation_s"] = _generation_s(views, lights, size, seed)
    assert (root / "bench-views.btfd" / "images.raw").read_bytes()[:1 << 20] == \
        (root / "bench.btfd" / "images.raw").read_bytes()[:1 << 20]
    shutil.rmtree(root / "bench-views.btfd", ignore_errors=True)
    res.update({"write_s": t_write, "write_mb_per_s": ds.nbytes / 2**20 / t_write,
                "dataset_mb": ds.nbytes / 2**20, "heap_peak_write_mb": heap_peak_write / 2**20,
                "heap_peak_read_mb": heap_peak_read / 2**20, "rss_growth_mb": _rss_mb() - rss0,
                "cache_dropped": cold})
    return res


def _generation_s(views, lights, size, seed) -> float:
    """Seconds spent making the images (included in every write time alike; reported apart)."""
    t0 = time.perf_counter()
    for v in range(len(views)):
        np.stack([_image(v, l, size, seed) for l in range(len(lights))])
    return time.perf_counter() - t0


def _bench_zarr_sharded(root: Path, views, lights, size, repeats, seed, tile=16, per_light=False):
    """Zarr v3, one shard per view (all lights), inner chunks of one tile × all lights (or × one light)."""
    import zarr
    V, L = len(views), len(lights)
    path = root / "sharded.zarr"
    tile = min(tile, size)                  # an image smaller than a tile is one inner chunk
    while size % tile:                      # the shard (one view) must hold whole inner chunks
        tile -= 1
    inner = (1, 1 if per_light else L, tile, tile, 3)
    arr = zarr.create_array(store=str(path), shape=(V, L, size, size, 3), chunks=inner, shards=(1, L, size, size, 3),
                            dtype="f4", compressors=None, overwrite=True)
    t0 = time.perf_counter()
    for v in range(V):
        arr[v] = np.stack([_image(v, l, size, seed) for l in range(L)])
    t_write = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    img_picks = [(int(rng.integers(V)), int(rng.integers(L))) for _ in range(repeats)]
    rf_picks = [(int(rng.integers(V)),) for _ in range(repeats)]
    px_picks = [(int(rng.integers(size)), int(rng.integers(size))) for _ in range(max(1, repeats // 2))]
    res = {"write_s": t_write, "view_write_s": t_write, "chunks": list(inner), "shards": [1, L, size, size, 3]}
    for fn, picks, key in ((lambda v, l: arr[v, l], img_picks, "image_ms"),
                           (lambda v: arr[v], rf_picks, "reflectance_field_ms"),
                           (lambda y, x: arr[:, :, y, x], px_picks, "abrdf_ms")):
        fn(*picks[0])
        res[key] = _median_time(fn, picks) * 1e3
    v, l = img_picks[0]
    assert np.array_equal(arr[v, l], _image(v, l, size, seed))
    # streaming: one image into an existing shard (what rectification and image-by-image import do)
    res["stream_image_write_ms"] = _median_time(lambda v, l: arr.__setitem__((v, l), _image(v, l, size, seed)),
                                                img_picks[:3]) * 1e3
    res["stream_write_s_estimated"] = res["stream_image_write_ms"] * V * L / 1e3
    shutil.rmtree(path, ignore_errors=True)
    return res


PATTERNS = ("image_ms", "reflectance_field_ms", "abrdf_ms", "view_write_s")


def decide(ours: dict, zarr_: dict, tolerance: float = 1.5) -> dict:
    """Keep the store within ``tolerance`` × the better on every access pattern (ours when both or neither are)."""
    ratios, within = {}, {"ours": True, "zarr_sharded": True}
    for k in PATTERNS:
        best = min(ours[k], zarr_[k])
        ratios[k] = {"ours_over_best": ours[k] / best, "zarr_sharded_over_best": zarr_[k] / best}
        within["ours"] &= ours[k] <= tolerance * best
        within["zarr_sharded"] &= zarr_[k] <= tolerance * best
    if within["ours"]:
        chosen = "ours"
        why = (f"the tiled file is within {tolerance}x of the better store on all four patterns; sharded Zarr is "
               + ("too" if within["zarr_sharded"] else "not: " + ", ".join(
                   f"{k} {ratios[k]['zarr_sharded_over_best']:.1f}x" for k in PATTERNS
                   if ratios[k]["zarr_sharded_over_best"] > tolerance)))
    elif within["zarr_sharded"]:
        chosen = "zarr_sharded"
        why = f"sharded Zarr is within {tolerance}x on all four patterns and the tiled file is not"
    else:
        chosen = "ours"
        why = "neither store is within the tolerance on every pattern; the incumbent stays"
    return {"chosen": chosen, "tolerance": tolerance, "within": within, "ratios": ratios, "why": why}


def _bench_zarr(root: Path, views, lights, size, repeats, seed, chunks, label):
    import zarr
    V, L = len(views), len(lights)
    path = root / f"{label}.zarr"
    arr = zarr.create_array(store=str(path), shape=(V, L, size, size, 3), chunks=chunks, dtype="f4",
                            compressors=None, overwrite=True)
    t0 = time.perf_counter()
    if chunks[1] == 1:
        for v in range(V):
            for l in range(L):
                arr[v, l] = _image(v, l, size, seed)
    else:  # tile chunks span all lights: stream a view at a time (its best case)
        for v in range(V):
            arr[v] = np.stack([_image(v, l, size, seed) for l in range(L)])
    t_write = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    img_picks = [(int(rng.integers(V)), int(rng.integers(L))) for _ in range(repeats)]
    rf_picks = [(int(rng.integers(V)),) for _ in range(repeats)]
    px_picks = [(int(rng.integers(size)), int(rng.integers(size))) for _ in range(max(1, repeats // 2))]
    res = {"write_s": t_write}
    for fn, picks, key in ((lambda v, l: arr[v, l], img_picks, "image_ms"),
                           (lambda v: arr[v], rf_picks, "reflectance_field_ms"),
                           (lambda y, x: arr[:, :, y, x], px_picks, "abrdf_ms")):
        fn(*picks[0])
        res[key] = _median_time(fn, picks) * 1e3
    res["chunks"] = list(chunks)
    shutil.rmtree(path, ignore_errors=True)
    return res


def run(args) -> dict:
    from ..core import geometry
    views = lights = geometry.sampling(args.directions)
    tmp = Path(tempfile.mkdtemp(prefix="btf-bench-store-", dir=args.dir))
    seed = 7
    try:
        ours = _bench_ours(tmp, views, lights, args.size, args.repeats, seed)
        shutil.rmtree(tmp / "bench.btfd", ignore_errors=True)
        small = _bench_ours(tmp, views, lights, max(8, args.size // 4), 3, seed)
        shutil.rmtree(tmp / "bench.btfd", ignore_errors=True)
        out = {"views": len(views), "lights": len(lights), "size": args.size,
               "chunking": "one preallocated file, [view, tile_row, tile_col, light, 16, 16, 3] float32: a "
                           "reflectance field is one contiguous read, an ABRDF one contiguous read per view, an "
                           "image one read per 16x16 tile; no mmap, no decompression",
               "ours": ours,
               "memory_vs_size": {f"{max(8, args.size // 4)}px_heap_peak_mb": small["heap_peak_write_mb"],
                                  f"{args.size}px_heap_peak_mb": ours["heap_peak_write_mb"]}}
        if not args.no_zarr:
            out["zarr_sharded"] = _bench_zarr_sharded(tmp, views, lights, args.size, args.repeats, seed)
            out["decision"] = decide(ours, out["zarr_sharded"])
            if args.inner_per_light:
                out["zarr_sharded_per_light"] = _bench_zarr_sharded(tmp, views, lights, args.size, args.repeats,
                                                                    seed, per_light=True)
            if not args.no_plain_zarr:
                out["zarr_image_chunks"] = _bench_zarr(tmp, views, lights, args.size, args.repeats, seed,
                                                       (1, 1, args.size, args.size, 3), "img")
                out["zarr_tile_chunks"] = _bench_zarr(tmp, views, lights, args.size, args.repeats, seed,
                                                      (1, len(lights), 32, 32, 3), "tile")
        for k in ("image_ms", "reflectance_field_ms", "abrdf_ms", "write_s", "view_write_s"):
            out[k] = ours[k]
        out["baseline"] = None
        out["speedup"] = None
        if "zarr_sharded" in out:
            from ._common import speedup
            z = out["zarr_sharded"]
            out["baseline"] = "Zarr v3 sharded: a shard per view, inner chunks of one 16x16 tile x all lights"
            out["speedups"] = {k: speedup(z[k], ours[k], 3) for k in PATTERNS}
            out["speedup"] = min(out["speedups"].values())
        out["peak_heap_mb"] = max(ours["heap_peak_write_mb"], ours["heap_peak_read_mb"])
        return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
