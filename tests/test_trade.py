"""The trade sweep: fronts, knee and presets, resume and accumulation, extremes flagging, presets mapping,
the reflectance baselines."""
import json
import math
import warnings

import numpy as np
import pytest

from btfstudio.core.errors import InputError, NumericalWarning
from btfstudio.core.trade import fronts as FR
from btfstudio.core.trade.front import knee, pareto_front, quality_points
from btfstudio.core.trade.sweep import PointOutput, Stage, measure_point, read_journal, sweep


# ----------------------------------------------------------------------------- fronts
def P(label, t, e, **kw):
    return dict(label=label, wall_s=t, err=e, **kw)


def test_pareto_front_keeps_only_non_dominated_points():
    pts = [P("a", 1, 10), P("b", 2, 5), P("c", 3, 6), P("d", 4, 1), P("e", 2, 5), P("f", 0.5, 20),
           P("nan", 0.1, float("nan")), P("failed", 0.1, 0.1, status="failed"), P("g", 5, 1)]
    f = pareto_front(pts, "wall_s", "err")
    assert [p["label"] for p in f] == ["f", "a", "b", "d"]      # c dominated by b, e duplicates b, g by d
    for p in pts:
        if p in f or p.get("status") == "failed" or not math.isfinite(p["err"]):
            continue
        assert any(q["wall_s"] <= p["wall_s"] and q["err"] <= p["err"] for q in f)


def test_knee_is_the_bend_and_quality_points():
    # a convex front with a clear bend at (2, 1.2): far faster than the best, almost as accurate
    pts = [P("fastest", 1, 10), P("bend", 2, 1.2), P("slow", 20, 1.0), P("slowest", 100, 0.95)]
    f = pareto_front(pts, "wall_s", "err")
    assert knee(f, "wall_s", "err")["label"] == "bend"
    q = quality_points(pts, "wall_s", "err", fast_factor=3.0)
    assert q["best"]["label"] == "slowest"
    assert q["fast"]["label"] == "bend"          # 'fastest' is more than 3 x the best error: not usable
    assert q["balanced"]["label"] == "bend"
    q2 = quality_points(pts, "wall_s", "err", fast_factor=20.0)
    assert q2["fast"]["label"] == "fastest" and q2["balanced"]["label"] == "bend"
    # a straight front has no bend: the knee is the most accurate end
    line = [P(str(i), 10 ** i, 10 ** -i) for i in range(4)]
    assert knee(pareto_front(line, "wall_s", "err"), "wall_s", "err")["label"] == "3"


def _stage_point(inp, s):
    return PointOutput({"bytes": 100 * s["k"], "err": 1.0 / s["k"], "wall_s": 0.01 * s["k"]})


def test_aggregate_needs_every_preset_and_plmc_on_front():
    st = Stage("t", "t", ("err",), {}, ("p", "q"), ("p",), lambda q: [], None, None, lambda q, s: {}, None,
               lambda s: str(s))
    pts = [dict(input="data", preset=pr, settings={"k": k}, label=f"k{k}", err=k * (2 if pr == "q" else 1),
                wall_s=1.0, bytes=10, status="finite") for pr in ("p", "q") for k in (1, 2)]
    pts.append(dict(input="data", preset="p", settings={"k": 3}, label="k3", err=0.1, wall_s=1, bytes=1,
                    status="finite"))
    agg = FR.aggregate(pts, st, ["p", "q"])
    assert [a["label"] for a in agg] == ["k1", "k2"] and agg[0]["err"] == 1.5
    table = {"x": [dict(codec="plmc", label="c", compression=100, bytes=1000, mae=0.02),
                   dict(codec="vq", label="v", compression=120, bytes=900, mae=0.01),
                   dict(codec="pca", label="p", compression=10, bytes=10000, mae=0.001)],
             "y": [dict(codec="plmc", label="c", compression=100, bytes=1000, mae=0.02),
                   dict(codec="vq", label="v", compression=80, bytes=1200, mae=0.01)],
             "z": [dict(codec="plmc", label="c", compression=20, bytes=5000, mae=0.02)]}
    flags, detail = FR.plmc_on_front(table)
    assert flags == {"x": False, "y": True, "z": False}
    assert detail["x"]["beaten_by"]["label"] == "v" and detail["x"]["beaten_by"]["mae_ratio"] == 2.0
    assert detail["z"]["plmc"] is None


# ----------------------------------------------------------------------------- sweep: resume, accumulate
class Counter:
    def __init__(self):
        self.calls = []

    def point(self, inp, s):
        self.calls.append(s["k"])
        return _stage_point(inp, s)


def _toy_stage(counter, grid):
    return Stage(name="toy", title="toy", errors=("err",), error_labels={}, presets=("a",), quick_presets=("a",),
                 grid=lambda quick: grid, prepare=lambda ds, q, seed: None, point=counter.point,
                 extremes=lambda q, seed: {"constant": 0.0}, extreme_point=lambda x, s: PointOutput({"err": 1.0}),
                 label=lambda s: f"k={s['k']}")


