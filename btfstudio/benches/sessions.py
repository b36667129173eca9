"""``btfstudio bench sessions``: the figures of issue 16 (blind comparison sessions).

* ``spearman``: one seeded session through the whole pipeline (design → session file → ``simulate_session``
  → ``analyse``): 20 Thurstone observers with per-observer noise (log-normal noise factors, spread 0.3)
  × 60 test trials over 6 conditions (the original and five graded distortions of a procedural leather;
  every one of the 15 pairs 4 times), plus catch and practice trials and one random-answering observer;
  the Spearman ρ of the recovered JOD scale against the true one. ``random_observer_flagged``: whether
  the screening flags the random observer there (``thurstone_observers_flagged``: honest ones flagged).
* ``coverage``: 200 simulated sessions of the same shape (answers drawn directly from the observer model,
  every session and every bootstrap replicate fitted in one batched Newton solve): the share of the
  1000 non-anchor conditions whose 95 % bootstrap-over-observers interval covers the population's true
  JOD (:func:`~btfstudio.core.sessions.simulate.population_jod`; ``coverage_vs_generating``: against the
  generating values). With one random observer added to each session, ``random_flag_rate`` and
  ``thurstone_false_flag_rate`` are the screening's hit and false-alarm rates (likelihood rule, no catch
  trials).
* ``kill_lost`` / ``kill_duplicates``: ``session run --simulate`` killed with SIGKILL at 10 random seeded
  moments of a scripted session (3 observers × 43 trials, 20 ms between answers; each kill after a
  seeded number of committed answers plus a seeded fraction of an answer) and finally run to the end: answers the killed process had reported committed but the file lacks, and answers stored more than
  once (rows or refused second inserts); ``kill_resume_mismatches`` counts restarts whose first answer
  was not the first unanswered trial, ``kill_answer_mismatches`` answers that differ from an uninterrupted
  run of the same session.

Timing: ``seconds`` is the batched bootstrap of the 200 sessions; the ``baseline`` fits each bootstrap
replicate alone with ``scipy.optimize.minimize`` (the straightforward implementation), timed on a
subset and extrapolated; ``speedup`` = baseline / seconds.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

STAGE = "sessions"
HELP = "JOD recovery (Spearman), bootstrap coverage over 200 sessions, random-observer screening, kill -9 of session run"

TRUE_JOD = (0.0, -0.45, -1.0, -1.6, -2.3, -3.1)
DISTORTIONS = (("blur", 0.6), ("noise", 0.35), ("blur", 1.2), ("noise", 0.8), ("blur", 2.5))


def add_arguments(p):
    p.add_argument("--sessions", type=int, default=200, help="simulated sessions of the coverage test (200)")
    p.add_argument("--observers", type=int, default=20, help="Thurstone observers per session (20)")
    p.add_argument("--repeats", type=int, default=4, help="presentations of each of the 15 pairs per observer (4 → 60 trials)")
    p.add_argument("--noise-spread", type=float, default=0.3, help="log-normal spread of the observers' noise factors")
    p.add_argument("--bootstrap", type=int, default=500, help="bootstrap replicates per session (500)")
    p.add_argument("--kills", type=int, default=10, help="SIGKILLs of session run (10; 0 skips the kill test)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--baseline-fits", type=int, default=200, help="scipy fits timed for the baseline (extrapolated)")


def bench_design(repeats: int = 4, catch: int = 4, practice: int = 2, seed: int = 0, size: int = 48) -> dict:
    srcs = [{"id": "original"}] + [{"id": f"{name}{k + 1}", "kind": "distorted", "distortion": name, "strength": s}
                                   for k, (name, s) in enumerate(DISTORTIONS)]
    return {"name": "bench sessions", "protocol": "2afc-reference", "trials": 15 * repeats, "catch": catch,
            "practice": practice, "seed": seed,
            "materials": [{"id": "leather", "preset": "leather", "size": size, "sources": srcs}],
            "scenes": [{"id": "s0", "view": [30, 0], "light": [45, 90]}]}


def true_jod_by_source() -> dict:
    ids = ["original"] + [f"{name}{k + 1}" for k, (name, _) in enumerate(DISTORTIONS)]
    return dict(zip(ids, TRUE_JOD))


# ------------------------------------------------------------------------------------------ pipeline
def pipeline_session(work: Path, args) -> dict:
    from ..core.sessions.analysis import AnalysisOptions, analyse, spearman
    from ..core.sessions.design import design_from_dict
    from ..core.sessions.runner import create_session, simulate_session
    from ..core.sessions.simulate import observers_from_dict
    st = create_session(design_from_dict(bench_design(args.repeats, seed=args.seed)), work / "bench.sqlite",
                        overwrite=True)
    pop = observers_from_dict({"seed": args.seed, "true_jod": true_jod_by_source(), "thurstone": args.observers,
                               "random": 1, "noise_spread": args.noise_spread})
    t0 = time.perf_counter()
    simulate_session(st, pop)
    t_sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    a = analyse(st, AnalysisOptions(bootstrap=args.bootstrap, seed=args.seed))
    t_an = time.perf_counter() - t0
    st.close()
    truth = true_jod_by_source()
    conds = a["groups"][0]["conditions"]
    est = [c["jod"] for c in conds]
    tru = [truth[c["source"]] for c in conds]
    obs = {o["id"]: o for o in a["observers"]}
    rnd = [k for k in obs if "random" in k]
    return {"spearman": round(float(spearman(est, tru)), 4),
            "jod_recovered": {c["source"]: round(c["jod"], 3) for c in conds},
            "jod_true": {c["source"]: truth[c["source"]] for c in conds},
            "random_observer_flagged": bool(all(obs[k]["flagged"] for k in rnd)),
            "random_observer_reasons": [r for k in rnd for r in obs[k]["reasons"]],
            "thurstone_observers_flagged": int(sum(o["flagged"] for k, o in obs.items() if k not in rnd)),
            "pipeline_responses": int(a["responses"]), "pipeline_simulate_seconds": round(t_sim, 3),
            "pipeline_analyse_seconds": round(t_an, 3)}


# ------------------------------------------------------------------------------------------ coverage
def simulate_counts(n_sessions, n_obs, repeats, spread, seed, random_observer=False):
    """Count matrices (S, O, n, n) of balanced sessions drawn from the Thurstone observer model."""
    from ..core.sessions.scaling import thurstone_probability
    s = np.asarray(TRUE_JOD)
    n = s.size
    rng = np.random.default_rng([seed, 31])
    O = n_obs + int(random_observer)
    noise = np.exp(rng.normal(0.0, spread, (n_sessions, n_obs)))
    X = np.zeros((n_sessions, O, n, n))
    for i in range(n):
        for j in range(i + 1, n):
            p = thurstone_probability(s[i] - s[j], noise)
            if random_observer:
                p = np.concatenate([p, np.full((n_sessions, 1), 0.5)], axis=1)
            w = rng.binomial(repeats, p)
            X[:, :, i, j] += w
            X[:, :, j, i] += repeats - w
    return X


def coverage(args) -> dict:
    from ..core.sessions.analysis import agreement, likelihood_flags
    from ..core.sessions.scaling import bootstrap_observers
    from ..core.sessions.simulate import population_jod
    X = simulate_counts(args.sessions, args.observers, args.repeats, args.noise_spread, args.seed, True)
    Xt = X[:, :-1]
    t0 = time.perf_counter()
    b = bootstrap_observers(Xt, 0, n_boot=args.bootstrap, seed=args.seed)
    secs = time.perf_counter() - t0
    truth = population_jod(TRUE_JOD, args.noise_spread)
    lo, hi = b["lower"][:, 1:], b["upper"][:, 1:]
    cov = float(np.mean((lo <= truth[1:]) & (truth[1:] <= hi)))
    gen = np.asarray(TRUE_JOD)[1:]
    cov_gen = float(np.mean((lo <= gen) & (gen <= hi)))
    from scipy import stats
    rho = [stats.spearmanr(b["scale"][k], TRUE_JOD).statistic for k in range(args.sessions)]
    t1 = time.perf_counter()
    _, _, flags = likelihood_flags(agreement(X), 0.05)
    t_screen = time.perf_counter() - t1
    return {"coverage": round(cov, 4), "coverage_vs_generating": round(cov_gen, 4),
            "coverage_intervals": int(lo.size), "coverage_target": [0.90, 0.98],
            "population_jod": [round(float(v), 4) for v in truth],
            "mean_interval_width": round(float(np.mean(hi - lo)), 4),
            "spearman_mean_over_sessions": round(float(np.mean(rho)), 4),
            "spearman_min_over_sessions": round(float(np.min(rho)), 4),
            "random_flag_rate": round(float(flags[:, -1].mean()), 4),
            "thurstone_false_flag_rate": round(float(flags[:, :-1].mean()), 4),
            "seconds": round(secs, 3), "seconds_screening": round(t_screen, 3),
            "fits": int(args.sessions * (args.bootstrap + 1))}


def baseline_fit_seconds(args) -> tuple[float, float]:
    """Seconds per single Thurstone fit with scipy.optimize.minimize (L-BFGS-B, analytic gradient),
    and its largest deviation from the batched Newton fit (the two must agree)."""
    from scipy import optimize, special
    from ..core.sessions.scaling import SIGMA_JOD, thurstone_fit
    X = simulate_counts(max(1, args.baseline_fits // 10), args.observers, args.repeats, args.noise_spread,
                        args.seed + 1)
    rng = np.random.default_rng(5)
    picks = [X[k % len(X)][rng.integers(0, args.observers, args.observers)].sum(0) for k in range(args.baseline_fits)]
    lam = 1.0 / 8.0 ** 2

    def fit(C):
        n = C.shape[0]

        def f(x):
            s = np.concatenate([[0.0], x])
            Z = (s[:, None] - s[None, :]) / SIGMA_JOD
            L = -(C * special.log_ndtr(Z)).sum() + 0.5 * lam * (x @ x)
            R = np.exp(-0.5 * Z * Z - 0.5 * np.log(2 * np.pi) - special.log_ndtr(Z))
            CR = C * R
            g = -(CR.sum(1) - CR.sum(0)) / SIGMA_JOD
            return L, g[1:] + lam * x
        r = optimize.minimize(f, np.zeros(n - 1), jac=True, method="L-BFGS-B", options={"gtol": 1e-9})
        return np.concatenate([[0.0], r.x])
    t0 = time.perf_counter()
    out = [fit(C) for C in picks]
    per = (time.perf_counter() - t0) / len(picks)
    dev = float(np.max(np.abs(np.array(out) - thurstone_fit(np.array(picks)))))
    return per, dev


# ------------------------------------------------------------------------------------------ kill -9
def kill_run(work, *, kills: int = 10, seed: int = 0, observers: int = 3, trials: int = 40, pace_ms: float = 20.0,
             after_stored=(1, 16), timeout: float = 120.0) -> dict:
    """SIGKILL ``btfstudio session run S --simulate`` at ``kills`` seeded random moments, then run it to the end.

    A moment is drawn from the seed: after the run has reported a number of committed answers drawn
    from ``after_stored`` (so every kill lands while it is answering), a further delay uniform in
    [0, 1.5 × pace): before, during or after a commit. Returns the counts named in the module doc and
    the per-run details."""
    from ..core.sessions.design import design_from_dict
    from ..core.sessions.runner import create_session, simulate_session
    from ..core.sessions.simulate import observers_from_dict
    from ..core.sessions.store import open_session
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    d = {"name": "kill test", "protocol": "2afc-reference", "trials": trials, "catch": 2, "practice": 1, "seed": seed,
         "materials": [{"id": "leather", "preset": "leather", "size": 24, "sources": [
             {"id": "original"}, {"id": "blur", "kind": "distorted", "distortion": "blur", "strength": 1.0},
             {"id": "noise", "kind": "distorted", "distortion": "noise", "strength": 0.5}]}]}
    obs = {"seed": seed, "true_jod": {"original": 0, "blur": -1.0, "noise": -0.6}, "thurstone": observers - 1,
           "random": 1}
    (work / "observers.json").write_text(json.dumps(obs))
    path, ref = work / "kill.sqlite", work / "reference.sqlite"
    for p in (path, ref):
        create_session(design_from_dict(d), p, overwrite=True).close()
    simulate_session(str(ref), observers_from_dict(obs))
    with open_session(ref) as st:
        expected = {(r["observer"], r["trial"]): r["answer"] for r in st.responses()}
    rng = np.random.default_rng([seed, 99])
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    cmd = [sys.executable, "-m", "btfstudio", "session", "run", str(path), "--simulate", str(work / "observers.json"),
           "--pace-ms", str(pace_ms), "--trace"]
    runs, lost, resume_mismatch, refused = [], 0, 0, 0

    def first_unanswered():
        with open_session(path) as st:
            out = {}
            for o in st.observers():
                t = st.next_trial(o["id"])
                out[o["id"]] = None if t is None else t.index
            return out

    for k in range(kills + 1):
        before = first_unanswered()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        lines = []

        def reader(f=proc.stdout, lines=lines):
            for ln in f:
                lines.append(ln.strip())
        th = threading.Thread(target=reader, daemon=True)
        th.start()
        killed = False
        after = int(rng.integers(*after_stored))
        wait = float(rng.uniform(0.0, 1.5 * pace_ms / 1000.0))
        if k < kills:
            t_end = time.monotonic() + timeout
            while proc.poll() is None and sum(ln.startswith("stored ") for ln in lines) < after \
                    and time.monotonic() < t_end:
                time.sleep(0.002)
            time.sleep(wait)
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGKILL)
                killed = True
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        th.join(5)
        err = proc.stderr.read()
        refused += err.count("already has an answer")
        stored = [ln.split() for ln in lines if ln.startswith("stored ")]
        with open_session(path) as st:
            have = {(r["observer"], r["trial"]) for r in st.responses()}
        run_lost = sum((s[1], int(s[2])) not in have for s in stored)
        lost += run_lost
        # the first answer of each observer in this run must be their first unanswered trial
        firsts = {}
        for s in stored:
            firsts.setdefault(s[1], int(s[2]))
        for o, idx in firsts.items():
            if o in before and before[o] is not None and before[o] != idx:
                resume_mismatch += 1
        runs.append({"run": k, "killed": killed, "after_stored": after if k < kills else None,
                     "delay_s": round(wait, 4) if k < kills else None,
                     "stored": len(stored), "lost": run_lost, "exit": proc.returncode,
                     "resumed_at": {o: i for o, i in before.items() if i is not None}})
        if not killed and k < kills:
            break           # the session ended before the kill: nothing more to interrupt
    with open_session(path) as st:
        dup_rows = st.con.execute("SELECT COUNT(*) FROM (SELECT observer, trial, COUNT(*) c FROM responses "
                                  "GROUP BY observer, trial HAVING c > 1)").fetchone()[0]
        got = {(r["observer"], r["trial"]): r["answer"] for r in st.responses()}
        planned = st.con.execute("SELECT COUNT(*) FROM trials").fetchone()[0]
    mism = sum(got.get(key) != v for key, v in expected.items())
    return {"kills": int(sum(r["killed"] for r in runs)), "kill_lost": int(lost),
            "kill_duplicates": int(dup_rows + refused), "kill_resume_mismatches": int(resume_mismatch),
            "kill_answer_mismatches": int(mism), "kill_missing": int(planned - len(got)),
            "kill_trials": int(planned), "kill_runs": runs}


def run(args) -> dict:
    from ._common import speedup
    out = {"stage": STAGE}
    with tempfile.TemporaryDirectory(prefix="btf-bench-sessions-") as tmp:
        tmp = Path(tmp)
        out.update(pipeline_session(tmp, args))
        cov = coverage(args)
        out.update(cov)
        per, dev = baseline_fit_seconds(args)
        base = per * cov["fits"]
        out.update(baseline=f"each bootstrap replicate fitted alone with scipy.optimize.minimize (L-BFGS-B, analytic "
                            f"gradient), {args.baseline_fits} fits timed and extrapolated to {cov['fits']}",
                   baseline_seconds=round(base, 3), speedup=speedup(base, cov["seconds"], 1),
                   baseline_max_abs_difference=round(dev, 6))
        if args.kills:
            k = kill_run(tmp / "kill", kills=args.kills, seed=args.seed)
            runs = k.pop("kill_runs")
            out.update(k)
            out["kill_stored_per_run"] = [r["stored"] for r in runs]
    return out
