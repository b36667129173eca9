"""Demo stage: a blind comparison session (issue 16) on the demo material's sources, answered by
simulated observers.

The sources are the measured original and the models the earlier stages fitted and stored (PLM and
PLM-C of stage 50, the 2D CAR model of stage 60), each worn by the car armrest of the scene viewport
(issue 15) under one camera and one point light, rendered once, headless, by the viewport's 'scene'
stimulus renderer (:mod:`btfstudio.render.stimuli`: per-fragment directions, the 3 × 3 nearest measured
directions, the models evaluated per fragment) and stored by content hash with the scene settings. Two
sessions: 2AFC with the original as reference (JOD scale, Thurstone Case V with bootstrap intervals
over observers, Bradley–Terry beside) and 2AFC without reference ("which is real?", the 75 % test).

The observers are simulated, so their "truth" is an assumption stated here, not a finding: the scale
follows the thesis's own verdicts (PLM "more or less visually indiscernible" from the original, 8.2.5;
PLM-C close to it; the stochastic MRF synthesis a visibly different sample of the same texture).
What the stage shows is the machinery: the recovered scale against that assumed truth, the screening
of a random observer, and our numbers (texture similarity, MAE) beside the scale.
"""
from __future__ import annotations

TITLE = "Blind comparison session: simulated observers, JOD scale, the 75 % test, our numbers beside"
REQUIRES = ("dataset",)

#: the simulated observers' assumed true JOD per source (see the module doc)
ASSUMED_JOD = {"original": 0.0, "plm": -0.3, "plmc": -0.6, "car2d": -1.4}


def _sources(ctx):
    """The original, PLM and PLM-C (the dataset's latest, holding every view: the viewport interpolates
    over the views, so stage 75's helper fits them for all views when the earlier stage fitted a few)
    and the MRF model of stage 60. Returns (sources, notes)."""
    from pathlib import Path

    from ..render.sources import _model_dir
    from .stage_75_viewport import _ensure_models
    out = [{"id": "original", "kind": "original"}]
    refl = ctx.state.get("reflectance_models") or {}
    notes = _ensure_models(ctx, ctx.state["dataset"]) if (refl or ctx.state.get("mrf_model")) else []
    for k in ("plm", "plmc"):
        if refl.get(k):
            out.append({"id": k, "kind": "model", "model": str(_model_dir(Path(ctx.state["dataset"]), k))})
    if ctx.state.get("mrf_model"):
        out.append({"id": "car2d", "kind": "model", "model": str(ctx.state["mrf_model"]), "seed": ctx.seed + 1})
    return out, notes