@pytest.fixture
def tiny_ds(tmp_path):
    from btfstudio.core.store import create_dataset
    ds = create_dataset(tmp_path / "d.btfd", [[0, 0]], [[0, 0], [30, 0], [30, 90]], 4, 4, material="toy")
    yield ds
    ds.close()


def test_sweep_resumes_after_its_budget_and_accumulates(tiny_ds):
    c = Counter()
    grid = [{"k": k} for k in (1, 2, 3, 4)]
    st = _toy_stage(c, grid)
    r = sweep(tiny_ds, st, "a", budget_s=0.0, extremes=False)     # stops after the first point
    assert not r["complete"] and r["measured"] == 1 and r["derived"] is None
    journal = tiny_ds.path / "derived" / ".partial-trade-toy" / "points.jsonl"
    assert len(read_journal(journal)) == 1
    with open(journal, "a") as fh:                                   # a torn last line is ignored
        fh.write('{"key": "garbage", "trunc')
    r = sweep(tiny_ds, st, "a", extremes=False)
    assert r["complete"] and r["measured"] == 3 and c.calls == [1, 2, 3, 4]
    assert not journal.exists() and tiny_ds.has_derived("trade-toy")
    stored = tiny_ds.load_derived("trade-toy").attrs["points"]
    assert sorted(p["settings"]["k"] for p in stored) == [1, 2, 3, 4]
    # the same grid again: nothing measured; a grown grid: only the new point
    r = sweep(tiny_ds, st, "a", extremes=False)
    assert r["measured"] == 0 and r["reused"] == 4 and len(c.calls) == 4
    st.grid = lambda quick: grid + [{"k": 5}]
    r = sweep(tiny_ds, st, "a", extremes=False)
    assert r["measured"] == 1 and c.calls[-1] == 5 and len(r["points"]) == 5
    assert tiny_ds.derived_versions("trade-toy") == [1, 2, 3]
    r = sweep(tiny_ds, st, "a", extremes=False, fresh=True)
    assert r["measured"] == 5


# ----------------------------------------------------------------------------- extremes: finite / flagged / failed
def test_status_of_points():
    st = _toy_stage(Counter(), [])

    def run(fn):
        return measure_point(st, fn, {"k": 1})
    assert run(lambda s: PointOutput({"err": 1.0}, [np.ones(3)]))["status"] == "finite"
    silent = run(lambda s: PointOutput({"err": 1.0}, [np.array([1.0, np.nan])]))
    assert silent["status"] == "failed" and silent["nonfinite"] == 1
    assert run(lambda s: PointOutput({"err": float("inf")}))["status"] == "failed"
    assert run(lambda s: PointOutput({"err": float("nan")}, [], ["undefined: no signal"]))["status"] == "flagged"

    def ours(s):
        raise InputError("frame", "a holder", "none")

    def theirs(s):
        raise ZeroDivisionError("boom")

    def warns(s):
        warnings.warn("ill-conditioned", NumericalWarning)
        return PointOutput({"err": 1.0})
    assert run(ours)["status"] == "flagged"
    assert run(theirs)["status"] == "failed"
    w = run(warns)
    assert w["status"] == "flagged" and "ill-conditioned" in w["flags"][0]


@pytest.mark.parametrize("stage_name", ["photometric", "reflectance"])
def test_extremes_are_finite_or_flagged(stage_name):
    from btfstudio.core.trade.sweep import get_stage
    st = get_stage(stage_name)
    s = st.grid(True)[0]
    for name, x in st.extremes(True, 0).items():
        rec = measure_point(st, lambda settings, _x=x: st.extreme_point(_x, settings), s)
        assert rec["status"] in ("finite", "flagged"), (name, rec)
        assert not (rec["nonfinite"] and not rec["flags"]), (name, rec)


