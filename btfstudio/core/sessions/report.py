"""The session report (an HTML page with SVG plots and the stimuli) and the CSV exports.

:func:`write_report` writes ``index.html``, the plots (``jod.svg`` or ``detect.svg`` / ``mos.svg``,
``metrics-texsim.svg``, ``metrics-mae.svg``, ``observers.svg``), the stimuli (``img/*.png``),
``analysis.json``, ``conditions.csv`` and ``responses.csv`` into a folder. The HTML keeps to tables,
headings and images so that Qt's rich-text view (the Sessions panel) shows it as a browser does.
:func:`export_csv` writes every response joined with its trial.
"""
from __future__ import annotations

import csv
import html
import io
import json
from pathlib import Path

from .. import atomic
from . import svgplot

__all__ = ["write_report", "export_csv", "responses_csv", "conditions_csv", "RESPONSE_COLUMNS"]

RESPONSE_COLUMNS = ("observer", "observer_kind", "trial", "block", "kind", "group", "left", "right", "reference",
                    "correct", "answer", "chosen", "rt_ms", "presented_ms", "timed_out", "pauses", "frame_ms",
                    "shown_at", "answered_at", "stored_at")


def responses_csv(store) -> str:
    kinds = {o["id"]: o["kind"] for o in store.observers()}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RESPONSE_COLUMNS)
    for r in store.responses():
        r = dict(r, observer_kind=kinds.get(r["observer"]))
        w.writerow(["" if r.get(k) is None else r.get(k) for k in RESPONSE_COLUMNS])
    return buf.getvalue()


def export_csv(store, out) -> dict:
    """Write every response (joined with its trial) to ``out`` (atomic); returns {'csv', 'rows'}."""
    text = responses_csv(store)
    atomic.write_text(out, text)
    return {"csv": str(out), "rows": text.count("\n") - 1}


