"""Tests of blind comparison sessions (issue 16): designs, stimuli, the SQLite store, simulated observers,
scaling (Clopper–Pearson, Thurstone Case V, Bradley–Terry), screening and the analysis.

Every random step has a seed; the simulated sessions are small (a few observers × tens of trials on
48² procedural stimuli).
"""
from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest

from btfstudio.core.errors import InputError
from btfstudio.core.sessions.analysis import AnalysisOptions, agreement, analyse
from btfstudio.core.sessions.design import design_from_dict, load_design, observer_seed, plan_trials
from btfstudio.core.sessions.runner import SessionRunner, create_session, simulate_session
from btfstudio.core.sessions.scaling import (SIGMA_JOD, bootstrap_observers, bradley_terry, clopper_pearson,
                                             thurstone_fit, thurstone_probability)
from btfstudio.core.sessions.simulate import observers_from_dict, population_jod
from btfstudio.core.sessions.stimuli import SampleRenderer, dataset_image, distort, stimulus_hash
from btfstudio.core.sessions.store import DuplicateResponse, open_session


def _design(protocol="2afc-reference", **kw):
    d = {"name": "t", "protocol": protocol, "trials": 24, "catch": 2, "practice": 1, "seed": 3,
         "materials": [{"id": "leather", "preset": "leather", "size": 32, "sources": [
             {"id": "original"},
             {"id": "blur", "kind": "distorted", "distortion": "blur", "strength": 1.5},
             {"id": "noise", "kind": "distorted", "distortion": "noise", "strength": 0.4},
             {"id": "same", "kind": "distorted", "distortion": "gain", "strength": 0.0}]}],
         "scenes": [{"id": "s0", "view": [30, 0], "light": [45, 90]}]}
    d.update(kw)
    return d


TRUE = {"original": 0.0, "same": 0.0, "noise": -0.8, "blur": -2.0}


@pytest.fixture(scope="module")
def session_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("s") / "s.sqlite"
    create_session(design_from_dict(_design()), path).close()
    return path


def _copy(path, tmp_path):
    import shutil
    dst = tmp_path / "copy.sqlite"
    shutil.copy(path, dst)
    return dst


# ----------------------------------------------------------------------------- statistics
def test_clopper_pearson_known_values():
    lo, hi = clopper_pearson(7, 10)
    assert abs(lo - 0.3475) < 1e-4 and abs(hi - 0.9333) < 1e-4      # the textbook 7/10 interval
    lo, hi = clopper_pearson(np.array([0, 10, 0]), np.array([10, 10, 0]))
    assert lo[0] == 0 and abs(hi[0] - 0.3085) < 1e-4 and hi[1] == 1 and abs(lo[1] - 0.6915) < 1e-4
    assert (lo[2], hi[2]) == (0.0, 1.0)


def test_one_jod_is_75_percent():
    assert abs(float(thurstone_probability(1.0)) - 0.75) < 1e-12
    assert abs(SIGMA_JOD - 1.4826) < 1e-4


def test_thurstone_recovers_scale_from_expected_counts_and_is_batched():
    s = np.array([0.0, -0.5, -1.3, 0.7])
    P = thurstone_probability(s[:, None] - s[None, :])
    C = P * 1e5
    np.fill_diagonal(C, 0)
    est = thurstone_fit(C, 0, prior_sd=0)
    np.testing.assert_allclose(est, s, atol=1e-6)
    # batched: a stack of problems, each anchored at its own 0
    est2 = thurstone_fit(np.stack([C, C * 2, C.T]), 0, prior_sd=0)
    np.testing.assert_allclose(est2[0], s, atol=1e-6)
    np.testing.assert_allclose(est2[2], -s, atol=1e-6)
    # anchored elsewhere: shifted
    np.testing.assert_allclose(thurstone_fit(C, 2, prior_sd=0), s - s[2], atol=1e-6)


def test_thurstone_unanimous_and_unconnected_stay_finite():
    C = np.zeros((3, 3))
    C[0, 1] = 10          # unanimous; condition 2 never compared
    s, cov = thurstone_fit(C, 0, return_cov=True)
    assert np.all(np.isfinite(s)) and s[1] < -2 and abs(s[2]) < 1e-6
    assert cov[0, 0] == 0 and cov[2, 2] > cov[1, 1]
    with pytest.raises(InputError):
        thurstone_fit(-C)


