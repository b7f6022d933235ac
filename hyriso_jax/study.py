"""The reproduction study (``experiments/reproduction_study.py``): verdicts on paired per-sample
metric tables, and the scenario variants of its ablations.

Verdicts.  ``hyriso_jax.paper`` fixes the rules for the eight nominal runs.  Here every rule is
split into conditions that hold or not *per sample*, and a claim is judged on the fraction f_k of
samples on which its condition k holds (a sample counts against a condition when any run it
needs failed, i.e. status ≠ 0 or an undefined metric):

* reproduced — every f_k ≥ 0.9 (``HOLDS``);
* not reproduced — every f_k < 0.5 (``FAILS``);
* partly — anything between.

Each claim also records the same rule applied to every condition alone (``condition_verdicts``):
a merged "partly" can hide a condition that fails on every plant.

With one sample (the nominal plant) f_k ∈ {0, 1} and the verdicts are exactly those of
:func:`hyriso_jax.paper.judge_claims` (tested).  The conditions:

(a) r = RMS after 4 s robust / adaptive:  r ∈ [1/2, 2];  r ∈ [1/4, 4].
(b) degradation g = RMS after 4 s with / without F (same plant):  g_robust ≤ 2;  g_adaptive ≥ 2;
    robust below adaptive with F.
(c) per controller: collides without the subtask;  no avoidance point within r with it (the
    three-point ``collided``);  no point of the whole robot within r with it (``body_collided``,
    the claim's own words; reported as not computed, and left out of the verdict, for tables
    from before the metric existed).

A metric table is ``{controller: {metric: (N,) array}}`` with at least ``status`` and the metrics
a rule uses; tables that are compared hold the same samples in the same order.

Scenario families.  Every variant of an ablation that changes only numbers is a pytree leaf
change of one scenario, so a whole family runs on one compiled program.  The paper's loop is the
neutral value of each switch: the tip force is a :class:`~hyriso_jax.disturbances.StepForce`
with F = 0 when undisturbed, the null-space centring term has weight 0, the adaptive law carries
Â = 1 (Θ̂̇ = −Γ Y₂ᵀ (1 ⊙ s) is eq. (8) to the last bit), and the obstacle subtask of the
line-segment runs has weight 0 when it is "off".  tests/test_study.py checks that each neutral
variant reproduces the configured paper run and that each switch changes the trajectory.
Static switches (eq. 3 feed-forward, disturbance entry) cost one compile each.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .controllers import AbstractController, AdaptiveController, RobustController
from .disturbances import ENTRIES, StepForce
from .paper import VERDICTS
from .runner import RunConfig
from .simulation import Scenario
from .subtasks import JointCentring, ObstacleAvoidance

HOLDS, FAILS = 0.9, 0.5
KEY = "rms_error_after_transient"

Table = Mapping[str, Mapping[str, np.ndarray]]


# --- verdicts ----------------------------------------------------------------------------------


def verdict(fractions: Sequence[float], holds: float = HOLDS, fails: float = FAILS) -> str:
    """reproduced if every fraction ≥ ``holds``, not reproduced if every one < ``fails``, else
    partly (see the module docstring)."""
    f = np.asarray(fractions, dtype=float)
    if f.size == 0 or not np.all(np.isfinite(f)):
        raise ValueError(f"verdict: need finite fractions, got {f.tolist()}")
    if np.all(f >= holds):
        return VERDICTS[0]
    if np.all(f < fails):
        return VERDICTS[2]
    return VERDICTS[1]


def _ok(t: Mapping[str, np.ndarray], *metrics: str) -> np.ndarray:
    """(N,) bool: the run succeeded and every named metric is finite."""
    ok = np.asarray(t["status"]) == 0
    for m in metrics:
        ok &= np.isfinite(np.asarray(t[m], dtype=float))
    return ok


def _n(table: Table) -> int:
    sizes = {np.asarray(m["status"]).shape[0] for m in table.values()}
    if len(sizes) != 1:
        raise ValueError(f"metric table: controllers hold different numbers of samples {sorted(sizes)}")
    return sizes.pop()


def _frac(x: np.ndarray) -> float:
    return float(np.mean(x)) if x.size else float("nan")


def _median(x) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else float("nan")


def paired_comparison(a: np.ndarray, b: np.ndarray, ok: np.ndarray) -> dict:
    """Paired statistics of a metric under two variants on the samples where ``ok``: n, medians,
    the median of the per-sample difference a − b, the median ratio a / b, the fraction a < b."""
    a, b, ok = (np.asarray(x) for x in (a, b, ok))
    xa, xb = a[ok].astype(float), b[ok].astype(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = xa / xb
    return {"n": int(ok.sum()), "median_a": _median(xa), "median_b": _median(xb),
            "median_difference": _median(xa - xb), "median_ratio": _median(ratio),
            "fraction_a_better": _frac(xa < xb)}


def _rates(t: Mapping[str, np.ndarray]) -> dict:
    st = np.asarray(t["status"])
    out = {"failure_rate": _frac(st != 0)}
    if "collided" in t:
        out["collision_rate"] = _frac(np.asarray(t["collided"], bool))
    return out


def _claim(key, statement, conditions: dict[str, np.ndarray | None], evidence: dict, text: str) -> dict:
    """The claim's record: ``conditions`` the fraction f_k per condition, ``condition_verdicts``
    the rule applied to each condition alone (``verdict([f_k])``), ``verdict`` the merged one.
    A condition given as None could not be computed (its metric is missing): its fraction is NaN,
    it is listed under ``not_computed``, has no verdict of its own, and the merged verdict is
    taken on the others."""
    fr = {k: (float("nan") if v is None else _frac(v)) for k, v in conditions.items()}
    missing = [k for k, v in conditions.items() if v is None]
    return {"key": key, "statement": statement, "verdict": verdict([v for k, v in fr.items() if k not in missing]),
            "conditions": fr, "condition_verdicts": {k: verdict([f]) for k, f in fr.items() if k not in missing},
            "not_computed": missing, "evidence": evidence, "text": text}


def _has(t: Mapping[str, np.ndarray], metric: str) -> bool:
    """Whether every sample of ``t`` holds ``metric`` (False for a table from before it existed,
    or one whose missing samples :func:`hyriso_jax.sweep.load_results` filled with NaN)."""
    return metric in t and bool(np.all(np.isfinite(np.asarray(t[metric], dtype=float))))


def judge_a(t: Table) -> dict:
    """Claim (a) on one table with controllers ``adaptive`` and ``robust`` (no disturbance)."""
    _n(t)
    a, r = t["adaptive"], t["robust"]
    ok = _ok(a, KEY) & _ok(r, KEY)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(ok, np.asarray(r[KEY], float) / np.asarray(a[KEY], float), np.nan)
    cond = {"ratio in [1/2, 2]": ok & (ratio >= 0.5) & (ratio <= 2.0),
            "ratio in [1/4, 4]": ok & (ratio >= 0.25) & (ratio <= 4.0)}
    pc = paired_comparison(r[KEY], a[KEY], ok)
    ev = {"paired_robust_vs_adaptive": pc, "adaptive": _rates(a), "robust": _rates(r), "n": int(ok.size)}
    text = (f"RMS after 4 s: median adaptive {pc['median_b']:.4g} m, robust {pc['median_a']:.4g} m; median ratio "
            f"robust/adaptive {pc['median_ratio']:.3g}; robust better on {pc['fraction_a_better']:.0%} of {pc['n']}; "
            f"failures adaptive {ev['adaptive']['failure_rate']:.1%}, robust {ev['robust']['failure_rate']:.1%}")
    return _claim("a", "without disturbance the adaptive and robust controllers perform comparably", cond, ev, text)


def degradation(undisturbed: Mapping[str, np.ndarray], disturbed: Mapping[str, np.ndarray]) -> np.ndarray:
    """(N,) RMS after 4 s with / without the force, per sample (NaN where either run failed)."""
    ok = _ok(undisturbed, KEY) & _ok(disturbed, KEY)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.asarray(disturbed[KEY], float) / np.asarray(undisturbed[KEY], float)
    return np.where(ok, g, np.nan)


def judge_b(undisturbed: Table, disturbed: Table) -> dict:
    """Claim (b) from the undisturbed and disturbed tables of the same samples."""
    if _n(undisturbed) != _n(disturbed):
        raise ValueError("claim (b): the undisturbed and disturbed tables hold different samples")
    g_r = degradation(undisturbed["robust"], disturbed["robust"])
    g_a = degradation(undisturbed["adaptive"], disturbed["adaptive"])
    dr, da = disturbed["robust"], disturbed["adaptive"]
    ok_d = _ok(dr, KEY) & _ok(da, KEY)
    cond = {"robust degrades <= 2x": np.isfinite(g_r) & (g_r <= 2.0),
            "adaptive degrades >= 2x": np.isfinite(g_a) & (g_a >= 2.0),
            "robust below adaptive with F": ok_d & (np.asarray(dr[KEY], float) < np.asarray(da[KEY], float))}
    pc = paired_comparison(dr[KEY], da[KEY], ok_d)
    ev = {"median_degradation_robust": _median(g_r), "median_degradation_adaptive": _median(g_a),
          "p90_degradation_robust": float(np.nanpercentile(g_r, 90)) if np.isfinite(g_r).any() else float("nan"),
          "paired_disturbed_robust_vs_adaptive": pc,
          "adaptive": _rates(da), "robust": _rates(dr), "n": int(ok_d.size)}
    text = (f"median degradation robust {ev['median_degradation_robust']:.3g}x, adaptive "
            f"{ev['median_degradation_adaptive']:.3g}x; with F: median robust {pc['median_a']:.4g} m vs adaptive "
            f"{pc['median_b']:.4g} m, robust better on {pc['fraction_a_better']:.0%} of {pc['n']}; failures with F "
            f"adaptive {ev['adaptive']['failure_rate']:.1%}, robust {ev['robust']['failure_rate']:.1%}")
    return _claim("b", "with the tip disturbance the robust controller keeps tracking while the adaptive one degrades",
                  cond, ev, text)


def judge_c(without: Table, with_: Table, r: float) -> dict:
    """Claim (c) from the tables without and with the avoidance subtask (same samples); ``r`` is
    the safe distance (for the evidence only: ``collided`` already uses it)."""
    if _n(without) != _n(with_):
        raise ValueError("claim (c): the tables without and with the subtask hold different samples")
    cond, ev, parts = {}, {"r": float(r)}, []
    for c in ("adaptive", "robust"):
        off, on = without[c], with_[c]
        body = _has(on, "body_collided")
        cond[f"{c} collides without subtask"] = _ok(off) & np.asarray(off["collided"], bool)
        cond[f"{c} clear of r with subtask"] = _ok(on) & ~np.asarray(on["collided"], bool)
        cond[f"{c} whole body clear of r with subtask"] = (
            _ok(on) & ~np.asarray(on["body_collided"], float).astype(bool) if body else None)
        ev[c] = {"collision_rate_without": _frac(np.asarray(off["collided"], bool)),
                 "collision_rate_with": _frac(np.asarray(on["collided"], bool)),
                 "failure_rate_without": _frac(np.asarray(off["status"]) != 0),
                 "failure_rate_with": _frac(np.asarray(on["status"]) != 0),
                 "median_min_distance_without": _median(off["min_obstacle_distance"]),
                 "median_min_distance_with": _median(on["min_obstacle_distance"]),
                 "min_min_distance_with": float(np.nanmin(np.asarray(on["min_obstacle_distance"], float)))}
        e = ev[c]
        text = (f"{c}: collisions {e['collision_rate_without']:.0%} without / {e['collision_rate_with']:.0%} with "
                f"the subtask (median min distance {e['median_min_distance_without']:.3g} / "
                f"{e['median_min_distance_with']:.3g} m, r = {r:g}; failures {e['failure_rate_without']:.0%} / "
                f"{e['failure_rate_with']:.0%})")
        if body:
            e["body_collision_rate_with"] = _frac(np.asarray(on["body_collided"], float).astype(bool))
            e["median_min_body_distance_with"] = _median(on["min_body_distance"])
            e["min_min_body_distance_with"] = float(np.nanmin(np.asarray(on["min_body_distance"], float)))
            text += (f", whole body: collisions {e['body_collision_rate_with']:.0%} with the subtask (median min "
                     f"distance {e['median_min_body_distance_with']:.3g} m, least {e['min_min_body_distance_with']:.3g} m)")
        else:
            text += ", whole body: not computed (results from before min_body_distance)"
        if _has(off, "body_collided"):
            e["body_collision_rate_without"] = _frac(np.asarray(off["body_collided"], float).astype(bool))
            e["median_min_body_distance_without"] = _median(off["min_body_distance"])
        parts.append(text)
    ev["n"] = _n(without)
    return _claim("c", "without the subtask the robot collides with the obstacles; with it no point comes within r",
                  cond, ev, "; ".join(parts))


def nominal_table(metrics: Mapping[str, Mapping[str, float]], runs: Mapping[str, str]) -> Table:
    """``{controller: {metric: (1,) array}}`` from per-run scalar metrics; ``runs`` maps each
    controller to its run name in ``metrics``."""
    return {c: {k: np.asarray([v]) for k, v in metrics[name].items() if np.ndim(v) == 0 and not isinstance(v, str)}
            for c, name in runs.items()}


def table_from_results(flat: Mapping[str, np.ndarray], controllers: Sequence[str]) -> dict:
    """``{controller: {metric: (N,) array}}`` from a sweep's flat results (``"name/metric"`` keys,
    :func:`hyriso_jax.sweep.load_results`)."""
    out = {}
    for c in controllers:
        m = {k.split("/", 1)[1]: np.asarray(v) for k, v in flat.items() if k.startswith(f"{c}/")}
        if "status" not in m:
            raise ValueError(f"results: no metrics for controller {c!r}")
        out[c] = m
    return out


def near_singular_summary(t: Mapping[str, np.ndarray], threshold: float = 1e-3, low: float = 0.05) -> dict:
    """How often the free null-space motion drives J towards singularity.

    ``fraction``: plants with σ_min(J) < ``threshold`` on the saved grid, and when (quantiles of
    the first such time, ``t_near_singular``).  A run that diverges stops at its terminal event
    (``runaway``: ‖q̇‖ > qd_stop, or ``singular_jacobian``: σ_min < sigma_stop) between two saved
    points, so its grid minimum can stay above ``threshold``: ``failed_low_sigma_rate`` counts the
    failed runs whose σ_min had already fallen below ``low`` (``t_fail_*``: their stop times), and
    ``drift_rate`` is the union of both (plants that got near-singular or diverged on the way)."""
    smin = np.asarray(t["min_singular_value_J"], float)
    status = np.asarray(t["status"])
    hit = smin < threshold
    when = np.asarray(t.get("t_near_singular", np.full(smin.shape, np.nan)), float)[hit]
    when = when[np.isfinite(when)]
    failed_low = (status != 0) & (smin < low)
    t_end = np.asarray(t.get("t_end", np.full(smin.shape, np.nan)), float)[failed_low]
    q = (lambda x, p: float(np.percentile(x, p)) if x.size else float("nan"))  # noqa: E731
    return {"n": int(smin.size), "fraction": _frac(hit), "singular_stop_rate": _frac(status == 2),
            "runaway_rate": _frac(status == 3), "failed_low_sigma_rate": _frac(failed_low),
            "drift_rate": _frac(hit | failed_low),
            "t_first_p10": q(when, 10), "t_first_median": q(when, 50), "t_first_p90": q(when, 90),
            "t_fail_median": q(t_end, 50), "t_fail_p10": q(t_end, 10), "t_fail_p90": q(t_end, 90),
            "median_min_sigma": _median(smin)}


# --- scenario families and their switches ------------------------------------------------------


def _replace_subtask_weight(sc: Scenario, cls, weight) -> Scenario:
    """``sc`` with the weight of every subtask of type ``cls`` set to ``weight`` (a leaf)."""
    if not any(isinstance(s, cls) for s in sc.subtasks):
        raise ValueError(f"scenario has no {cls.__name__} subtask to re-weight")
    # 0·w + weight keeps the leaf's dtype and weak type (a change of either would recompile)
    subs = tuple(eqx.tree_at(lambda s: s.weight, s, 0.0 * s.weight + float(weight))
                 if isinstance(s, cls) else s for s in sc.subtasks)
    return dataclasses.replace(sc, subtasks=subs)


def circle_family(runs: Mapping[str, RunConfig], centring_weight: float = 0.0) -> Scenario:
    """The circle scenario of Sec. V-B-1 with every switch of the study as a leaf: the tip force
    of the disturbed runs with F = 0 (undisturbed; set it with :func:`with_force`) and a
    joint-centring term about q(0) with weight ``centring_weight`` (0: ψ = 0, the paper)."""
    sc = runs["circle_adaptive"].scenario
    d = runs["circle_adaptive_disturbed"].scenario.disturbance
    if not isinstance(d, StepForce):
        raise ValueError("circle_adaptive_disturbed: expected a step force")
    if sc.subtasks:
        raise ValueError("circle_adaptive: expected no subtask (the paper's circle runs use ψ = 0)")
    return dataclasses.replace(sc, disturbance=StepForce(0.0 * d.force, d.onset, entry=d.entry),
                               subtasks=(JointCentring(sc.q0, centring_weight),))


def paper_force(runs: Mapping[str, RunConfig]):
    """F of the paper's disturbed circle runs, ``(2,)``."""
    return runs["circle_adaptive_disturbed"].scenario.disturbance.force


