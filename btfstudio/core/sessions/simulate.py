"""Simulated observers, for tests, benches and the demo.

* ``thurstone``: Thurstone Case V with a per-observer noise. Each condition has a true scale value in
  JOD; an observer with noise factor ``noise`` prefers a over b with probability
  Φ((s_a − s_b)/(σ·noise)) (σ: 1 JOD = 75 %, :data:`.scaling.SIGMA_JOD`); without a reference the
  "real" one is the higher-scaled (the original at 0 against a model below it); a rating is
  round(5 + s·``rating_slope`` + N(0, (noise·``rating_sd``)²)) clipped to 1…5. ``lapse`` is the rate
  of answers given at random regardless.
* ``random``: every answer at random (the inattentive observer that screening must flag).

An observers file (``--simulate OBSERVERS.json``)::

    {"seed": 0, "true_jod": {"original": 0, "plm": -0.6, "car2d": -1.5}, "catch_jod": -6,
     "observers": [{"id": "sim01", "model": "thurstone", "noise": 1.2}, {"id": "rnd", "model": "random"}]}

or, instead of the list, ``"thurstone": 20, "noise_spread": 0.3, "random": 1`` (noise factors drawn
log-normally from the seed). ``true_jod`` keys are condition ids (``material/source/scene``) or source
ids; catch stimuli take ``catch_jod``. Each answer is drawn from (observer seed, trial index), so an
interrupted and resumed simulation gives the same answers as an uninterrupted one.

Because observers differ in noise, the population's preference is the mean of their Φ curves, not
exactly Case V: :func:`population_jod` is the scale a fit to infinitely many observers of the
population converges to (the truth a coverage test compares with).
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .scaling import thurstone_fit, thurstone_probability

__all__ = ["SimulatedObserver", "ObserverPopulation", "load_observers", "observers_from_dict", "population_jod",
           "MODELS"]

MODELS = ("thurstone", "random")


@dataclass
class SimulatedObserver:
    id: str
    model: str = "thurstone"
    noise: float = 1.0
    lapse: float = 0.0
    seed: int = 0
    rating_slope: float = 1.0
    rating_sd: float = 0.6

    def to_dict(self) -> dict:
        return asdict(self)

    def answer(self, trial, value, rng: np.random.Generator) -> tuple[str, float]:
        """(answer, response time in ms) to a :class:`~.design.Trial`; ``value(condition id)`` is its JOD."""
        random = self.model == "random" or (self.lapse > 0 and rng.random() < self.lapse)
        if trial.right is None:                       # rating
            if random:
                r = int(rng.integers(1, 6))
                diff = 0.0
            else:
                s = value(trial.left)
                r = int(np.clip(np.round(5 + s * self.rating_slope + rng.normal(0, self.noise * self.rating_sd)), 1, 5))
                diff = s
            return str(r), self._rt(diff, rng, random)
        diff = 0.0 if trial.left == trial.right else value(trial.left) - value(trial.right)
        p_left = 0.5 if random else float(thurstone_probability(diff, self.noise))
        ans = "left" if rng.random() < p_left else "right"
        return ans, self._rt(diff, rng, random)

    def _rt(self, diff, rng, random) -> float:
        if random:
            return float(np.exp(rng.normal(np.log(450.0), 0.25)))
        base = 700.0 + 900.0 * np.exp(-abs(diff))       # hard trials take longer
        return float(np.exp(rng.normal(np.log(base), 0.3)))


@dataclass
class ObserverPopulation:
    observers: list
    true_jod: dict
    catch_jod: float = -6.0
    seed: int = 0

    def value_function(self, conditions: dict):
        """cond id -> JOD for a session's conditions ({id: {"source", "role"}})."""
        def value(cid):
            if cid in self.true_jod:
                return float(self.true_jod[cid])
            c = conditions.get(cid)
            if c is None:
                raise InputError("simulated observers", f"a true JOD for condition {cid!r}", "an unknown condition")
            if c["role"] == "catch":
                return float(self.catch_jod)
            if c["source"] in self.true_jod:
                return float(self.true_jod[c["source"]])
            raise InputError("simulated observers' true_jod", f"a value for condition {cid!r} or source "
                             f"{c['source']!r}", f"keys {sorted(self.true_jod)}")
        return value

    def to_dict(self) -> dict:
        return {"seed": self.seed, "true_jod": self.true_jod, "catch_jod": self.catch_jod,
                "observers": [o.to_dict() for o in self.observers]}


