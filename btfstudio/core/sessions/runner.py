"""Making and running sessions: :func:`create_session` renders every stimulus ahead and writes the
session file; :class:`SessionRunner` is one observer's run (the observer window and the simulation
both drive it); :func:`simulate_session` answers with simulated observers.
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from ..errors import InputError
from ..progress import Progress, report
from .design import Design, Trial, catch_plan, make_catch, make_trial, observer_seed, plan_practice, plan_trials
from .simulate import ObserverPopulation
from .stimuli import StimulusRenderer, get_renderer, render_display
from .store import SessionStore, open_session

__all__ = ["create_session", "SessionRunner", "simulate_session"]


def _group_stops(design: Design, gid: str, ref_linear) -> float:
    from ..display import auto_exposure
    sc = design.conditions[design.groups[gid].reference].spec["scene"]
    if sc.get("exposure") is not None:
        return float(sc["exposure"])
    return float(auto_exposure(ref_linear))


def create_session(design: Design, out, *, renderer: StimulusRenderer | None = None, overwrite: bool = False,
                   progress: Progress | None = None) -> SessionStore:
    """Write a new session file ``out`` for ``design``, every stimulus rendered by ``renderer`` (default:
    the design's) ahead of the session; with ``render = 'live'`` only each group's reference is rendered
    now (it fixes the group's exposure) and the rest at the trials. Returns the open store."""
    renderer = renderer or get_renderer(design.options.renderer)

    def fill(st: SessionStore):
        conds = st.conditions()
        by_group: dict = {}
        for c in conds:
            by_group.setdefault(c["group"], []).append(c)
        total = len(conds) if design.options.render == "ahead" else len(by_group)
        done = 0
        for gid, cs in by_group.items():
            ref = next(c for c in cs if c["role"] == "reference")
            report(progress, done, total, f"rendering {ref['id']}")
            stim, lin = render_display(ref["spec"], renderer, 0.0, design.options.surround)
            stops = _group_stops(design, gid, lin)
            stim, _ = render_display(ref["spec"], renderer, stops, design.options.surround)
            st.put_stimulus(ref["id"], stim, stops)
            done += 1
            if design.options.render != "ahead":
                continue
            for c in cs:
                if c is ref:
                    continue
                report(progress, done, total, f"rendering {c['id']}")
                stim, _ = render_display(c["spec"], renderer, stops, design.options.surround)
                st.put_stimulus(c["id"], stim, stops)
                done += 1
        report(progress, total, total, "stimuli rendered")

    return SessionStore.create(out, design, fill, overwrite=overwrite)


class SessionRunner:
    """One observer's run through a session: :meth:`next_trial` (resuming at the first unanswered trial),
    :meth:`stimuli` (the pixels to show) and :meth:`record` (one transaction per answer).

    The observer is registered on first use with their planned trials (balanced designs: every trial at
    once; ASAP: the practice trials, then each batch as it is needed, chosen from all answers so far)."""

    def __init__(self, store: SessionStore, observer: str, *, name: str | None = None, kind: str = "person",
                 model=None, renderer: StimulusRenderer | None = None, info: dict | None = None):
        self.store = store
        self.design = store.design
        self.observer = str(observer)
        self._renderer = renderer
        self._pix: dict = {}
        self._conds = {c["id"]: c for c in store.conditions()}
        if not store.has_observer(self.observer):
            trials = (plan_trials(self.design, self.observer) if self.design.options.pairs == "balanced"
                      else plan_practice(self.design, self.observer))
            store.add_observer(self.observer, name=name, kind=kind, model=model, trials=trials, info=info)
        self.resumed_at = self.store.next_trial(self.observer)

    @property
    def total(self) -> int:
        o = self.design.options
        return o.practice + o.trials + o.catch

    def answered(self) -> int:
        return self.store.n_answered(self.observer)

    def next_trial(self) -> Trial | None:
        t = self.store.next_trial(self.observer)
        if t is not None or self.design.options.pairs == "balanced":
            return t
        planned_main = self.store.n_trials(self.observer, "main")
        o = self.design.options
        if planned_main >= o.trials + o.catch:
            return None
        self._plan_batch(planned_main)
        return self.store.next_trial(self.observer)

    def _plan_batch(self, start: int) -> None:
        from .active import select_pairs
        o = self.design.options
        seed = observer_seed(o.seed, self.observer)
        n = min(o.asap_batch, o.trials + o.catch - start)
        pos, catches = catch_plan(self.design, self.observer)
        cmap = {p: (k, g) for p, k, g in catches}
        n_test = sum(1 for p in range(start, start + n) if p not in cmap)
        items = select_pairs(self.design, self.store.responses(), n_test, seed=[seed, 20, start]) if n_test else []
        rng = np.random.default_rng([seed, 21, start])
        crng = np.random.default_rng([seed, 22, start])
        trials, it = [], iter(items)
        for p in range(start, start + n):
            idx = o.practice + p
            if p in cmap:
                kind, g = cmap[p]
                trials.append(make_catch(self.design, self.observer, idx, "main", g, kind, crng))
            else:
                trials.append(make_trial(self.design, self.observer, idx, "main", next(it), bool(rng.integers(2))))
        self.store.add_trials(trials)

    # ------------------------------------------------------------------ stimuli
    def _pixels(self, cid: str) -> tuple[np.ndarray, float]:
        live = self.design.options.render == "live" and self._conds[cid]["role"] != "reference"
        if not live:
            if cid not in self._pix:
                h = self.store.stimulus_of(cid)
                if h is None:
                    raise InputError(self.store.path, f"a stimulus for condition {cid!r}", "none stored")
                self._pix[cid] = self.store.stimulus_pixels(h)
            return self._pix[cid], 0.0
        if self._renderer is None:
            self._renderer = get_renderer(self.design.options.renderer)
        c = self._conds[cid]
        gid = c["group"]
        ref = next(x for x in self._conds.values() if x["group"] == gid and x["role"] == "reference")
        stops = float(ref["exposure_stops"] or 0.0)   # fixed by create_session from the reference
        t0 = time.perf_counter()
        stim, _ = render_display(c["spec"], self._renderer, stops, self.design.options.surround)
        ms = (time.perf_counter() - t0) * 1000.0
        self.store.put_stimulus(cid, stim, stops)
        return stim.pixels, ms

    def stimuli(self, trial: Trial) -> dict:
        """{'left', 'right', 'reference': uint8 (H, W, 3) or None, 'frame_ms': render time (live only)}."""
        out, frame = {}, 0.0
        for key, cid in (("left", trial.left), ("right", trial.right), ("reference", trial.reference)):
            if cid is None:
                out[key] = None
                continue
            px, ms = self._pixels(cid)
            out[key] = px
            frame += ms
        out["frame_ms"] = frame if self.design.options.render == "live" else None
        return out

    def record(self, trial: Trial, answer: str, rt_ms: float, **kw) -> str | None:
        return self.store.record_response(trial, answer, rt_ms, **kw)


def simulate_session(store: SessionStore | str, population: ObserverPopulation, *, pace_s: float = 0.0,
                     progress: Progress | None = None, on_stored: Callable[[Trial, str], None] | None = None) -> dict:
    """Answer every trial of every simulated observer (resuming where a previous run stopped)."""
    own = not isinstance(store, SessionStore)
    st = open_session(store) if own else store
    try:
        conds = {c["id"]: c for c in st.conditions()}
        value = population.value_function(conds)
        # check every condition has a truth before anything is stored
        for cid in conds:
            value(cid)
        o = st.design.options
        total = len(population.observers) * (o.practice + o.trials + o.catch)
        done = 0
        resumed = {}
        for ob in population.observers:
            run = SessionRunner(st, ob.id, kind="simulated", model=ob.to_dict())
            resumed[ob.id] = None if run.resumed_at is None else int(run.resumed_at.index)
            done += run.answered()
            while True:
                t = run.next_trial()
                if t is None:
                    break
                report(progress, done, total, f"{ob.id}: trial {t.index + 1}")
                ans, rt = ob.answer(t, value, np.random.default_rng([ob.seed, int(t.index)]))
                if pace_s:
                    time.sleep(pace_s)
                run.record(t, ans, rt, shown_at=time.time() - rt / 1000.0, answered_at=time.time())
                done += 1
                if on_stored is not None:
                    on_stored(t, ans)
        report(progress, total, total, "simulated")
        return {"session": str(st.path), "observers": len(population.observers), "responses": st.n_answered(),
                "resumed_at": resumed}
    finally:
        if own:
            st.close()


def new_session(design, out, *, renderer: str | None = None, overwrite: bool = False,
                progress: Progress | None = None) -> dict:
    """``btfstudio session new`` as one call: ``design`` a :class:`Design`, a dict or a JSON path; returns
    the new file's :meth:`~.store.SessionStore.info` with the renderer and its total render time."""
    from pathlib import Path
    from .design import design_from_dict, load_design
    if isinstance(design, dict):
        design = design_from_dict(design)
    elif not isinstance(design, Design):
        design = load_design(design)
    r = get_renderer(renderer or design.options.renderer)
    try:
        st = create_session(design, out, renderer=r, overwrite=overwrite, progress=progress)
    finally:
        release = getattr(r, "release", None)   # a renderer holding a GL context lets it go
        if callable(release):
            release()
    try:
        info = st.info()
        info["renderer"] = r.name
        info["render_ms"] = round(sum(s["render_ms"] or 0 for s in st.stimuli()), 1)
    finally:
        st.close()
    info["path"] = str(Path(out))
    return info