def with_force(sc: Scenario, force, onset=None) -> Scenario:
    """The tip force magnitude (and optionally onset) of a family scenario (leaves)."""
    d = sc.disturbance
    sc = eqx.tree_at(lambda s: s.disturbance.force, sc, jnp.asarray(force, d.force.dtype))
    if onset is not None:
        sc = eqx.tree_at(lambda s: s.disturbance.onset, sc, jnp.asarray(float(onset), d.onset.dtype))
    return sc


def with_entry(sc: Scenario, entry: str) -> Scenario:
    """Where F enters: ``"physical"`` (+JᵀF in eq. 1) or ``"scaled"`` (eq. 2).  Static."""
    if entry not in ENTRIES:
        raise ValueError(f"entry: unknown {entry!r}; allowed: {list(ENTRIES)}")
    d = sc.disturbance
    return dataclasses.replace(sc, disturbance=StepForce(d.force, d.onset, entry=entry))


def with_centring(sc: Scenario, weight: float) -> Scenario:
    """The weight w of the joint-centring null-space term ½ w ‖q − q(0)‖² (a leaf)."""
    return _replace_subtask_weight(sc, JointCentring, weight)


def lines_family(runs: Mapping[str, RunConfig], obstacle_subtask: bool = True, centring_weight: float = 0.0) -> Scenario:
    """The line-segment scenario of Sec. V-B-2: the avoidance subtask of
    ``lines_adaptive_subtask`` (weight as configured, or 0 when ``obstacle_subtask`` is False:
    ψ = 0 as in ``lines_adaptive``) and a joint-centring term (weight ``centring_weight``)."""
    sc = runs["lines_adaptive_subtask"].scenario
    obst = [s for s in sc.subtasks if isinstance(s, ObstacleAvoidance)]
    if len(obst) != 1 or len(sc.subtasks) != 1:
        raise ValueError("lines_adaptive_subtask: expected exactly one subtask, the obstacle avoidance")
    sc = dataclasses.replace(sc, subtasks=(obst[0], JointCentring(sc.q0, centring_weight)))
    return sc if obstacle_subtask else with_obstacle_subtask(sc, 0.0)