def test_bradley_terry_agrees_with_thurstone():
    rng = np.random.default_rng(0)
    s = np.array([0.0, -0.6, -1.4, -2.5])
    C = np.zeros((4, 4))
    for _ in range(3000):
        i, j = rng.choice(4, 2, replace=False)
        if rng.random() < thurstone_probability(s[i] - s[j]):
            C[i, j] += 1
        else:
            C[j, i] += 1
    jod, bt = thurstone_fit(C), bradley_terry(C)
    assert list(np.argsort(jod)) == list(np.argsort(bt)) == list(np.argsort(s))
    # logistic and normal models agree within ~10 % on the JOD-equivalent scale
    np.testing.assert_allclose(bt[1:], jod[1:], rtol=0.15)


def test_bootstrap_intervals_bracket_the_estimate():
    rng = np.random.default_rng(1)
    s = np.array([0.0, -1.0, -2.0])
    X = np.zeros((8, 3, 3))
    for o in range(8):
        for _ in range(30):
            i, j = rng.choice(3, 2, replace=False)
            w = rng.random() < thurstone_probability(s[i] - s[j])
            X[o, i, j] += w
            X[o, j, i] += 1 - w
    b = bootstrap_observers(X, n_boot=300, seed=2)
    assert b["samples"].shape == (300, 3)
    assert np.all(b["lower"] <= b["scale"] + 1e-9) and np.all(b["scale"] <= b["upper"] + 1e-9)
    assert b["lower"][2] < b["upper"][1] or b["upper"][2] < b["upper"][1]
    b2 = bootstrap_observers(X, n_boot=300, seed=2)
    np.testing.assert_array_equal(b["lower"], b2["lower"])   # seeded


def test_population_jod_equals_truth_without_spread():
    s = [0.0, -0.7, -1.5]
    np.testing.assert_allclose(population_jod(s, 0.0), s, atol=1e-6)
    p = population_jod(s, 0.5)
    # heterogeneous noise changes the pooled scale (a mixture of Φ curves is not one Φ), not its order
    assert np.abs(p - s).max() > 0.01 and list(np.argsort(p)) == list(np.argsort(s))


# ----------------------------------------------------------------------------- designs
def test_design_validation_names_the_file(tmp_path):
    f = tmp_path / "d.json"
    f.write_text(json.dumps(_design(protocol="3afc")))
    with pytest.raises(InputError, match="d.json.*protocol"):
        load_design(f)
    f.write_text(json.dumps(_design(bogus=1)))
    with pytest.raises(InputError, match="unknown"):
        load_design(f)
    bad = _design()
    bad["materials"][0]["sources"] = [{"id": "original"}]
    with pytest.raises(InputError, match="at least two"):
        design_from_dict(bad)
    with pytest.raises(InputError, match="no such file"):
        load_design(tmp_path / "none.json")


def test_balanced_plan_is_balanced_seeded_and_per_observer():
    des = design_from_dict(_design(trials=60, catch=4, practice=2))
    tr = plan_trials(des, "A")
    assert len(tr) == 66 and [t.block for t in tr[:2]] == ["practice"] * 2
    main = [t for t in tr if t.block == "main"]
    test = [t for t in main if t.kind == "test"]
    assert len(test) == 60 and sum(t.kind == "catch-wrong" for t in main) == 4
    assert all(t.kind == "test" for t in main[:2])                   # no catch trial right at the start
    pairs = {}
    for t in test:
        pairs.setdefault(frozenset((t.left, t.right)), []).append(t.left)
    assert len(pairs) == 6 and all(len(v) == 10 for v in pairs.values())
    for k, v in pairs.items():       # each pair alternates sides: 5 times on each side
        a = sorted(k)[0]
        assert v.count(a) == 5
    assert plan_trials(des, "A") == tr                               # deterministic
    tb = plan_trials(des, "B")
    assert [(t.left, t.right) for t in tb] != [(t.left, t.right) for t in tr]
    assert observer_seed(3, "A") != observer_seed(3, "B") and observer_seed(3, "A") == observer_seed(3, "A")
    # catch trials: the original against the scrambled copy, with the right answer known
    c = next(t for t in main if t.kind == "catch-wrong")
    assert "catch-scramble" in (c.left + c.right) and getattr(c, c.correct) == "leather/original/s0"


