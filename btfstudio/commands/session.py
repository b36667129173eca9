"""``btfstudio session``: blind comparison sessions (issue 16).

* ``session new DESIGN.json --out S.sqlite``: validate the design, render every stimulus ahead
  (headless) and write the session file; scenes that name a mesh are drawn by the viewport's 'scene'
  renderer (:mod:`btfstudio.render.stimuli`, registered here), the flat sample by 'sample';
* ``session run S.sqlite --observer ID``: the observer window (full screen on ``--screen N``) for one
  observer, resuming at their first unanswered trial; ``--simulate OBSERVERS.json`` answers with
  simulated observers instead (``--pace-ms`` between answers, ``--trace`` prints each stored answer);
* ``session analyse S.sqlite --report DIR [--json]``: screening, JOD scaling with bootstrap intervals,
  Bradley–Terry, the 75 % test, texture similarity and MAE beside; the HTML report;
* ``session export S.sqlite --csv [OUT]``: every response joined with its trial;
* ``session info S.sqlite``: what the file holds.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from ..core.errors import InputError


def register(sub):
    from ..cli import add_json_flag
    from ..core.sessions.analysis import AnalysisOptions
    p = sub.add_parser("session", help="blind comparison sessions: design, run (people or simulated), analyse")
    s = p.add_subparsers(dest="session_command", metavar="ACTION", required=True)

    n = s.add_parser("new", help="render the stimuli of DESIGN.json ahead and write a session file")
    n.add_argument("design", help="the session design (JSON; see btfstudio.core.sessions.design)")
    n.add_argument("--out", required=True, help="the new session file (.sqlite)")
    n.add_argument("--renderer", default=None,
                   help="stimulus renderer: sample (the flat sample) or scene (the viewport: meshes); default the "
                        "design's ('scene' when its scenes name a mesh, else 'sample')")
    n.add_argument("--overwrite", action="store_true", help="replace an existing session file")
    n.add_argument("--quiet", action="store_true", help="no progress bar")
    add_json_flag(n)
    n.set_defaults(func=run_new)

    r = s.add_parser("run", help="run the session for one observer (window) or for simulated observers")
    r.add_argument("session", help="the session file")
    who = r.add_mutually_exclusive_group(required=True)
    who.add_argument("--observer", help="observer id (an id, not a name); opens the observer window")
    who.add_argument("--simulate", metavar="OBSERVERS.json", help="answer with simulated observers")
    r.add_argument("--name", default=None, help="the observer's name, only if they want it stored")
    r.add_argument("--screen", type=int, default=None, help="screen number of the observer window (default: primary)")
    r.add_argument("--windowed", action="store_true", help="a normal window instead of full screen")
    r.add_argument("--platform", default=None, help="Qt platform plugin (xcb, wayland, offscreen, ...)")
    r.add_argument("--pace-ms", type=float, default=0.0, help="simulated: milliseconds between answers")
    r.add_argument("--trace", action="store_true",
                   help="simulated: print 'resume OBS TRIAL' at start and 'stored OBS TRIAL ANSWER' after each commit")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    add_json_flag(r)
    r.set_defaults(func=run_run)

    a = s.add_parser("analyse", aliases=["analyze"], help="screening, JOD scaling, tests, report")
    a.add_argument("session", help="the session file")
    a.add_argument("--report", default=None, metavar="DIR", help="write the HTML report (and CSVs) into DIR")
    d = AnalysisOptions()
    a.add_argument("--bootstrap", type=int, default=d.bootstrap, help=f"bootstrap replicates (default {d.bootstrap})")
    a.add_argument("--seed", type=int, default=d.seed, help="seed of the bootstrap")
    a.add_argument("--level", type=float, default=d.level, help="interval level (default 0.95)")
    a.add_argument("--keep-flagged", action="store_true", help="keep flagged observers in the scaling")
    a.add_argument("--threshold", type=float, default=d.threshold,
                   help="correct-pick rate of the indistinguishability test (default 0.75)")
    a.add_argument("--catch-fail-max", type=float, default=d.catch_fail_max,
                   help="largest share of failed catch trials before an observer is flagged (default 0.25)")
    a.add_argument("--no-metrics", action="store_true", help="skip texture similarity and MAE")
    add_json_flag(a)
    a.set_defaults(func=run_analyse)

    e = s.add_parser("export", help="export the responses")
    e.add_argument("session", help="the session file")
    e.add_argument("--csv", nargs="?", const="", required=True, metavar="OUT",
                   help="write a CSV (default: the session file's name with .csv)")
    add_json_flag(e)
    e.set_defaults(func=run_export)

    i = s.add_parser("info", help="what a session file holds")
    i.add_argument("session")
    add_json_flag(i)
    i.set_defaults(func=run_info)


def offer_scene_renderer() -> None:
    """Register the viewport's 'scene' stimulus renderer (this layer may import render; core may not)."""
    from ..render.stimuli import register
    register()