def with_obstacle_subtask(sc: Scenario, weight: float) -> Scenario:
    """The weight of the avoidance subtask (0: off; the paper's configs use 1)."""
    return _replace_subtask_weight(sc, ObstacleAvoidance, weight)


def study_controllers(robot, **overrides) -> dict[str, AbstractController]:
    """The paper's two controllers (Sec. V-A) in the study's form: the adaptive one carries
    Â = 1, which is eq. (8) exactly and lets :func:`with_adaptation_gains` vary Â as a leaf.
    ``overrides`` apply to both (e.g. ``feedforward=False``)."""
    return {"adaptive": AdaptiveController(robot, adaptation_gains=1.0, **overrides),
            "robust": RobustController(robot, **overrides)}


def with_adaptation_gains(ctrl: AdaptiveController, gains) -> AbstractController:
    """Θ̂̇ = −Γ Y₂ᵀ Â s with Â = diag(``gains``) (ones: eq. 8 as printed)."""
    if ctrl.adaptation_gains is None:
        raise ValueError("controller: built without adaptation_gains (use study_controllers)")
    g = jnp.broadcast_to(jnp.asarray(gains, ctrl.adaptation_gains.dtype), ctrl.adaptation_gains.shape)
    return eqx.tree_at(lambda c: c.adaptation_gains, ctrl, g)