def test_noreference_plan_pairs_original_with_each_model():
    des = design_from_dict(_design(protocol="2afc-noreference", trials=30, catch=0, practice=0))
    tr = plan_trials(des, "A")
    assert all("leather/original/s0" in (t.left, t.right) and t.reference is None for t in tr)
    assert all(getattr(t, t.correct) == "leather/original/s0" for t in tr)


# ----------------------------------------------------------------------------- stimuli
def test_stimuli_stored_by_hash_with_settings(session_file):
    with open_session(session_file) as st:
        conds = {c["id"]: c for c in st.conditions()}
        stims = {s["hash"]: s for s in st.stimuli()}
        ref = conds["leather/original/s0"]
        # 'same' (gain 0) is pixel-identical to the original: one stimulus for both
        assert conds["leather/same/s0"]["stimulus"] == ref["stimulus"]
        assert len(stims) == 4      # original, blur, noise, catch
        px = st.stimulus_pixels(ref["stimulus"])
        assert px.shape == (32, 32, 3) and px.dtype == np.uint8
        assert stimulus_hash(px) == ref["stimulus"]
        s = stims[conds["leather/blur/s0"]["stimulus"]]["settings"]
        assert s["source"]["distortion"] == "blur" and s["scene"]["view"] == [30.0, 0.0]
        assert s["exposure_stops"] == ref["exposure_stops"]     # one exposure per group
        catch = st.stimulus_pixels(conds["leather/catch-scramble/s0"]["stimulus"])
        assert np.abs(catch.astype(int) - px).mean() > 5


def test_sample_renderer_dataset_image_interpolates(tmp_path):
    from btfstudio.core.geometry import sparse
    from btfstudio.core.store import create_dataset
    vs, ls = sparse(), sparse()
    with create_dataset(tmp_path / "d.btfd", vs, ls, 8, 8) as ds:
        for v in range(len(vs)):
            for l in range(len(ls)):
                ds.write_image(v, l, np.full((8, 8, 3), v * 100 + l, np.float32))
    from btfstudio.core.store import open_dataset
    ds = open_dataset(tmp_path / "d.btfd")
    tv, pv = vs.angles_deg[3]
    tl, pl = ls.angles_deg[5]
    np.testing.assert_array_equal(dataset_image(ds, (tv, pv), (tl, pl)), ds.read_image(3, 5))
    mid = dataset_image(ds, (20.0, 10.0), (40.0, 100.0))
    assert np.ptp(mid) < 1e-4 and 0 < mid.mean() < 100 * len(vs)
    r = SampleRenderer()
    spec = {"material": {"id": "d", "dataset": str(tmp_path / "d.btfd")}, "source": {"id": "original", "kind": "original"},
            "scene": {"id": "s", "view": [tv, pv], "light": [tl, pl], "size": 4}}
    assert r(spec).shape == (4, 4, 3)
    spec["scene"]["size"] = 16
    with pytest.raises(InputError, match="at most the measured size"):
        r(spec)
    spec["scene"].update(size=None, mesh="armrest.obj")
    with pytest.raises(InputError, match="mesh"):
        r(spec)


def test_model_source_through_registry(tmp_path):
    """An LM model fitted on a tiny dataset is a session source: rendered through the model registry."""
    from btfstudio.core.geometry import Sampling, sparse
    from btfstudio.core.materials import make_material, simulate_dataset
    from btfstudio.core.models.reflectance.fitting import fit_model
    from btfstudio.core.store import open_dataset
    mat = make_material("leather", 16, seed=0)
    plan = Sampling.from_rings("p", ((0, 1), (45, 4)))
    simulate_dataset(mat, 16, plan, sparse(), tmp_path / "m.btfd", seed=0)
    with open_dataset(tmp_path / "m.btfd", "a") as ds:
        r = fit_model(ds, "lm", max_iter=10, init_sample=256)
    d = {"protocol": "2afc-reference", "trials": 4, "catch": 0, "practice": 0,
         "materials": [{"id": "m", "dataset": "m.btfd", "sources": [
             {"id": "original"}, {"id": "lm", "kind": "model", "model": str(r["path"])}]}],
         "scenes": [{"id": "s", "view": [45, 90], "light": [0, 0]}]}
    (tmp_path / "d.json").write_text(json.dumps(d))
    st = create_session(load_design(tmp_path / "d.json"), tmp_path / "s.sqlite")
    conds = {c["id"]: c for c in st.conditions()}
    a = st.stimulus_pixels(conds["m/original/s"]["stimulus"])
    b = st.stimulus_pixels(conds["m/lm/s"]["stimulus"])
    assert a.shape == b.shape == (16, 16, 3)
    assert 0 < np.abs(a.astype(int) - b).mean() < 40       # a model of it: close, not identical
    st.close()