def conditions_csv(analysis: dict) -> str:
    keys = ["group", "id", "source", "role", "jod", "lower", "upper", "bt_jod", "mos", "wins", "comparisons", "win_rate",
            "win_lower", "win_upper", "trials", "original_picked", "correct_rate", "correct_lower", "correct_upper",
            "p_below_threshold", "p_above_threshold", "verdict", "texsim", "mae"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(keys)
    for g in analysis["groups"]:
        for c in g["conditions"]:
            row = dict(c, group=g["id"])
            w.writerow(["" if row.get(k) is None else row.get(k) for k in keys])
    return buf.getvalue()


def _f(v, nd=3):
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _table(header, rows) -> str:
    t = ["<table border='1' cellspacing='0' cellpadding='3'>",
         "<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>"]
    for r in rows:
        t.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>")
    t.append("</table>")
    return "".join(t)


def _short(cid: str) -> str:
    return cid.split("/")[1] if cid.count("/") == 2 else cid


def write_report(store, analysis: dict, out) -> Path:
    """Write the report folder ``out`` for ``analysis`` (of :func:`.analysis.analyse` on ``store``)."""
    out = Path(out)
    (out / "img").mkdir(parents=True, exist_ok=True)
    proto = analysis["protocol"]
    conds = {c["id"]: c for c in store.conditions()}
    parts = ["<!doctype html><html><head><meta charset='utf-8'>",
             f"<title>Session {html.escape(analysis['session'])}</title>",
             "<style>body{font-family:sans-serif;max-width:1200px;margin:1.5em auto;color:#222}"
             "table{border-collapse:collapse;margin:.4em 0}td,th{border:1px solid #bbb;padding:2px 6px;font-size:90%}"
             "img{border:1px solid #ccc;margin:2px}.flag{color:#b00}</style></head><body>",
             f"<h1>Session “{html.escape(analysis['session'])}”</h1>"]
    n_obs = len(analysis["observers"])
    parts.append(f"<p>Protocol <b>{html.escape(proto)}</b>; {n_obs} observers answered "
                 f"{analysis['main_responses']} main trials ({analysis['responses']} with practice); "
                 f"{len(analysis['flagged'])} flagged by screening"
                 f"{', left out of the scaling' if analysis['options']['exclude_flagged'] and analysis['flagged'] else ''}"
                 f"; median response time {_f(analysis['median_rt_ms'], 0)} ms. File: {html.escape(analysis['path'])}.</p>")
    if analysis.get("note"):
        parts.append(f"<p class='flag'>{html.escape(analysis['note'])}</p>")
    files = {}
    for g in analysis["groups"]:
        gid = g["id"]
        slug = gid.replace("/", "-")
        parts.append(f"<h2>Group {html.escape(gid)}</h2>")
        # stimuli
        cells = []
        for c in g["conditions"]:
            h = conds[c["id"]]["stimulus"]
            if h:
                name = f"img/{h[:16]}.png"
                atomic.write_bytes(out / name, store.stimulus_png(h), durable=False)
                w = store.stimulus_pixels(h).shape[1]
                scale = max(1, 128 // int(w))
                cells.append(f"<td align='center'><img src='{name}' width='{int(w) * scale}'><br>"
                             f"{html.escape(c['source'])}</td>")
        if cells:
            parts.append("<table><tr>" + "".join(cells) + "</tr></table>")
        labels = [c["source"] for c in g["conditions"]]
        if proto == "rating":
            svg = svgplot.errorbar_plot(labels, [c["mos"] for c in g["conditions"]], [c["lower"] for c in g["conditions"]],
                                        [c["upper"] for c in g["conditions"]], title=f"Mean opinion score, {gid}",
                                        ylabel="rating (1-5), 95 % bootstrap interval", legend="MOS")
            fname = f"mos-{slug}.svg"
            rows = [[c["source"], c["ratings"], f"{_f(c['mos'], 2)} [{_f(c['lower'], 2)}, {_f(c['upper'], 2)}]",
                     _f(c.get("texsim")), _f(c.get("mae"), 4)] for c in g["conditions"]]
            header = ["source", "ratings", "MOS [95 % CI]", "texture similarity", "MAE"]
        else:
            svg = svgplot.errorbar_plot(labels, [c["jod"] for c in g["conditions"]], [c["lower"] for c in g["conditions"]],
                                        [c["upper"] for c in g["conditions"]], title=f"JOD scale, {gid}",
                                        ylabel="JOD (0 = reference), 95 % bootstrap CI",
                                        hlines=[(0.0, "reference"), (-1.0, "−1 JOD")],
                                        markers=[([c["bt_jod"] for c in g["conditions"]], "Bradley–Terry (choix)")],
                                        legend="Thurstone Case V (ML)")
            fname = f"jod-{slug}.svg"
            header = ["source", "JOD [95 % CI]", "Bradley–Terry", "won / compared", "win rate [Clopper–Pearson]",
                      "texture similarity", "MAE"]
            rows = [[c["source"], f"{_f(c['jod'], 2)} [{_f(c['lower'], 2)}, {_f(c['upper'], 2)}]", _f(c["bt_jod"], 2),
                     f"{c['wins']} / {c['comparisons']}",
                     f"{_f(c['win_rate'])} [{_f(c['win_lower'])}, {_f(c['win_upper'])}]",
                     _f(c.get("texsim")), _f(c.get("mae"), 4)] for c in g["conditions"]]
        atomic.write_text(out / fname, svg, durable=False)
        files[gid] = fname
        parts.append(f"<p><img src='{fname}'></p>")
        if proto == "2afc-noreference":
            models = [c for c in g["conditions"] if "verdict" in c]
            thr = analysis["options"]["threshold"]
            det = svgplot.errorbar_plot([c["source"] for c in models], [c["correct_rate"] for c in models],
                                        [c["correct_lower"] for c in models], [c["correct_upper"] for c in models],
                                        title=f"Original picked as the real one, {gid}",
                                        ylabel="correct-pick rate, Clopper–Pearson 95 %",
                                        hlines=[(thr, f"{thr:.0%}"), (0.5, "chance")], legend="rate")
            dname = f"detect-{slug}.svg"
            atomic.write_text(out / dname, det, durable=False)
            parts.append(f"<p><img src='{dname}'></p>")
            parts.append(_table(["model", "original picked / trials", "rate [95 % CI]", f"p(rate < {thr:.0%})",
                                 f"p(rate > {thr:.0%})", "verdict"],
                                [[c["source"], f"{c['original_picked']} / {c['trials']}",
                                  f"{_f(c['correct_rate'])} [{_f(c['correct_lower'])}, {_f(c['correct_upper'])}]",
                                  _f(c["p_below_threshold"], 4), _f(c["p_above_threshold"], 4), c["verdict"]]
                                 for c in models]))
        parts.append(_table(header, rows))
        if g.get("pairs"):
            parts.append("<p>Pairs: how often the first was preferred (exact 95 % interval).</p>")
            parts.append(_table(["a", "b", "a preferred / n", "p [Clopper–Pearson]"],
                                [[_short(p["a"]), _short(p["b"]), f"{p['a_over_b']} / {p['n']}",
                                  f"{p['p']:.3f} [{p['lower']:.3f}, {p['upper']:.3f}]"] for p in g["pairs"]]))
        if g.get("spearman_jod_bt") is not None:
            parts.append(f"<p>Thurstone and Bradley–Terry ranks: Spearman ρ = {g['spearman_jod_bt']:.3f}.</p>")
    # numbers beside people
    m = analysis["metrics"]
    cand = [(g["id"], c) for g in analysis["groups"] for c in g["conditions"] if c["role"] != "reference"]
    if cand and any(c.get("texsim") is not None for _, c in cand):
        score = "MOS" if proto == "rating" else "JOD"
        lab = [c["source"] if len(analysis["groups"]) == 1 else f"{c['source']} ({gid})" for gid, c in cand]
        sc = [c["score"] for _, c in cand]
        parts.append("<h2>Our numbers beside people</h2>")
        parts.append(f"<p>Texture similarity (statistics, no pixel correspondence) and MAE (eq. 8.14 on the displayed "
                     f"8-bit sRGB codes) of each stimulus against its reference, beside the people's {score}. "
                     f"Spearman ρ across the {m['conditions']} conditions: {score} vs texture similarity "
                     f"{_f(m['spearman_score_texsim'])}, {score} vs MAE {_f(m['spearman_score_mae'])} "
                     "(a measure that predicts people has ρ near +1 for similarity and near −1 for an error).</p>")
        s1 = svgplot.scatter_plot([c.get("texsim") for _, c in cand], sc, lab, title=f"{score} vs texture similarity",
                                  xlabel="texture similarity", ylabel=score)
        s2 = svgplot.scatter_plot([c.get("mae") for _, c in cand], sc, lab, title=f"{score} vs MAE",
                                  xlabel="MAE (8-bit sRGB)", ylabel=score)
        atomic.write_text(out / "metrics-texsim.svg", s1, durable=False)
        atomic.write_text(out / "metrics-mae.svg", s2, durable=False)
        parts.append("<p><img src='metrics-texsim.svg'> <img src='metrics-mae.svg'></p>")
    # observers
    parts.append("<h2>Observers</h2>")
    obs = analysis["observers"]
    if obs and proto != "rating":
        svg = svgplot.bar_plot([o["id"] for o in obs], [o.get("agreement") for o in obs],
                               colours=["#c0392b" if o["flagged"] else "#1f5fbf" for o in obs],
                               title="Agreement with the others (red: flagged)", ylabel="share of answers",
                               hlines=[(0.5, "chance")], lo=0.0, hi=1.0)
        atomic.write_text(out / "observers.svg", svg, durable=False)
        parts.append("<p><img src='observers.svg'></p>")
    rows = []
    for o in obs:
        ag = o.get("agreement", o.get("correlation"))
        rows.append([o["id"], o.get("kind") or "", o["answers"], f"{o['catch_failures']} / {o['catch_trials']}",
                     _f(o["side_bias_left"], 2), _f(ag, 3), _f(o.get("expected_agreement"), 3),
                     _f(o.get("loglik_z") if proto != "rating" else o.get("p_chance"), 2),
                     _f(o.get("median_rt_ms"), 0), "; ".join(o["reasons"]) if o["flagged"] else ""])
    parts.append(_table(["observer", "kind", "answers", "catch failed", "left on identical pairs",
                         "agreement" if proto != "rating" else "r with the others", "expected",
                         "log-likelihood z" if proto != "rating" else "p (no correlation)",
                         "median RT ms", "flagged because"], rows))
    parts.append("<p>Files: <a href='analysis.json'>analysis.json</a>, <a href='conditions.csv'>conditions.csv</a>, "
                 "<a href='responses.csv'>responses.csv</a>.</p></body></html>")
    atomic.write_json(out / "analysis.json", analysis, durable=False)
    atomic.write_text(out / "conditions.csv", conditions_csv(analysis), durable=False)
    atomic.write_text(out / "responses.csv", responses_csv(store), durable=False)
    atomic.write_text(out / "index.html", "\n".join(parts), durable=False)
    return out / "index.html"


def analyse_session(path, report=None, options=None, progress=None) -> dict:
    """``btfstudio session analyse`` as one call: analyse the session file ``path`` and, with ``report``
    (a folder), write the report; returns the analysis (with 'report': the index.html path)."""
    from .analysis import analyse, require_answers
    from .store import open_session
    with open_session(path) as st:
        res = analyse(st, options, progress=progress)
        require_answers(res, path)
        if report:
            res["report"] = str(write_report(st, res, report))
    return res