def with_feedforward(ctrl: AbstractController, on: bool) -> AbstractController:
    """Ẋ_d in v (True, under which eq. 4 holds) or eq. (3) as printed (False).  A static field: a
    copy with the field set (controllers build through ``__init__(robot, ...)``, which
    ``dataclasses.replace`` would call without the robot)."""
    new = copy.copy(ctrl)
    object.__setattr__(new, "feedforward", bool(on))
    return new


def with_gains(ctrl: AbstractController, *, rho=None, eps=None, lam_scale=None, ks_scale=None) -> AbstractController:
    """ρ, ε (absolute) and Λ, K_s (scaled by a factor) of a controller; all leaves."""
    if rho is not None:
        ctrl = eqx.tree_at(lambda c: c.rho, ctrl, jnp.asarray(float(rho), ctrl.rho.dtype))
    if eps is not None:
        if not eps > 0:
            raise ValueError(f"eps: must be > 0, got {eps}")
        ctrl = eqx.tree_at(lambda c: c.eps, ctrl, jnp.asarray(float(eps), ctrl.eps.dtype))
    if lam_scale is not None:
        ctrl = eqx.tree_at(lambda c: c.lam, ctrl, ctrl.lam * float(lam_scale))
    if ks_scale is not None:
        ctrl = eqx.tree_at(lambda c: c.ks, ctrl, ctrl.ks * float(ks_scale))
    return ctrl