def test_distortions_seeded():
    img = np.random.default_rng(0).random((16, 16, 3)).astype(np.float32)
    np.testing.assert_array_equal(distort(img, "noise", 0.5, 1), distort(img, "noise", 0.5, 1))
    assert np.abs(distort(img, "scramble") - img).mean() > 0.1
    np.testing.assert_array_equal(distort(img, "gain", 0.0), img)
    with pytest.raises(InputError):
        distort(img, "melt")


# ----------------------------------------------------------------------------- store
def test_store_unique_response_and_resume(session_file, tmp_path):
    st = open_session(_copy(session_file, tmp_path))
    run = SessionRunner(st, "P1")
    assert run.resumed_at.index == 0
    t0 = run.next_trial()
    run.record(t0, "left", 812.0)
    with pytest.raises(DuplicateResponse):
        run.record(t0, "right", 500.0)
    with pytest.raises(sqlite3.IntegrityError):      # the constraint itself, below our check
        with st.transaction() as con:
            con.execute("INSERT INTO responses (observer, trial, answer, rt_ms, stored_at) VALUES ('P1', 0, 'left', 1, 'x')")
    assert st.n_answered("P1") == 1
    t1 = run.next_trial()
    assert t1.index == 1
    run.record(t1, "right", 400.0)
    st.close()
    st = open_session(tmp_path / "copy.sqlite")
    run2 = SessionRunner(st, "P1")                     # resumes at the first unanswered trial
    assert run2.resumed_at.index == 2 and st.n_trials("P1") == 1 + 24 + 2
    r = st.responses("P1")
    assert [x["answer"] for x in r] == ["left", "right"] and r[0]["rt_ms"] == 812.0
    with pytest.raises(InputError):
        run2.record(run2.next_trial(), "up", 1.0)
    st.close()


def test_open_rejects_other_files(tmp_path):
    (tmp_path / "x.sqlite").write_bytes(b"not a database at all" * 10)
    with pytest.raises(InputError, match="x.sqlite"):
        open_session(tmp_path / "x.sqlite")
    con = sqlite3.connect(tmp_path / "y.sqlite")
    con.execute("CREATE TABLE t (a)")
    con.close()
    with pytest.raises(InputError, match="without the tables"):
        open_session(tmp_path / "y.sqlite")
    with pytest.raises(InputError, match="existing file"):
        create_session(design_from_dict(_design()), tmp_path / "y.sqlite")


def test_failed_creation_leaves_nothing(tmp_path):
    d = _design()
    d["materials"][0]["sources"].append({"id": "bad", "kind": "model", "model": str(tmp_path / "nomodel")})
    with pytest.raises(InputError, match="meta.json"):
        create_session(design_from_dict(d), tmp_path / "s.sqlite")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- simulation and analysis
def _population(n=8, random=1, seed=0, **kw):
    return observers_from_dict({"seed": seed, "true_jod": TRUE, "thurstone": n, "random": random, **kw})


def test_simulated_session_recovers_order_and_flags_random(session_file, tmp_path):
    st = open_session(_copy(session_file, tmp_path))
    res = simulate_session(st, _population(10, 1))
    assert res["responses"] == 11 * 27
    a = analyse(st, AnalysisOptions(bootstrap=200))
    obs = {o["id"]: o for o in a["observers"]}
    assert obs["sim-random01"]["flagged"] and "sim-random01" in a["excluded"]
    assert sum(o["flagged"] for k, o in obs.items() if k != "sim-random01") <= 1
    c = {x["source"]: x for x in a["groups"][0]["conditions"]}
    assert c["original"]["jod"] == 0
    assert c["blur"]["jod"] < c["noise"]["jod"] < -0.2 and abs(c["same"]["jod"]) < 0.6
    for x in c.values():
        assert x["lower"] <= x["jod"] <= x["upper"]
        assert x["win_lower"] <= x["win_rate"] <= x["win_upper"]
    assert c["blur"]["upper"] < c["noise"]["lower"] or c["blur"]["jod"] < c["noise"]["jod"]
    # numbers beside people: the blur has the lowest texture similarity; 'same' is identical
    assert c["same"]["mae"] == 0 and c["same"]["texsim"] == pytest.approx(1.0)
    assert a["groups"][0]["spearman_jod_bt"] > 0.7
    # the simulation resumes where it stopped: nothing more to answer, nothing stored twice
    again = simulate_session(st, _population(10, 1))
    assert again["responses"] == res["responses"]
    st.close()