def observers_from_dict(d: dict, source: str = "observers") -> ObserverPopulation:
    if not isinstance(d, dict):
        raise InputError(source, "a JSON object", type(d).__name__)
    seed = int(d.get("seed", 0))
    tj = d.get("true_jod")
    if not isinstance(tj, dict) or not tj:
        raise InputError(source, "'true_jod': {condition or source id: JOD}", repr(tj))
    try:
        tj = {str(k): float(v) for k, v in tj.items()}
    except (TypeError, ValueError):
        raise InputError(source, "numeric true_jod values", repr(d.get("true_jod"))) from None
    obs = []
    if "observers" in d:
        if not isinstance(d["observers"], list) or not d["observers"]:
            raise InputError(source, "'observers': a non-empty list", repr(d["observers"]))
        for k, o in enumerate(d["observers"]):
            if not isinstance(o, dict) or "id" not in o:
                raise InputError(source, f"observer {k}: an object with an 'id'", repr(o))
            if o.get("model", "thurstone") not in MODELS:
                raise InputError(source, f"observer {o['id']}: model one of {MODELS}", repr(o.get("model")))
            kw = {f: o[f] for f in ("model", "noise", "lapse", "rating_slope", "rating_sd") if f in o}
            obs.append(SimulatedObserver(str(o["id"]), seed=int(o.get("seed", _seed(seed, k))), **kw))
    else:
        n_t = int(d.get("thurstone", 0))
        n_r = int(d.get("random", 0))
        if n_t + n_r <= 0:
            raise InputError(source, "'observers' or counts 'thurstone'/'random'", "neither")
        spread = float(d.get("noise_spread", 0.3))
        rng = np.random.default_rng([seed, 7])
        prefix = str(d.get("prefix", "sim"))
        for k in range(n_t):
            obs.append(SimulatedObserver(f"{prefix}{k + 1:02d}", "thurstone", float(np.exp(rng.normal(0, spread))),
                                         float(d.get("lapse", 0.0)), _seed(seed, k)))
        for k in range(n_r):
            obs.append(SimulatedObserver(f"{prefix}-random{k + 1:02d}", "random", 1.0, 0.0, _seed(seed, 1000 + k)))
    ids = [o.id for o in obs]
    if len(set(ids)) != len(ids):
        raise InputError(source, "unique observer ids", str(ids))
    return ObserverPopulation(obs, tj, float(d.get("catch_jod", -6.0)), seed)


def _seed(seed, k):
    return int(np.random.default_rng([int(seed), int(k), 11]).integers(0, 2 ** 62))


def load_observers(path) -> ObserverPopulation:
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, "a simulated-observers JSON file", "no such file") from None
    except (OSError, ValueError) as exc:
        raise InputError(path, "a simulated-observers JSON file", f"unreadable ({exc})") from None
    return observers_from_dict(d, str(path))


def population_jod(true_scale, noise_spread: float = 0.3, anchor: int = 0, pairs=None, n_nodes: int = 41):
    """The JOD scale of the whole observer population: the Thurstone fit to the expected counts of
    observers whose noise factors are log-normal(0, ``noise_spread``) (Gauss–Hermite quadrature), over
    ``pairs`` (default all pairs, equally often). Equal to ``true_scale`` when the spread is 0."""
    s = np.asarray(true_scale, float)
    n = s.size
    x, w = np.polynomial.hermite_e.hermegauss(n_nodes)
    w = w / w.sum()
    noise = np.exp(noise_spread * x)
    D = s[:, None] - s[None, :]
    P = np.tensordot(w, thurstone_probability(D[None], noise[:, None, None]), axes=(0, 0))
    mask = np.zeros((n, n))
    if pairs is None:
        mask[:] = 1.0
    else:
        for i, j in pairs:
            mask[i, j] = mask[j, i] = 1.0
    np.fill_diagonal(mask, 0.0)
    return thurstone_fit(P * mask * 1e6, anchor, prior_sd=0)