# ----------------------------------------------------------------------------- presets mapping
def test_presets_file_and_quality_flag(tmp_path, monkeypatch):
    from btfstudio.cli import build_parser
    from btfstudio.commands._quality import apply_quality, explicit_dests
    from btfstudio.core.trade.presets import load_presets, preset_options, write_presets
    targets = {"fit plm": {"stage": "reflectance", "error": "mae", "qualities": {
        "fast": {"options": {"refine": 0, "mapping": "histogram"}, "label": "r0", "wall_s": 1.0, "mae": 0.02},
        "balanced": {"options": {"refine": 1, "refine_domain": "encoded-l1"}, "label": "r1", "wall_s": 2.0,
                     "mae": 0.012},
        "best": {"options": {"refine": 3, "refine_domain": "both"}, "label": "r3", "wall_s": 6.0, "mae": 0.01}}},
        "rectify": {"stage": "rectify", "error": "registration_px", "qualities": {
            "fast": {"options": {"method": "markers", "refine": "none", "detect_max_side": 1200,
                                 "refine_iterations": 1}, "label": "x", "wall_s": 1.0, "registration_px": 0.3}}}}
    f = write_presets(targets, commit="abc123", command="btfstudio bench trade", load_average=1.5,
                      path=tmp_path / "presets.json")
    data = load_presets(f)
    assert data["targets"]["fit plm"]["commit"] == "abc123"
    assert preset_options("fit plm", "balanced", f) == {"refine": 1, "refine_domain": "encoded-l1"}
    with pytest.raises(InputError):
        preset_options("fit plm", "medium", f)
    with pytest.raises(InputError):
        preset_options("segment", "fast", f)
    # the preset under the explicit flags
    argv = ["fit", "plm", "DS", "--quality", "balanced", "--quality-file", str(f), "--refine", "2"]
    assert {"refine", "quality", "quality_file", "dataset"} <= explicit_dests(argv)
    assert "refine_domain" not in explicit_dests(argv)
    args = build_parser().parse_args(argv)
    args._argv = argv
    q = apply_quality(args, "fit plm")
    assert args.refine == 2 and args.refine_domain == "encoded-l1"
    assert q["applied"] == {"refine_domain": "encoded-l1"} and q["overridden"] == {"refine": 2}
    assert q["commit"] == "abc123"
    # rectify: options without a flag come back for the command to set on RectifyParams
    argv = ["rectify", "SESSION", "--out", "X", "--quality", "fast", "--quality-file", str(f)]
    args = build_parser().parse_args(argv)
    args._argv = argv
    q = apply_quality(args, "rectify")
    assert args.refine == "none" and args.detect_max_side == 1200
    assert q["not_flags"] == {"refine_iterations": 1}


def test_fit_quality_runs_the_preset(tmp_path):
    """``btfstudio fit lm --quality fast`` fits with the preset's options (and says so)."""
    from btfstudio.cli import main
    from btfstudio.core.geometry import sampling
    from btfstudio.core.materials import simulate_dataset
    from btfstudio.core.trade.presets import write_presets
    ds = simulate_dataset("leather", 8, sampling("rings:0/1"), sampling("sparse"), tmp_path / "m.btfd")
    ds.close()
    f = write_presets({"fit lm": {"stage": "reflectance", "error": "mae", "qualities": {
        "fast": {"options": {"start_mode": "peak", "max_iter": 3}, "label": "lm", "wall_s": 1, "mae": 0.1}}}},
        commit="c0ffee", command="x", load_average=None, path=tmp_path / "p.json")
    import io
    import contextlib
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["fit", "lm", str(tmp_path / "m.btfd"), "--quality", "fast", "--quality-file", str(f),
                     "--json", "--quiet"]) == 0
    res = json.loads(buf.getvalue().strip().splitlines()[-1])
    assert res["quality"]["applied"] == {"start_mode": "peak", "max_iter": 3}
    from btfstudio.core.store import open_dataset
    with open_dataset(tmp_path / "m.btfd") as d:
        st = d.load_derived("model-lm").attrs["settings"]
    assert st["start_mode"] == "peak" and st["max_iter"] == 3


# ----------------------------------------------------------------------------- baselines and colour
def test_reflectance_baselines_and_lab_inverse():
    from btfstudio.core.colour import lab_to_linear_rgb, linear_rgb_to_lab
    from btfstudio.core.models.reflectance import baselines as B
    from btfstudio.core.models.reflectance.evaluate import mae_images
    rng = np.random.default_rng(1)
    x = rng.random((50, 3))
    assert np.abs(lab_to_linear_rgb(linear_rgb_to_lab(x)) - x).max() < 1e-9
    fields = [rng.uniform(0.05, 0.9, (6, 5, 4, 3)).astype(np.float32) for _ in range(2)]

    def mae(out):
        return float(np.mean([mae_images(f, o).mean() for f, o in zip(fields, out)]))
    full, nb = B.lab_pca_btf(fields, (12, 12, 12))             # every component: float16 rounding only
    assert mae(full) < 1.5 / 255 and nb == B.lab_pca_bytes((12, 12, 12), 20, 12)
    small, nb1 = B.lab_pca_btf(fields, (1, 1, 1))
    assert mae(small) > mae(full) and nb1 < nb
    vq, vb = B.vq_views(fields, 20)                             # one codeword per pixel: exact codes
    assert mae(vq) == 0 and vb == 2 * B.vq_bytes(20, 20, 6)
    tiled, tb = B.tiled_original(fields, 4)
    assert tb == 2 * B.tile_bytes(4, 6) and mae(tiled) > 0
    sq = [f[:, :4, :4] for f in fields]
    same, _ = B.tiled_original(sq, 4)                           # a tile the size of the image is the image
    assert float(np.mean([mae_images(f, o).mean() for f, o in zip(sq, same)])) == 0