def test_agreement_separates_random_from_thurstone():
    rng = np.random.default_rng(4)
    s = np.array([0.0, -0.6, -1.2, -2.0])
    X = np.zeros((11, 4, 4))
    for o in range(11):
        for _ in range(60):
            i, j = rng.choice(4, 2, replace=False)
            p = 0.5 if o == 10 else thurstone_probability(s[i] - s[j])
            w = rng.random() < p
            X[o, i, j] += w
            X[o, j, i] += 1 - w
    a = agreement(X)
    rate = a["agree"] / a["informative"]
    assert rate[10] < 0.6 < rate[:10].min() - 0.02 or rate[10] < rate[:10].min()
    assert a["expected"][10] / a["informative"][10] > 0.65


def test_noreference_indistinguishable_verdicts(tmp_path):
    d = _design(protocol="2afc-noreference", trials=20, catch=2, practice=0)
    st = create_session(design_from_dict(d), tmp_path / "n.sqlite")
    simulate_session(st, _population(20, 0))
    a = analyse(st, AnalysisOptions(bootstrap=100))
    c = {x["source"]: x for x in a["groups"][0]["conditions"]}
    assert c["same"]["verdict"] == "indistinguishable" and c["same"]["correct_upper"] < 0.75
    assert c["blur"]["verdict"] == "distinguishable" and c["blur"]["correct_lower"] > 0.75
    assert 0.5 < c["noise"]["correct_rate"] < 0.85
    assert "verdict" not in c["original"]
    st.close()


def test_rating_protocol_mos(tmp_path):
    st = create_session(design_from_dict(_design(protocol="rating", trials=20, catch=2, practice=1)),
                        tmp_path / "r.sqlite")
    simulate_session(st, _population(8, 1))
    a = analyse(st, AnalysisOptions(bootstrap=100))
    c = {x["source"]: x for x in a["groups"][0]["conditions"]}
    assert c["blur"]["mos"] < c["noise"]["mos"] < c["original"]["mos"]
    assert all(x["lower"] <= x["mos"] <= x["upper"] for x in c.values())
    assert {o["id"]: o for o in a["observers"]}["sim-random01"]["flagged"]
    st.close()


def test_asap_plans_batches_and_prefers_informative_pairs(tmp_path):
    from btfstudio.core.sessions.active import select_pairs
    d = _design(pairs="asap", trials=20, catch=2, practice=1, asap_batch=4)
    st = create_session(design_from_dict(d), tmp_path / "a.sqlite")
    run = SessionRunner(st, "A")
    assert st.n_trials("A") == 1                        # practice only, until answers arrive
    simulate_session(st, _population(3, 0))
    assert st.n_trials("sim01") == 1 + 22 and st.n_answered() == 3 * 23
    main = [t for t in st.trials("sim01") if t.block == "main"]
    assert sum(t.kind == "catch-wrong" for t in main) == 2
    assert len({frozenset((t.left, t.right)) for t in main if t.kind == "test"}) >= 4
    # after many answers, the selection avoids the pair everyone already agrees on (original vs blur)
    des = st.design
    resp = st.responses()
    picks = select_pairs(des, resp * 5, 6, seed=0)
    assert all({a, b} != {"leather/original/s0", "leather/blur/s0"} for _, a, b in picks)
    assert run.next_trial().block == "practice" and st.n_trials("A") == 1
    st.close()


def test_live_rendering_logs_frame_time(tmp_path):
    st = create_session(design_from_dict(_design(render="live", trials=3, catch=0, practice=0)), tmp_path / "l.sqlite")
    assert len(st.stimuli()) == 1                       # only the reference, which fixes the exposure
    run = SessionRunner(st, "L")
    t = run.next_trial()
    s = run.stimuli(t)
    assert s["frame_ms"] > 0 and s["left"].shape == (32, 32, 3)
    run.record(t, "left", 500.0, frame_ms=s["frame_ms"])
    assert st.responses()[0]["frame_ms"] == s["frame_ms"]
    assert len(st.stimuli()) >= 2
    st.close()