def run(ctx, section):
    import numpy as np

    from ..core.sessions.analysis import AnalysisOptions
    from ..core.sessions.report import analyse_session
    from ..core.sessions.runner import new_session, simulate_session
    from ..core.sessions.simulate import observers_from_dict
    from ..core.sessions.store import open_session
    from ..render.stimuli import register

    register()   # the viewport's 'scene' stimulus renderer (core never imports render)
    sources, notes = _sources(ctx)
    if len(sources) < 2:
        section.text("No fitted model from the earlier stages: nothing to compare.")
        return
    # the armrest seen obliquely, a point light from the side: curvature and relief show
    view, light = [55.0, 250.0], [40.0, 130.0]
    size = [192, 128] if ctx.quick else [384, 256]
    n_obs, trials = (8, 12) if ctx.quick else (16, 30)
    base = {"materials": [{"id": ctx.state.get("preset", "material"), "dataset": str(ctx.state["dataset"]),
                           "sources": sources}],
            "scenes": [{"id": "armrest", "mesh": "armrest", "view": view, "light": light, "light_distance": 600.0,
                        "size": size}], "catch": 3, "practice": 1, "seed": ctx.seed}
    truth = {s["id"]: ASSUMED_JOD[s["id"]] for s in sources}
    pop = observers_from_dict({"seed": ctx.seed, "true_jod": truth, "thurstone": n_obs, "random": 1})
    opts = AnalysisOptions(bootstrap=200 if ctx.quick else 500, seed=ctx.seed)
    results = {}
    for proto in ("2afc-reference", "2afc-noreference"):
        path = ctx.work / f"session-{proto}.sqlite"
        d = dict(base, name=f"demo {proto}", protocol=proto, trials=trials)
        info = new_session(d, path, overwrite=True)
        simulate_session(str(path), pop)
        results[proto] = (path, info, analyse_session(path, ctx.work / f"session-{proto}.report", opts))
    path, info, a = results["2afc-reference"]
    g = a["groups"][0]
    conds = {c["source"]: c for c in g["conditions"]}
    section.text(f"Sources: {', '.join(s['id'] for s in sources)}, each worn by the car armrest ({size[0]}×{size[1]} "
                 f"pixels) and rendered once, headless, by the '{info['renderer']}' stimulus renderer (the scene "
                 f"viewport) from camera θ {view[0]:.0f}° φ {view[1]:.0f}° under a point light from θ "
                 f"{light[0]:.0f}° φ {light[1]:.0f}° at 600 mm ({info['stimuli']} stimuli stored by content "
                 f"hash with their scene settings, {info['render_ms']:.0f} ms"
                 + (f"; {'; '.join(notes)}" if notes else "") + "). "
                 f"{n_obs} simulated Thurstone observers (per-observer noise) and one random-answering observer "
                 f"each answered {trials} trials, {base['catch']} catch trials (the original against a scrambled "
                 f"copy) and {base['practice']} practice trial. The observers' truth is an assumption, not a "
                 f"finding: JOD {truth} (after the thesis's verdicts); the session shows the machinery.")
    with open_session(path) as st:
        stim = {c["source"]: st.stimulus_pixels(c["stimulus"]) for c in st.conditions()
                if c["stimulus"] and c["role"] != "catch"}
    strip = [stim[s["id"]] for s in sources if s["id"] in stim]
    k = max(1, 128 // strip[0].shape[0])
    gap = np.full((strip[0].shape[0] * k, 4, 3), 255, np.uint8)
    parts = []
    for img in strip:
        parts += [np.repeat(np.repeat(img, k, 0), k, 1), gap]
    section.image("stimuli", np.concatenate(parts[:-1], axis=1),
                  caption="the stimuli, as every observer sees them: " + " | ".join(s["id"] for s in sources))
    rep_dir = ctx.work / "session-2afc-reference.report"
    jod_svg = next(rep_dir.glob("jod-*.svg"))
    section.image("jod", jod_svg, caption="JOD scale (Thurstone Case V, ML; 95 % bootstrap over observers) with "
                                          "Bradley–Terry (choix) beside; 0 = the original")
    rows = []
    for s in sources:
        c = conds[s["id"]]
        rows.append([s["id"], truth[s["id"]], f"{c['jod']:.2f} [{c['lower']:.2f}, {c['upper']:.2f}]",
                     f"{c['bt_jod']:.2f}", f"{c['wins']}/{c['comparisons']}", f"{c['texsim']:.3f}", f"{c['mae']:.4f}"])
    section.table(rows, ["source", "assumed JOD", "recovered JOD [95 % CI]", "Bradley–Terry", "won/compared",
                         "texture similarity", "MAE (8-bit)"])
    _, _, an = results["2afc-noreference"]
    nr = [c for c in an["groups"][0]["conditions"] if "verdict" in c]
    section.table([[c["source"], f"{c['original_picked']}/{c['trials']}",
                    f"{c['correct_rate']:.2f} [{c['correct_lower']:.2f}, {c['correct_upper']:.2f}]", c["verdict"]]
                   for c in nr], ["model", "original picked as real", "rate [Clopper–Pearson 95 %]",
                                  "75 % test"])
    det = next((ctx.work / "session-2afc-noreference.report").glob("detect-*.svg"))
    section.image("detect", det, caption="2AFC without reference: how often the original was picked as the real "
                                         "one (chance 50 %; below the 75 % line = indistinguishable)")
    m = a["metrics"]
    flagged = a["flagged"]
    section.text(f"Screening flagged: {', '.join(flagged) or 'nobody'} (the random observer is "
                 f"{'flagged' if any('random' in f for f in flagged) else 'NOT flagged'}). Across the "
                 f"{m['conditions']} models, Spearman ρ of JOD with texture similarity "
                 f"{m['spearman_score_texsim'] if m['spearman_score_texsim'] is None else round(m['spearman_score_texsim'], 3)}"
                 f", with MAE {m['spearman_score_mae'] if m['spearman_score_mae'] is None else round(m['spearman_score_mae'], 3)}"
                 f". Full report: {rep_dir / 'index.html'}; reproduce with btfstudio session new / run --simulate / "
                 f"analyse --report.")
    from ..core.sessions.analysis import spearman
    rec = [conds[s["id"]]["jod"] for s in sources]
    section.figure("sources", len(sources))
    section.figure("renderer", info["renderer"])
    section.figure("stimulus_size", [int(strip[0].shape[1]), int(strip[0].shape[0])])
    section.figure("observers", n_obs + 1)
    section.figure("spearman_vs_assumed", round(float(spearman(rec, [truth[s["id"]] for s in sources]) or 0), 4)
                   if len(sources) >= 3 else None)
    section.figure("random_observer_flagged", bool(any("random" in f for f in flagged)))
    section.figure("flagged", len(flagged))
    section.figure("spearman_jod_texsim", m["spearman_score_texsim"])
    section.figure("spearman_jod_mae", m["spearman_score_mae"])
    section.figure("verdicts", {c["source"]: c["verdict"] for c in nr})
    for s in sources:
        section.figure(f"jod_{s['id']}", round(conds[s["id"]]["jod"], 3))
    ctx.state["session"] = str(path)