def run_new(args):
    from ..core.progress import terminal_progress
    from ..core.sessions.runner import new_session
    offer_scene_renderer()
    info = new_session(args.design, args.out, renderer=args.renderer, overwrite=args.overwrite,
                       progress=terminal_progress("session new", quiet=args.quiet or args.json))
    if not args.json:
        print(f"wrote {args.out}: {info['conditions']} conditions, {info['stimuli']} stimuli "
              f"({info['renderer']} renderer, {info['render_ms']:.0f} ms), protocol {info['protocol']}")
    return info


def run_run(args):
    from ..core.sessions.store import open_session
    offer_scene_renderer()   # live sessions render at the trials
    st = open_session(args.session)
    if args.simulate:
        return _simulate(args, st)
    st.close()
    from ..cli import has_display
    platform = args.platform
    if platform is None and not has_display():
        raise InputError("$DISPLAY / $WAYLAND_DISPLAY", "a display for the observer window",
                         "none set (use --simulate OBSERVERS.json for simulated observers, or run under xvfb-run)")
    if platform:
        os.environ["QT_QPA_PLATFORM"] = platform
    from ..app.observer import run_observer_window
    res = run_observer_window(args.session, args.observer, name=args.name, screen=args.screen,
                              fullscreen=not args.windowed)
    if not args.json:
        print(f"observer {args.observer}: {res['answered']} of {res['total']} trials answered"
              + (" (paused, resume with the same command)" if res["answered"] < res["total"] else ""))
    return res


def _simulate(args, st):
    from ..core.progress import terminal_progress
    from ..core.sessions.runner import simulate_session
    from ..core.sessions.simulate import load_observers
    pop = load_observers(args.simulate)
    quiet = args.quiet or args.json or args.trace
    on_stored = None
    if args.trace:
        for ob in pop.observers:
            if st.has_observer(ob.id):
                t = st.next_trial(ob.id)
                print(f"resume {ob.id} {t.index if t else 'done'}", flush=True)

        def on_stored(t, ans):
            print(f"stored {t.observer} {t.index} {ans}", flush=True)
    try:
        res = simulate_session(st, pop, pace_s=args.pace_ms / 1000.0, on_stored=on_stored,
                               progress=terminal_progress("simulate", quiet=quiet))
    finally:
        st.close()
    if not args.json:
        print(f"{res['observers']} simulated observers; {res['responses']} responses stored in {args.session}",
              file=sys.stderr if args.trace else sys.stdout)
    return res


def run_analyse(args):
    from ..core.progress import terminal_progress
    from ..core.sessions.analysis import AnalysisOptions
    from ..core.sessions.report import analyse_session
    opts = AnalysisOptions(bootstrap=args.bootstrap, seed=args.seed, level=args.level,
                           exclude_flagged=not args.keep_flagged, threshold=args.threshold,
                           catch_fail_max=args.catch_fail_max, metrics=not args.no_metrics)
    res = analyse_session(args.session, args.report, opts, progress=terminal_progress("analyse", quiet=args.json))
    if not args.json:
        _print_summary(res)
    return res


def _print_summary(res):
    score = res["score"].upper()
    print(f"session {res['session']} ({res['protocol']}): {len(res['observers'])} observers, "
          f"{res['main_responses']} main answers; flagged: {', '.join(res['flagged']) or 'none'}")
    for g in res["groups"]:
        print(f"  {g['id']}")
        for c in g["conditions"]:
            if res["score"] == "mos":
                v = f"MOS {c['mos']:.2f} [{c['lower']:.2f}, {c['upper']:.2f}]" if c["mos"] is not None else "MOS –"
            else:
                v = (f"{score} {c['jod']:+.2f} [{c['lower']:+.2f}, {c['upper']:+.2f}]  BT {c['bt_jod']:+.2f}"
                     if c["jod"] is not None else f"{score} –")
            extra = f"  {c['verdict']}" if c.get("verdict") else ""
            print(f"    {c['source']:<16} {v}{extra}")
    m = res["metrics"]
    if m.get("spearman_score_texsim") is not None:
        print(f"  Spearman {score} vs texture similarity {m['spearman_score_texsim']:.3f}, vs MAE "
              f"{m['spearman_score_mae'] if m['spearman_score_mae'] is None else round(m['spearman_score_mae'], 3)}")
    if res.get("report"):
        print(f"report: {res['report']}")


def run_export(args):
    from ..core.sessions.report import export_csv
    from ..core.sessions.store import open_session
    out = args.csv or str(Path(args.session).with_suffix(".csv"))
    with open_session(args.session) as st:
        res = export_csv(st, out)
    if not args.json:
        print(f"wrote {res['rows']} responses to {out}")
    return res


def run_info(args):
    from ..core.sessions.store import open_session
    with open_session(args.session) as st:
        info = st.info()
        info["observers_list"] = [{"id": o["id"], "kind": o["kind"], "answered": st.n_answered(o["id"]),
                                   "planned": st.n_trials(o["id"])} for o in st.observers()]
    if not args.json:
        print(f"{info['path']}: {info['name']} ({info['protocol']}), {info['conditions']} conditions, "
              f"{info['stimuli']} stimuli, {info['observers']} observers, {info['responses']} responses")
        for o in info["observers_list"]:
            print(f"  {o['id']} ({o['kind']}): {o['answered']} / {o['planned']}")
    return info

