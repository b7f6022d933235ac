"""The reproduction study of issue #6: the paper's three claims (Sec. V-B) on the nominal plant and
over Monte-Carlo sweeps, the ablations of what the paper leaves open, and a table of the
unspecified choices.  Writes ``OUT/REPORT.md``, ``OUT/results.json``, the figures ``OUT/fig_*.png``
and one resumable sweep folder per part under ``OUT/sweeps/`` (``hyriso_jax.sweep.run_sweep``:
an interrupted study loses no finished chunk; the same command resumes it).

Usage:
  python experiments/reproduction_study.py                      # N = 1000, paper horizons (long)
  python experiments/reproduction_study.py --samples 64 --out /tmp/repro
  python experiments/reproduction_study.py --quick --out /tmp/repro_quick   # CI smoke run

Every number in the report comes from the sweeps of this command; verdict rules are in
``hyriso_jax.study``.  Compile cost is kept to four batch structures (circle, circle with the
"scaled" force entry, circle without the eq. (3) feed-forward, line segments): every other switch
is a pytree leaf.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# full-mode horizons [s]: the paper states none (see the "unspecified choices" table)
HORIZONS = {"circle": 24.0, "lines": 45.0, "ablation": 12.0}
# --quick: a smoke run of every part (the verdicts are not meaningful at these horizons/sizes)
QUICK = {"circle": 5.0, "lines": 5.0, "ablation": 1.0, "onset": 2.5, "samples": 4, "chunk": 4, "n_save": 101}
SAVE_RATE = 100.0  # save points per second of the longest horizon of a family
CENTRING_WEIGHT = 1.0  # w of the null-space centring term ½ w ‖q − q(0)‖² [1/s]


@dataclasses.dataclass(frozen=True)
class Part:
    """One sweep of the study."""

    name: str
    family: str  # circle | circle_scaled | circle_ff | lines
    rel: float  # uniform relative half-width on every physical parameter and gain (0: nominal)
    samples: int
    horizon: float
    disturbed: bool = False
    obstacle_subtask: bool = False
    centring: float = 0.0
    adaptive: tuple = ("paper", ())  # (label, with_gains/… overrides as sorted items)
    robust: tuple = ("paper", ())
    purpose: str = ""
    # actuator gains set on the nominal plant and held fixed, (name, value) pairs (empty: sampled)
    gains: tuple = ()
    controllers: tuple = ("adaptive", "robust")


# the fields added after the committed N = 1000 study began: a part records them only when they
# differ from their defaults, so that the earlier parts' manifests stay what they are
_LATER_FIELDS = {"gains": (), "controllers": ("adaptive", "robust")}


def part_record(p: Part) -> dict:
    """The JSON record of a part (in each sweep's manifest and in results.json)."""
    return {k: v for k, v in dataclasses.asdict(p).items() if k not in _LATER_FIELDS or v != _LATER_FIELDS[k]}


def parse_args(argv):
    from hyriso_jax.config import SOLVERS

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("reproduction"), help="output folder (default reproduction/)")
    ap.add_argument("--quick", action="store_true", help="CI smoke run: 4 samples, short horizons (a few minutes)")
    ap.add_argument("--samples", type=int, default=None, help="plants per claim sweep (default 1000; quick 4)")
    ap.add_argument("--ablation-samples", type=int, default=None,
                    help="plants per ablation sweep (default min(samples, 200)); the first ones of the claim sweeps")
    ap.add_argument("--chunk", type=int, default=None, help="plants per compiled batch (default 64; quick 4; a multiple of the device count uses every device)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--solver", default="tsit5", choices=SOLVERS,
                    help="solver of every sweep (default tsit5, as in the committed study; 'auto' runs the robust "
                         "controller on ESDIRK5, several times faster, with results within the tolerance)")
    ap.add_argument("--circle-horizon", type=float, default=None)
    ap.add_argument("--lines-horizon", type=float, default=None)
    ap.add_argument("--ablation-horizon", type=float, default=None)
    ap.add_argument("--configs", type=Path, default=None, help="paper run configs (default configs/paper)")
    ap.add_argument("--fresh", action="store_true", help="delete OUT/sweeps first (otherwise finished chunks are reused)")
    ap.add_argument("--upgrade", action="store_true",
                    help="reuse sweep folders begun by an earlier version whose manifests record the same parts")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    q = a.quick
    a.samples = a.samples or (QUICK["samples"] if q else 1000)
    a.ablation_samples = a.ablation_samples or min(a.samples, QUICK["samples"] if q else 200)
    a.chunk = a.chunk or (QUICK["chunk"] if q else 64)
    a.horizon = {"circle": a.circle_horizon or (QUICK["circle"] if q else HORIZONS["circle"]),
                 "lines": a.lines_horizon or (QUICK["lines"] if q else HORIZONS["lines"]),
                 "ablation": a.ablation_horizon or (QUICK["ablation"] if q else HORIZONS["ablation"])}
    for k in ("samples", "ablation_samples", "chunk"):
        if getattr(a, k) < 1:
            ap.error(f"--{k.replace('_', '-')}: must be >= 1")
    if a.ablation_samples > a.samples:
        ap.error("--ablation-samples: must not exceed --samples (ablations pair with the first claim samples)")
    if any(h <= 0 for h in a.horizon.values()):
        ap.error("horizons must be > 0")
    return a


# --- the plan ----------------------------------------------------------------------------------

ADAPTIVE_VARIANTS = [("paper", ()), ("Ahat=A_nominal", (("ahat", "nominal"),)), ("lam x0.5", (("lam_scale", 0.5),)),
                     ("lam x2", (("lam_scale", 2.0),)), ("ks x0.5", (("ks_scale", 0.5),)), ("ks x2", (("ks_scale", 2.0),))]
ROBUST_VARIANTS = [("paper", ()), ("rho=0.5b", (("rho_bound", 0.5),)), ("rho=b", (("rho_bound", 1.0),)),
                   ("rho=2b", (("rho_bound", 2.0),)), ("eps=0.01", (("eps", 0.01),)), ("eps=1", (("eps", 1.0),)),
                   ("lam x0.5", (("lam_scale", 0.5),)), ("lam x2", (("lam_scale", 2.0),)),
                   ("ks x0.5", (("ks_scale", 0.5),)), ("ks x2", (("ks_scale", 2.0),))]


def build_plan(a) -> list[Part]:
    """Every sweep of the study (pure: from the parsed arguments)."""
    N, Na, H = a.samples, a.ablation_samples, a.horizon
    P = []
    for tag, rel, n in (("nominal", 0.0, 1), ("pm20", 0.2, N), ("pm50", 0.5, N)):
        P += [Part(f"{tag}_circle", "circle", rel, n, H["circle"], purpose="claim (a); claim (b) baseline"),
              Part(f"{tag}_circle_F", "circle", rel, n, H["circle"], disturbed=True, purpose="claim (b)"),
              Part(f"{tag}_lines_off", "lines", rel, n, H["lines"], purpose="claim (c) without subtask"),
              Part(f"{tag}_lines_on", "lines", rel, n, H["lines"], obstacle_subtask=True, purpose="claim (c) with subtask")]
    # gains, rho, eps, adaptation law: both controllers' variants packed pairwise into calls (same samples)
    n_calls = max(len(ADAPTIVE_VARIANTS), len(ROBUST_VARIANTS))
    for k in range(n_calls):
        av = ADAPTIVE_VARIANTS[k] if k < len(ADAPTIVE_VARIANTS) else ADAPTIVE_VARIANTS[0]
        rv = ROBUST_VARIANTS[k] if k < len(ROBUST_VARIANTS) else ROBUST_VARIANTS[0]
        P.append(Part(f"abl_gains_{k:02d}", "circle", 0.2, Na, H["ablation"], adaptive=av, robust=rv,
                      purpose=f"adaptive {av[0]}, robust {rv[0]}"))
    P += [Part("abl_pm50_paper", "circle", 0.5, Na, H["ablation"], purpose="±50 % baseline of the adaptation-law ablation"),
          Part("abl_pm50_ahat", "circle", 0.5, Na, H["ablation"], adaptive=ADAPTIVE_VARIANTS[1], robust=ROBUST_VARIANTS[3],
               purpose="±50 %: adaptive Â, robust ρ = 2b"),
          Part("abl_ff_off", "circle_ff", 0.2, Na, H["ablation"], purpose="eq. (3) as printed (no Ẋ_d)"),
          Part("abl_entry_scaled", "circle_scaled", 0.2, Na, H["circle"], disturbed=True, purpose="F enters eq. (2)"),
          Part("abl_centring_circle", "circle", 0.2, Na, H["circle"], centring=CENTRING_WEIGHT, purpose="null-space centring"),
          Part("abl_centring_lines", "lines", 0.2, Na, H["lines"], centring=CENTRING_WEIGHT,
               purpose="null-space centring (no avoidance subtask)")]
    # the adaptive failures' mechanism (Theorem 1's proof needs M₀ = A⁻¹M symmetric, i.e. a₁ = a₂):
    # the adaptive law on pm20_circle's plants with the actuator gains set (every other parameter
    # draws the same uniforms, so these are the same plants but for a₁, a₂)
    # (--quick runs the robust law too: then these parts share the circle's compiled program)
    ctrls = ("adaptive", "robust") if a.quick else ("adaptive",)
    P += [Part(name, "circle", 0.2, N, H["circle"], gains=g, controllers=ctrls, purpose=purpose)
          for name, g, purpose in GAIN_PARTS]
    return P


# (part, fixed gains, purpose): a₁ = a₂ at the paper's motor gain (as the Theorem 1 run of
# tests/test_closed_loop.py) and at its bending gain (a larger ‖Θ₀ − Θ₂‖ than the paper's), and
# the paper's unequal gains fixed (the control: A known exactly, M₀ not symmetric)
GAIN_PARTS = (("pm20_circle_equal_gains_2", (("a1", 2.0), ("a2", 2.0)),
               "failure mechanism: a₁ = a₂ = 2 (M₀ symmetric), other parameters as pm20_circle"),
              ("pm20_circle_equal_gains_0p1", (("a1", 0.1), ("a2", 0.1)),
               "failure mechanism: a₁ = a₂ = 0.1 (M₀ symmetric), other parameters as pm20_circle"),
              ("pm20_circle_paper_gains", (("a1", 2.0), ("a2", 0.1)),
               "failure mechanism, control: a₁ = 2, a₂ = 0.1 fixed (M₀ not symmetric)"))


def _controller(base, overrides, robot, bound):
    from hyriso_jax import study
    from hyriso_jax.dynamics import actuator_gains

    kw = dict(overrides)
    if kw.pop("ahat", None) == "nominal":  # Â = the nominal plant's actuator diagonal (the controller's knowledge)
        base = study.with_adaptation_gains(base, actuator_gains(robot))
    if "rho_bound" in kw:
        kw["rho"] = kw.pop("rho_bound") * bound
    return study.with_gains(base, **kw)


def sweep_config(part: Part, runs, a):
    """The :class:`~hyriso_jax.config.SweepConfig` of one part (built programmatically)."""
    import equinox as eqx
    import jax.numpy as jnp

    from hyriso_jax import study
    from hyriso_jax.config import SOLVERS
    from hyriso_jax.parameters import theta
    from hyriso_jax.runner import RunConfig
    from hyriso_jax.sweep import SweepConfig
    from hyriso_jax.uncertainty import make_uncertainty

    fam = part.family
    if fam.startswith("circle"):
        sc = study.circle_family(runs, part.centring)
        if part.disturbed:
            onset = QUICK["onset"] if a.quick else None
            sc = study.with_force(sc, study.paper_force(runs), onset)
        if fam == "circle_scaled":
            sc = study.with_entry(sc, "scaled")
        solver = runs["circle_adaptive"].solver
        h_max = max(a.horizon["circle"], a.horizon["ablation"])
    else:
        sc = study.lines_family(runs, part.obstacle_subtask, part.centring)
        solver = runs["lines_adaptive"].solver
        h_max = a.horizon["lines"]
    n_save = QUICK["n_save"] if a.quick else int(round(SAVE_RATE * h_max)) + 1
    # one n_save per family: one compile per structure; one solver for both controllers unless
    # --solver auto (the committed N = 1000 study ran both on Tsit5, with the runaway event at
    # the then default ‖q̇‖ > 1 000; both are kept, so that its sweeps stay valid)
    make = SOLVERS[a.solver]
    solver = dataclasses.replace(solver, n_save=n_save, solver=None if make is None else make(*solver.tolerances()),
                                 qd_stop=1e3)
    sc = dataclasses.replace(sc, t1=jnp.asarray(part.horizon, sc.t1.dtype))
    robot = sc.plant  # the paper's robot: the controllers' nominal knowledge in every part
    ctrls = study.study_controllers(robot, **({"feedforward": False} if fam == "circle_ff" else {}))
    bound = float(jnp.linalg.norm(ctrls["robust"].theta0 - theta(robot)))  # ‖Θ₀ − Θ₂‖ of the nominal plant
    ctrls = {"adaptive": _controller(ctrls["adaptive"], part.adaptive[1], robot, bound),
             "robust": _controller(ctrls["robust"], part.robust[1], robot, bound)}
    ctrls = {c: ctrls[c] for c in part.controllers}
    fixed = None
    if part.gains:  # the plant's gains set and not sampled; its other parameters draw the same uniforms
        sc = eqx.tree_at(lambda s: s.plant, sc, robot.replace(**dict(part.gains)))
        # zero width rather than "fixed" (the same value): the distribution codes are static, so
        # every part keeps the same ones and only the plant's gains (leaves) differ
        fixed = {name: {"dist": "uniform_rel", "rel": 0.0} for name, _ in part.gains}
    model = make_uncertainty(sc.plant, fixed, default={"dist": "uniform_rel", "rel": part.rel})
    raw = {"study": "reproduction_study", **part_record(part), "quick": a.quick, "n_save": n_save}
    run = RunConfig(part.name, sc, solver, "experiments/reproduction_study.py")
    return SweepConfig(part.name, run, ctrls, model, part.samples, a.chunk, a.seed, "experiments/reproduction_study.py", raw)


# --- analysis ----------------------------------------------------------------------------------


def _first(table, n):
    return {c: {k: v[:n] for k, v in m.items()} for c, m in table.items()}


def analyse(T: dict, a, runs, P: dict | None = None) -> dict:
    """Claims, ablations and sensitivities from the tables of every part (``T[name]``) and the
    sampled parameters of the circle parts (``P[name]``: ``(N, k)`` in the plant's
    ``parameter_names()`` order, the sweeps' ``params``)."""
    from hyriso_jax import study

    r_safe = float(np.min(np.asarray(runs["lines_adaptive"].scenario.obstacles.r)))
    Na = a.ablation_samples
    res = {"claims": {}, "ablations": {}}
    for tag in ("nominal", "pm20", "pm50"):
        res["claims"][tag] = [study.judge_a(T[f"{tag}_circle"]),
                              study.judge_b(T[f"{tag}_circle"], T[f"{tag}_circle_F"]),
                              study.judge_c(T[f"{tag}_lines_off"], T[f"{tag}_lines_on"], r_safe)]
    key = study.KEY if a.horizon["ablation"] > 4.0 else "rms_error"
    res["ablation_metric"] = key

    def variant(ctrl, label):
        for p in build_plan(a):
            if p.name.startswith("abl_gains_") and getattr(p, ctrl)[0] == label:
                return T[p.name][ctrl]
        raise KeyError((ctrl, label))

    base = {c: variant(c, "paper") for c in ("adaptive", "robust")}

    def paired(x, y, metric=key):
        ok = (np.asarray(x["status"]) == 0) & (np.asarray(y["status"]) == 0)
        return study.paired_comparison(x[metric], y[metric], ok)

    def row(x, y):
        """variant x against baseline y on the same samples."""
        return {"error": paired(x, y), "effort": paired(x, y, "effort"), "n_steps": paired(x, y, "n_steps"),
                "failure_rate": float(np.mean(np.asarray(x["status"]) != 0)),
                "baseline_failure_rate": float(np.mean(np.asarray(y["status"]) != 0)),
                "n_samples": int(np.asarray(x["status"]).size)}

    def claim_a_with(ad, ro):
        aa = {"adaptive": ad, "robust": ro}
        if key != study.KEY:  # short quick horizons: judge on the whole-run RMS instead
            aa = {c: dict(m, **{study.KEY: m[key]}) for c, m in aa.items()}
        return study.judge_a(aa)

    # eq. (3) feed-forward
    ff = T["abl_ff_off"]
    res["ablations"]["feedforward"] = {
        c: row(ff[c], base[c]) for c in ("adaptive", "robust")}
    res["ablations"]["feedforward"]["claim_a"] = {"with_feedforward": claim_a_with(base["adaptive"], base["robust"]),
                                                 "as_printed": claim_a_with(ff["adaptive"], ff["robust"])}
    # disturbance entry
    und, phys, scal = _first(T["pm20_circle"], Na), _first(T["pm20_circle_F"], Na), T["abl_entry_scaled"]
    res["ablations"]["entry"] = {c: {"error": paired(scal[c], phys[c], study.KEY),
                                     "failure_rate": float(np.mean(np.asarray(scal[c]["status"]) != 0)),
                                     "baseline_failure_rate": float(np.mean(np.asarray(phys[c]["status"]) != 0)),
                                     "n_samples": int(np.asarray(scal[c]["status"]).size)} for c in ("adaptive", "robust")}
    res["ablations"]["entry"]["claim_b"] = {"physical": study.judge_b(und, phys), "scaled": study.judge_b(und, scal)}
    # adaptation law: printed vs Â = nominal A, at ±20 % and ±50 %
    ah20, ah50, pr50 = variant("adaptive", "Ahat=A_nominal"), T["abl_pm50_ahat"]["adaptive"], T["abl_pm50_paper"]["adaptive"]
    res["ablations"]["adaptation"] = {
        "pm20": {"ahat_vs_printed": row(ah20, base["adaptive"]), "stability": _stability(base["adaptive"], ah20)},
        "pm50": {"ahat_vs_printed": row(ah50, pr50), "stability": _stability(pr50, ah50)},
        "pm50_full_horizon_printed": _stability(T["pm50_circle"]["adaptive"], None),
        "pm20_full_horizon_printed": _stability(T["pm20_circle"]["adaptive"], None)}
    # robust bound and boundary layer
    rb = {}
    for label, _ in ROBUST_VARIANTS[:6]:
        x = variant("robust", label)
        rb[label] = {"median_error": _med(x[key]), "median_effort": _med(x["effort"]), "median_steps": _med(x["n_steps"]),
                     "p90_steps": float(np.percentile(x["n_steps"], 90)), "failure_rate": float(np.mean(x["status"] != 0)),
                     "bound_holds": float(np.mean(np.asarray(x["bound_holds"], bool))),
                     "rho": _rho_of(label),
                     "median_rho_over_true_bound": _med(_rho_of(label) / np.asarray(x["theta_error_norm"], float)),
                     "n_error": int(np.isfinite(np.asarray(x[key], float)).sum()), "n_samples": int(np.asarray(x["status"]).size)}
        rb[label]["vs_paper"] = row(x, base["robust"])
    res["ablations"]["robust_bound"] = rb
    # gains
    gains = {}
    for c, variants in (("adaptive", ADAPTIVE_VARIANTS), ("robust", ROBUST_VARIANTS)):
        for label, _ in variants:
            if label.startswith(("lam", "ks")):
                gains[f"{c} {label}"] = row(variant(c, label), base[c])
    for label in ("lam x0.5", "lam x2", "ks x0.5", "ks x2"):
        gains[f"claim_a {label}"] = claim_a_with(variant("adaptive", label), variant("robust", label))
    gains["claim_a paper"] = claim_a_with(base["adaptive"], base["robust"])
    res["ablations"]["gains"] = gains
    # free null-space motion
    ns = {}
    for tag in ("pm20", "pm50"):
        for scen in ("circle", "lines_off"):
            for c in ("adaptive", "robust"):
                ns[f"{tag} {scen} {c}"] = study.near_singular_summary(T[f"{tag}_{scen}"][c])
    for scen, part in (("circle", "abl_centring_circle"), ("lines_off", "abl_centring_lines")):
        for c in ("adaptive", "robust"):
            x, y = T[part][c], _first(T[f"pm20_{scen}"], Na)[c]
            ns[f"centring {scen} {c}"] = study.near_singular_summary(x)
            ns[f"centring {scen} {c}"]["tracking_vs_none"] = paired(x, y, study.KEY)
            ns[f"none (same samples) {scen} {c}"] = study.near_singular_summary(y)
    res["ablations"]["null_space"] = ns
    # horizon sensitivity: the same samples at the ablation and at the claim horizon
    res["horizon_sensitivity"] = {c: paired(base[c], _first(T["pm20_circle"], Na)[c], key) for c in ("adaptive", "robust")}
    if P is not None:
        res["failure_mechanisms"] = failure_mechanisms(T, P, runs, res)
    res["model_checks"] = model_checks(runs)
    return res


# bins of the actuator-gain ratio a₂/a₁, relative to the paper's 0.1/2 = 0.05
RATIO_EDGES = (0.0, 0.5, 0.8, 0.9, 1.0, 1.1, 1.25, 2.0, float("inf"))


def _corr(x, y) -> float:
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def failure_mechanisms(T: dict, P: dict, runs, res: dict) -> dict:
    """The adaptive failures on the circle against the sampled actuator gains, and the sweeps and
    ablations that isolate their two mechanisms: the lost Lyapunov argument of Theorem 1 when
    a₁ ≠ a₂ (M₀ = A⁻¹M not symmetric) and the free null-space motion towards a singular J."""
    from hyriso_jax import study

    robot = runs["circle_adaptive"].scenario.plant
    names = list(robot.parameter_names())
    i1, i2 = names.index("a1"), names.index("a2")
    g = np.asarray(robot.gains, float)
    r0 = float(g[1] / g[0])
    out = {"parameter_names": names, "nominal_ratio": r0, "ratio_edges_relative": list(RATIO_EDGES), "gain_ratio": {}}
    for tag in ("pm20", "pm50"):
        x = np.asarray(P[f"{tag}_circle"], float)
        fail = np.asarray(T[f"{tag}_circle"]["adaptive"]["status"]) != 0
        ratio = x[:, i2] / x[:, i1]
        bins = []
        for lo, hi in zip(RATIO_EDGES[:-1], RATIO_EDGES[1:]):
            m = (ratio >= lo * r0) & (ratio < hi * r0)
            bins.append({"low": lo * r0, "high": hi * r0, "n": int(m.sum()), "n_failed": int(fail[m].sum()),
                         "failure_rate": _frac_or_nan(fail[m])})
        sampled = [k for k in range(len(names)) if np.ptp(x[:, k]) > 0]
        corr = {names[k]: _corr(fail, x[:, k]) for k in sampled}
        out["gain_ratio"][tag] = {
            "n": int(fail.size), "n_failed": int(fail.sum()), "failure_rate": float(fail.mean()), "bins": bins,
            "correlation": corr, "correlation_ratio": _corr(fail, ratio),
            "not_sampled": [names[k] for k in range(len(names)) if k not in sampled],
            "ratio_range": [float(ratio.min()), float(ratio.max())]}
    base, pb = T["pm20_circle"]["adaptive"], np.asarray(P["pm20_circle"], float)
    eq = {}
    for name, gains, _ in GAIN_PARTS:
        x, px = T[name]["adaptive"], np.asarray(P[name], float)
        n = px.shape[0]
        y = {k: v[:n] for k, v in base.items()}
        other = [k for k in range(len(names)) if k not in (i1, i2)]
        fail, fail_b = np.asarray(x["status"]) != 0, np.asarray(y["status"]) != 0
        ok = ~fail & ~fail_b
        eq[name] = {
            "gains": dict(gains), "n": int(n), "n_failed": int(fail.sum()), "failure_rate": float(fail.mean()),
            "baseline_n_failed": int(fail_b.sum()), "baseline_failure_rate": float(fail_b.mean()),
            "failed_in_both": int((fail & fail_b).sum()),
            # the same plants as pm20_circle's first n but for the fixed gains
            "same_plants": bool(np.array_equal(px[:, other], pb[:n][:, other])
                                and np.all(px[:, i1] == gains[0][1]) and np.all(px[:, i2] == gains[1][1])),
            "median_theta_error_norm": _med(x["theta_error_norm"]),
            "baseline_median_theta_error_norm": _med(y["theta_error_norm"]),
            "tracking_vs_sampled_gains": study.paired_comparison(x[study.KEY], y[study.KEY], ok),
            "stability": _stability(x, None)["printed"], "drift": study.near_singular_summary(x)}
    out["fixed_gains"] = eq
    ad = res["ablations"]["adaptation"]
    out["ahat"] = {t: {law: {"n": ad[t]["stability"][law]["n"], "failure_rate": ad[t]["stability"][law]["failure_rate"]}
                       for law in ("printed", "ahat")} for t in ("pm20", "pm50")}
    cen = {}
    Na = T["abl_centring_circle"]["adaptive"]["status"].shape[0]
    for c in ("adaptive", "robust"):
        xs, ys = T["abl_centring_circle"][c], _first(T["pm20_circle"], Na)[c]
        cen[c] = {"n": int(Na), "failure_rate_none": float(np.mean(np.asarray(ys["status"]) != 0)),
                  "failure_rate_centring": float(np.mean(np.asarray(xs["status"]) != 0))}
    out["centring"] = cen
    return out


def _frac_or_nan(x) -> float:
    x = np.asarray(x)
    return float(np.mean(x)) if x.size else float("nan")


def model_checks(runs) -> dict:
    """Numbers behind the rows of the unspecified-choices table: the soft masses moved from the
    chord centre (the paper's, Sec. II-A) to the arc centroid, and the tip's start under other
    angle conventions (‖Θ₀ − Θ₂‖ holds only masses, inertias, d and k over gains: no convention
    enters it)."""
    import jax
    import jax.numpy as jnp

    from hyriso_jax.dynamics import mass_matrix
    from hyriso_jax.kinematics import link_points, tip_position

    sc = runs["circle_adaptive"].scenario
    robot, q0 = sc.plant, jnp.asarray(sc.q0)
    st = robot.structure
    soft = [i for i, k in enumerate(st.kinds) if k == "soft"]
    mass = np.asarray(robot.values, float)[np.asarray(st.mass_idx)]
    nodes, weights = np.polynomial.legendre.leggauss(12)
    sig, w = 0.5 * (nodes + 1.0), 0.5 * weights

    k, ns = len(soft), sig.size

    def points(q):
        """``(2, k, 2)``: the chord centres and the arc centroids (Gauss–Legendre) of the soft links."""
        ends = link_points(robot, q, tuple(soft) * 2, jnp.asarray([0.0] * k + [1.0] * k))
        on_arc = link_points(robot, q, tuple(i for i in soft for _ in range(ns)), jnp.asarray(np.tile(sig, k)))
        return jnp.stack([0.5 * (ends[:k] + ends[k:]), jnp.einsum("s,ksd->kd", jnp.asarray(w), on_arc.reshape(k, ns, 2))])

    bend = np.array([st.bend_var[i] for i in soft])  # the bending variables θ
    rigid = np.setdiff1d(np.arange(st.n_vars), bend)
    q_straight = q0.at[bend].set(0.0)
    th = 1e-3  # the displacement arc centroid − chord centre of the last soft link, per radian of bending
    qs = q_straight.at[bend[-1]].set(th)
    q_abs = q0.at[1].add(-q0[0])  # q₂ read as absolute (from the base), the rest as configured

    @jax.jit  # one compile for every number below
    def evaluate(q0, q_straight, qs, q_abs):
        jac = jax.jacfwd(points)
        return (mass_matrix(robot, q0), jac(q0), jac(q_straight), points(qs), tip_position(robot, q0),
                tip_position(robot, q_abs), sc.reference(jnp.zeros((), q0.dtype)))

    M, j0, js, pts, h, h_abs, xd0 = (np.asarray(x) for x in evaluate(q0, q_straight, qs, q_abs))

    def delta_m(jac):  # (2, k, 2, n) → ΔM, soft masses moved from the chord centre to the arc centroid
        return sum(mass[i] * (jac[1, j].T @ jac[1, j] - jac[0, j].T @ jac[0, j]) for j, i in enumerate(soft))

    dM, dM0 = delta_m(j0), delta_m(js)
    disp = float(np.linalg.norm(pts[1, -1] - pts[0, -1])) / th
    alt = {"paper reading": h, "zero along +x, [cos φ, sin φ]": h[::-1],
           "positive angles towards −x": h * np.array([-1.0, 1.0]), "q₂ absolute, not relative": h_abs}
    return {"soft_mass": {
        "displacement_per_rad_over_L": disp / float(robot.lengths[soft[-1]]),
        "dM_bending_at_straight": float(np.max(np.abs(dM0[bend, :]))),  # rows (= columns) of the θs
        "dM_rigid_at_straight": float(np.max(np.abs(dM0[np.ix_(rigid, rigid)]))),
        "dM_over_M_bending_at_q0": float(np.max(np.abs(np.diag(dM)[bend] / np.diag(M)[bend]))),
        "dM_over_M_rigid_at_q0": float(np.max(np.abs(np.diag(dM)[rigid] / np.diag(M)[rigid]))),
        "dM_over_M_at_q0": float(np.linalg.norm(dM, 2) / np.linalg.norm(M, 2))},
        "angle_convention": {k: float(np.linalg.norm(v - xd0)) for k, v in alt.items()}}


def _rho_of(label: str) -> float:
    """ρ of a robust variant label (``rho=kb``: k times the nominal bound; otherwise the paper's 8)."""
    fac = dict(ROBUST_VARIANTS)[label]
    fac = dict(fac).get("rho_bound")
    return 8.0 if fac is None else fac * NOMINAL_BOUND


NOMINAL_BOUND = 7.5753  # ‖0.05·1 − Θ₂‖ of the paper robot (checked against theta() at run time)


def _med(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else float("nan")


def _stability(printed, ahat):
    """Signs of lost stability of an adaptive run set: failures, and errors that grow (final error
    above the RMS after 4 s by 10x, or RMS after 4 s above 0.1 m)."""
    def one(x):
        st = np.asarray(x["status"])
        fin = np.asarray(x["final_error"], float)
        late = np.asarray(x["rms_error_after_transient"], float)
        if not np.isfinite(late).any():  # horizon within the transient (quick mode)
            late = np.asarray(x["rms_error"], float)
        grow = (st == 0) & np.isfinite(late) & ((fin > 10 * late) | (late > 0.1))
        return {"n": int(st.size), "failure_rate": float(np.mean(st != 0)), "growing_or_large_error_rate": float(np.mean(grow)),
                "worst_rms_after_4s": float(np.nanmax(late)) if np.isfinite(late).any() else float("nan")}
    out = {"printed": one(printed)}
    if ahat is not None:
        out["ahat"] = one(ahat)
    return out


# --- figures -----------------------------------------------------------------------------------


def _fig_claims(path, T, res, r_safe):
    from matplotlib.figure import Figure

    from hyriso_jax.study import KEY, degradation

    fig = Figure(figsize=(15, 4.6))
    ax = fig.add_subplot(1, 3, 1)
    for tag, col in (("pm50", "tab:orange"), ("pm20", "tab:blue"), ("nominal", "k")):
        t = T[f"{tag}_circle"]
        ax.scatter(t["adaptive"][KEY], t["robust"][KEY], s=30 if tag == "nominal" else 6, c=col,
                   marker="*" if tag == "nominal" else "o", label=tag, alpha=0.7, zorder=3 if tag == "nominal" else 2)
    lim = _lims([T[f"{g}_circle"][c][KEY] for g in ("pm20", "pm50", "nominal") for c in ("adaptive", "robust")])
    for f, ls in ((1, "-"), (2, "--"), (0.5, "--")):
        ax.plot(lim, [f * lim[0], f * lim[1]], "k", ls=ls, lw=0.7)
    ax.set(xscale="log", yscale="log", xlabel="adaptive: RMS error after 4 s [m]", ylabel="robust: RMS error after 4 s [m]",
           title=f"(a) {res['claims']['pm20'][0]['verdict']} (±20 %)")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 2)
    for tag, col in (("pm50", "tab:orange"), ("pm20", "tab:blue"), ("nominal", "k")):
        ga = degradation(T[f"{tag}_circle"]["adaptive"], T[f"{tag}_circle_F"]["adaptive"])
        gr = degradation(T[f"{tag}_circle"]["robust"], T[f"{tag}_circle_F"]["robust"])
        ax.scatter(ga, gr, s=30 if tag == "nominal" else 6, c=col, marker="*" if tag == "nominal" else "o", label=tag, alpha=0.7)
    ax.axhline(2, color="k", ls="--", lw=0.7)
    ax.axvline(2, color="k", ls="--", lw=0.7)
    ax.set(xscale="log", yscale="log", xlabel="adaptive degradation (with/without F)", ylabel="robust degradation",
           title=f"(b) {res['claims']['pm20'][1]['verdict']} (±20 %)")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 3)
    for tag, mk in (("pm20", "o"), ("pm50", "^"), ("nominal", "*")):
        for c, col in (("adaptive", "tab:green"), ("robust", "tab:purple")):
            ax.scatter(T[f"{tag}_lines_off"][c]["min_obstacle_distance"], T[f"{tag}_lines_on"][c]["min_obstacle_distance"],
                       s=30 if tag == "nominal" else 6, marker=mk, c=col, alpha=0.7, label=f"{c} {tag}")
    ax.axhline(r_safe, color="r", lw=0.8)
    ax.axvline(r_safe, color="r", lw=0.8)
    ax.set(xlabel="min obstacle distance without subtask [m]", ylabel="with subtask [m]",
           title=f"(c) {res['claims']['pm20'][2]['verdict']} (±20 %); red: r")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def _lims(arrs):
    x = np.concatenate([np.asarray(a, float).ravel() for a in arrs])
    x = x[np.isfinite(x) & (x > 0)]
    return [float(x.min()) / 1.5, float(x.max()) * 1.5] if x.size else [1e-3, 1.0]


def _fig_robust(path, rb, key):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4))
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    labels = list(rb)
    for lab in labels:
        e = rb[lab]
        ax1.scatter(e["median_effort"], e["median_error"], s=25)
        ax1.annotate(lab, (e["median_effort"], e["median_error"]), fontsize=7)
    ax1.set(xscale="log", yscale="log", xlabel="median effort ∫‖p‖² dt", ylabel=f"median {key} [m]",
            title="robust controller: error against effort")
    ax2.bar(range(len(labels)), [rb[lab]["median_steps"] for lab in labels], color="tab:gray")
    ax2.set_xticks(range(len(labels)), labels, rotation=30, fontsize=7)
    ax2.set(yscale="log", ylabel="median solver steps (Tsit5)", title="solver cost (stiffness of the boundary layer)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def _fig_gains(path, gains, key):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4))
    for k, g in enumerate(("lam", "ks")):
        ax = fig.add_subplot(1, 2, k + 1)
        for c, col in (("adaptive", "tab:green"), ("robust", "tab:purple")):
            xs, ys = [1.0], [gains[f"{c} {g} x2"]["error"]["median_b"]]
            for f in (0.5, 2):
                xs.append(f)
                ys.append(gains[f"{c} {g} x{f:g}"]["error"]["median_a"])
            o = np.argsort(xs)
            ax.plot(np.array(xs)[o], np.array(ys)[o], "o-", color=col, label=c)
        ax.set(xscale="log", yscale="log", xlabel=f"{'Λ' if g == 'lam' else 'K_s'} / paper value", ylabel=f"median {key} [m]")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def _fig_nullspace(path, T, Na):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4))
    for k, (scen, part) in enumerate((("circle", "abl_centring_circle"), ("lines_off", "abl_centring_lines"))):
        ax = fig.add_subplot(1, 2, k + 1)
        for c, col in (("adaptive", "tab:green"), ("robust", "tab:purple")):
            for lab, t, ls in (("ψ = 0", _first(T[f"pm20_{scen}"], Na)[c], "-"), ("centring", T[part][c], "--")):
                x = np.sort(np.asarray(t["min_singular_value_J"], float))
                ax.step(x, np.arange(1, x.size + 1) / x.size, where="post", color=col, ls=ls, label=f"{c}, {lab}")
        ax.axvline(1e-3, color="r", lw=0.8)
        ax.set(xscale="log", xlabel="min over the run of σ_min(J)", ylabel="fraction of plants", title=f"{scen} (±20 %)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def _fig_ablations(path, T, a):
    from matplotlib.figure import Figure

    from hyriso_jax.study import KEY

    key = KEY if a.horizon["ablation"] > 4.0 else "rms_error"
    Na = a.ablation_samples
    plan = {p.name: p for p in build_plan(a)}
    ahat_part = next(n for n, p in plan.items() if n.startswith("abl_gains_") and p.adaptive[0] == "Ahat=A_nominal")
    pairs = [("ff off / on\nadaptive", T["abl_ff_off"]["adaptive"], T["abl_gains_00"]["adaptive"], key),
             ("ff off / on\nrobust", T["abl_ff_off"]["robust"], T["abl_gains_00"]["robust"], key),
             ("scaled / physical F\nadaptive", T["abl_entry_scaled"]["adaptive"], _first(T["pm20_circle_F"], Na)["adaptive"], KEY),
             ("scaled / physical F\nrobust", T["abl_entry_scaled"]["robust"], _first(T["pm20_circle_F"], Na)["robust"], KEY),
             ("Â / printed\n±20 %", T[ahat_part]["adaptive"], T["abl_gains_00"]["adaptive"], key),
             ("Â / printed\n±50 %", T["abl_pm50_ahat"]["adaptive"], T["abl_pm50_paper"]["adaptive"], key),
             ("centring / none\ncircle robust", T["abl_centring_circle"]["robust"], _first(T["pm20_circle"], Na)["robust"], KEY),
             ("centring / none\nlines robust", T["abl_centring_lines"]["robust"], _first(T["pm20_lines_off"], Na)["robust"], KEY)]
    data = []
    for _, x, y, k in pairs:
        ok = (np.asarray(x["status"]) == 0) & (np.asarray(y["status"]) == 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.asarray(x[k], float)[ok] / np.asarray(y[k], float)[ok]
        r = r[np.isfinite(r) & (r > 0)]
        data.append(r if r.size else np.array([np.nan]))
    fig = Figure(figsize=(12, 4))
    ax = fig.add_subplot()
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(range(1, len(pairs) + 1), [p[0] for p in pairs], fontsize=7)
    ax.axhline(1.0, color="k", lw=0.7)
    ax.set(yscale="log", ylabel="per-sample ratio of the RMS error (variant / default)",
           title="ablations: paired per-sample effect on the tracking error")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


FIGURES = {"claims": "fig_claims.png", "robust": "fig_robust_bound.png", "gains": "fig_gains.png",
           "nullspace": "fig_nullspace.png", "ablations": "fig_ablations.png"}


# --- the report --------------------------------------------------------------------------------


def _g(x, f=".3g"):
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, f)


def _pct(x, f=".1%"):
    return _g(x, f)


def _condition_cell(c: dict, cond: str) -> str:
    if cond in c.get("not_computed", ()):
        return "not computed"
    return f"{c['conditions'][cond]:.1%} ({c['condition_verdicts'][cond]})"


def _claims_section(res: dict, HOLDS: float, FAILS: float) -> list[str]:
    from hyriso_jax.paper import VERDICTS

    tags = (("nominal", "nominal"), ("pm20", "±20 %"), ("pm50", "±50 %"))
    n = {t: res["claims"][t][0]["evidence"]["n"] for t, _ in tags}
    rule = f"reproduced if every condition holds on ≥ {HOLDS:.0%}, not reproduced if every one on < {FAILS:.0%}, else partly"
    L = ["## The three claims (Sec. V-B)", "",
         "Per condition: the fraction of the plants on which it holds and, in brackets, the verdict rule applied to that "
         "condition alone. Per claim, **merged**: the claim's verdict.", "",
         "| claim | condition | " + " | ".join(f"{lab} (N = {n[t]})" for t, lab in tags) + " |", "|---|---|---|---|---|"]
    hidden = []
    for i in range(3):
        cs = [res["claims"][t][i] for t, _ in tags]
        for j, cond in enumerate(cs[0]["conditions"]):
            head = f"({cs[0]['key']}) {cs[0]['statement']}" if j == 0 else ""
            L.append(f"| {head} | {cond} | " + " | ".join(_condition_cell(c, cond) for c in cs) + " |")
            if (all(c["condition_verdicts"].get(cond) == VERDICTS[2] for c in cs)
                    and any(c["verdict"] != VERDICTS[2] for c in cs)):
                hidden.append((cs, cond))
        L.append(f"| | **merged** ({rule}) | " + " | ".join(f"**{c['verdict']}**" for c in cs) + " |")
    L.append("")
    if hidden:
        L += ["Conditions that fail on every plant set although their claim is merged to a milder verdict:", ""]
        for cs, cond in hidden:
            frac = " / ".join(f"{c['conditions'][cond]:.1%}" for c in cs)
            line = f"- ({cs[0]['key']}) *{cond}* holds on {frac} of the plants (nominal / ±20 % / ±50 %)"
            if cond == "robust below adaptive with F":
                pcs = [c["evidence"]["paired_disturbed_robust_vs_adaptive"] for c in cs]
                line += (": as the paper states claim (b), it is reversed here. With F the robust controller ends "
                         "above the adaptive one on " + " / ".join(f"{1 - p['fraction_a_better']:.0%} of {p['n']}" for p in pcs)
                         + " plants on which both ran (median RMS after 4 s with F, robust vs adaptive: "
                         + " / ".join(f"{p['median_a']:.3g} vs {p['median_b']:.3g} m" for p in pcs) + ")")
            elif cond == "robust degrades <= 2x":
                line += (": the robust controller degrades by a median "
                         + " / ".join(f"{c['evidence']['median_degradation_robust']:.3g}×" for c in cs))
            elif cond == "ratio in [1/2, 2]":
                pcs = [c["evidence"]["paired_robust_vs_adaptive"] for c in cs]
                line += (": the robust/adaptive ratio of the RMS error after 4 s has median "
                         + " / ".join(f"{p['median_ratio']:.3g}" for p in pcs)
                         + " (robust better on " + " / ".join(f"{p['fraction_a_better']:.0%}" for p in pcs)
                         + " of the plants on which both ran): the robust controller tracks better, not comparably")
            L.append(line + ".")
        L.append("")
    L += ["Evidence (conditions: fraction of plants on which each holds):", ""]
    for t, lab in (("nominal", "nominal plant"), ("pm20", "±20 %"), ("pm50", "±50 %")):
        L.append(f"**{lab}**")
        L.append("")
        for c in res["claims"][t]:
            conds = ", ".join(f"{k}: {'not computed' if k in c.get('not_computed', ()) else f'{v:.0%}'}"
                              for k, v in c["conditions"].items())
            L.append(f"- ({c['key']}) {c['verdict']} — {c['text']}. Conditions: {conds}.")
        L.append("")
    return L


def _mechanism_section(res: dict, a) -> list[str]:
    fm = res.get("failure_mechanisms")
    if fm is None:
        return []
    ns = res["ablations"]["null_space"]
    gr, eq, ah, cen = fm["gain_ratio"], fm["fixed_gains"], fm["ahat"], fm["centring"]
    r0 = fm["nominal_ratio"]
    L = ["## Why the adaptive controller fails on some plants", "",
         "The adaptive runs that fail on the circle (" + ", ".join(
             f"{gr[t]['failure_rate']:.1%} of the {lab} plants" for t, lab in (("pm20", "±20 %"), ("pm50", "±50 %")))
         + ", N = " + " / ".join(str(gr[t]["n"]) for t in ("pm20", "pm50")) + ") stop as runaways (‖q̇‖ > 1e3: "
         + " / ".join(f"{ns[f'{t} circle adaptive']['runaway_rate']:.1%}" for t in ("pm20", "pm50"))
         + ") after σ_min(J) fell below 0.05 ("
         + " / ".join(f"{ns[f'{t} circle adaptive']['failed_low_sigma_rate']:.1%}" for t in ("pm20", "pm50"))
         + "): that is how they end. Two ingredients bring them there.", "",
         "**1. a₁ ≠ a₂: Theorem 1's argument does not hold.** Its proof differentiates "
         "V = ½(sᵀM₀s + Θ̃ᵀΓ⁻¹Θ̃) with the skew symmetry of Ṁ₀ − 2C₀, which needs M₀ = A⁻¹M symmetric; for the "
         "diagonal A = diag(a₁, a₁, a₂, a₂) that is a₁ = a₂ only (tests/test_closed_loop.py: V grows along the paper's "
         "own circle run with a₁ = 2, a₂ = 0.1, and does not grow with a₁ = a₂ = 2). The failure rate rises with "
         "the actuator-gain ratio a₂/a₁ (the claim sweeps' circle runs; the sampled gains of each plant are the sweeps' "
         "`params`, a pure function of the seed and the sample index):", "",
         f"| a₂/a₁ (paper: {r0:.3g}) | ±20 %: n | failed | failure rate | ±50 %: n | failed | failure rate |",
         "|---|---|---|---|---|---|---|"]
    for k, b20 in enumerate(gr["pm20"]["bins"]):
        b50 = gr["pm50"]["bins"][k]
        hi = "∞" if not np.isfinite(b20["high"]) else f"{b20['high']:.3g}"
        cells = [f"{b['n']} | {b['n_failed']} | {_pct(b['failure_rate'])}" if b["n"] else "0 | – | –" for b in (b20, b50)]
        L.append(f"| [{b20['low']:.3g}, {hi}) | {cells[0]} | {cells[1]} |")
    L.append("")
    for t, lab in (("pm20", "±20 %"), ("pm50", "±50 %")):
        c = gr[t]["correlation"]
        others = sorted((k for k in c if k not in ("a1", "a2") and np.isfinite(c[k])), key=lambda k: -abs(c[k]))[:3]
        L.append(f"Correlation of failure (0/1) with the sampled parameters, {lab} (Pearson, N = {gr[t]['n']}): "
                 f"a₂ {_g(c['a2'], '+.2f')}, a₁ {_g(c['a1'], '+.2f')}, a₂/a₁ {_g(gr[t]['correlation_ratio'], '+.2f')}"
                 + ("; the largest others " + ", ".join(f"{k} {c[k]:+.2f}" for k in others) if others else "")
                 + f"; a₂/a₁ spans {gr[t]['ratio_range'][0]:.3g}–{gr[t]['ratio_range'][1]:.3g}.")
        L.append("")
    ns_ = sorted(set(gr["pm20"]["not_sampled"]) | set(gr["pm50"]["not_sampled"]))
    L += [f"Not sampled in any sweep: {', '.join(ns_) if ns_ else 'none'} (the link lengths: the uncertainty model "
          "draws every physical parameter and actuator gain and keeps the lengths).", "",
          "The same ±20 % plants with the actuator gains set and not sampled (every other parameter identical to "
          "`pm20_circle`'s plant of the same index; adaptive controller, circle, "
          f"{a.horizon['circle']:g} s):", "",
          "| sweep | a₁, a₂ | same plants | n | failed | failed with sampled gains (same plants) | failed in both | "
          "median ‖Θ₀ − Θ₂‖ (sampled gains) | median RMS after 4 s: ratio to sampled gains (n) | drift |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for name, e in eq.items():
        g = e["gains"]
        tr = e["tracking_vs_sampled_gains"]
        L.append(f"| `{name}` | {g['a1']:g}, {g['a2']:g} | {'yes' if e['same_plants'] else 'NO'} | {e['n']} | "
                 f"{e['n_failed']} ({e['failure_rate']:.1%}) | {e['baseline_n_failed']} ({e['baseline_failure_rate']:.1%}) | "
                 f"{e['failed_in_both']} | {_g(e['median_theta_error_norm'])} ({_g(e['baseline_median_theta_error_norm'])}) | "
                 f"{_g(tr['median_ratio'])} ({tr['n']}) | {e['drift']['drift_rate']:.1%} |")
    uneq = [e for e in eq.values() if e["gains"]["a1"] != e["gains"]["a2"]]
    equal = [e for e in eq.values() if e["gains"]["a1"] == e["gains"]["a2"]]
    if uneq and equal:
        L += ["", "With the actuator gains not sampled but a₁ ≠ a₂ (" + "; ".join(
            f"a₁ = {e['gains']['a1']:g}, a₂ = {e['gains']['a2']:g}: {e['failure_rate']:.1%} of {e['n']}" for e in uneq)
            + ") the same plants still fail; with a₁ = a₂ (" + "; ".join(
            f"{e['gains']['a1']:g}: {e['failure_rate']:.1%} of {e['n']}" for e in equal) + ") "
            + ("none does." if all(e["n_failed"] == 0 for e in equal) else "some do.")]
    L += ["", "With the law made A-aware, Θ̂̇ = −Γ Y₂ᵀ Â s with Â the nominal A (the adaptation-law ablation above, "
          f"{a.horizon['ablation']:g} s): failures " + "; ".join(
              f"{lab} {ah[t]['printed']['failure_rate']:.1%} printed → {ah[t]['ahat']['failure_rate']:.1%} with Â "
              f"(n = {ah[t]['ahat']['n']})" for t, lab in (("pm20", "±20 %"), ("pm50", "±50 %")))
          + ". With Â = A the proof goes through with V = ½(sᵀMs + Θ̃ᵀΓ⁻¹Θ̃) for any diagonal A; the sampled plants have "
          "Â ≠ A.", "",
          "**2. The free null-space motion (ψ = 0) carries the robot towards a singular J,** where the runs diverge. "
          f"With the joint-centring term ½ w ‖q − q(0)‖² (w = {CENTRING_WEIGHT:g} /s, the null-space ablation below, "
          f"the first {cen['adaptive']['n']} ±20 % plants, {a.horizon['circle']:g} s) the adaptive failures go "
          f"{cen['adaptive']['failure_rate_none']:.1%} → {cen['adaptive']['failure_rate_centring']:.1%}, at a tracking "
          f"cost (median ratio of the RMS after 4 s, centring/none: "
          f"{_g(ns['centring circle adaptive']['tracking_vs_none']['median_ratio'])}).", ""]
    eq_rates = [e["failure_rate"] for e in eq.values() if e["gains"]["a1"] == e["gains"]["a2"]]
    some = (min(e["baseline_failure_rate"] for e in eq.values()) > 0 and cen["adaptive"]["failure_rate_none"] > 0
            and all(ah[t]["printed"]["failure_rate"] > 0 for t in ah))
    if some and eq_rates and max(eq_rates) == 0.0 and cen["adaptive"]["failure_rate_centring"] == 0.0 and all(
            ah[t]["ahat"]["failure_rate"] == 0.0 for t in ah):
        L += ["Removing either ingredient removes every failure on these plants: equal actuator gains (whether "
              "‖Θ₀ − Θ₂‖ is smaller or larger than the paper's), the A-aware law, or the centring term. The failure "
              "rate is not a property of the free null-space motion alone: with the same ψ = 0 no plant fails when "
              "a₁ = a₂.", ""]
    return L


def report_markdown(res: dict, a, wall: float, compute: float, plan: list[Part]) -> str:
    from hyriso_jax.study import FAILS, HOLDS

    key = res["ablation_metric"]
    L = ["# Reproduction study: the paper's claims under uncertainty, and the ablations", ""]
    if a.quick:
        L += ["**Quick mode** — a smoke run of every part (tiny N, short horizons, the force at "
              f"{QUICK['onset']} s): the verdicts below are *not* the study's result.", ""]
    gain_parts = [p for p in plan if p.gains]
    L += [f"Generated by `python experiments/reproduction_study.py {' '.join(a.argv)}` in **{wall:.0f} s** of wall time "
          f"(this invocation; the sweeps took {compute:.0f} s of compute in total, compile included, summed over every "
          f"invocation that computed their chunks: finished chunks are reused). Nothing here is hand-edited.", "",
          f"Claim sweeps: N = {a.samples} plants (every physical parameter and actuator gain uniform within ±20 % / ±50 % "
          f"of the paper's values, seed {a.seed}); horizons: circle {a.horizon['circle']:g} s, line segments "
          f"{a.horizon['lines']:g} s. Ablations: the first {a.ablation_samples} of the same ±20 % plants (paired), "
          f"horizon {a.horizon['ablation']:g} s for the gain/ρ/ε/feed-forward/adaptation-law ablations (judged on "
          f"`{key}`), the claim horizons for the disturbance-entry and null-space ablations."
          + (f" Failure-mechanism sweeps: the adaptive controller on the same {a.samples} ±20 % circle plants with the "
             "actuator gains set and not sampled (" + "; ".join(
                 ", ".join(f"{k} = {v:g}" for k, v in p.gains) for p in gain_parts) + ")." if gain_parts else ""), "",
          "## Verdict rules", "",
          f"Each rule of `hyriso_jax.paper` (fixed before any run) is split into per-sample conditions; a claim is "
          f"**reproduced** if every condition holds on ≥ {HOLDS:.0%} of the plants, **not reproduced** if every one holds "
          f"on < {FAILS:.0%}, **partly** otherwise (a failed run counts against every condition). On one plant this is "
          "exactly the paper layer's rule. (a): ratio robust/adaptive of the RMS error after 4 s in [1/2, 2] and in "
          "[1/4, 4]; (b): robust degrades ≤ 2×, adaptive ≥ 2×, robust below adaptive with F; (c): each controller "
          "collides without the subtask and stays clear of r with it. The same thresholds applied to one condition "
          "give its own verdict: a merged *partly* can hide a condition that fails on every plant.", ""]
    L += _claims_section(res, HOLDS, FAILS)
    L += [f"![claims]({FIGURES['claims']})", "",
          "Left: per-plant RMS error after 4 s, robust against adaptive (solid: equal; dashed: factor 2). Middle: "
          "per-plant degradation under F (dashed: the 2× thresholds). Right: closest approach to an obstacle without "
          "and with the avoidance subtask (red: r).", ""]
    ab = res["ablations"]
    L += ["## Ablations of what the paper leaves open", "",
          f"Paired on the same plants: *median ratio* is the median over plants of variant/default of `{key}` "
          "(below 1: the variant tracks better), *better* the fraction of plants where the variant's error is lower. "
          "*n* is the number of plants a median or ratio is taken over (both runs succeeded), of the N plants of the "
          "sweep; the failures are fractions of all N.", ""]
    L += ["### Eq. (3) as printed (no Ẋ_d) against the feed-forward form (default)", "",
          "| controller | n / N | median error default → printed | median ratio | printed better | failures printed / default |",
          "|---|---|---|---|---|---|"]
    for c in ("adaptive", "robust"):
        e = ab["feedforward"][c]
        L.append(f"| {c} | {e['error']['n']} / {e['n_samples']} | {_g(e['error']['median_b'], '.4g')} → "
                 f"{_g(e['error']['median_a'], '.4g')} m | {_g(e['error']['median_ratio'])} | "
                 f"{_g(e['error']['fraction_a_better'], '.0%')} | {_g(e['failure_rate'], '.1%')} / "
                 f"{_g(e['baseline_failure_rate'], '.1%')} |")
    ca = ab["feedforward"]["claim_a"]
    L += ["", f"Claim (a) on these plants: {ca['with_feedforward']['verdict']} with the feed-forward, "
          f"{ca['as_printed']['verdict']} as printed ({ca['as_printed']['text']}).", ""]
    L += ["### The tip force entering eq. (1) as JᵀF (default) or eq. (2)", "",
          "| controller | n / N | median error with F, physical → scaled | median ratio | failures physical / scaled |",
          "|---|---|---|---|---|"]
    for c in ("adaptive", "robust"):
        e = ab["entry"][c]
        L.append(f"| {c} | {e['error']['n']} / {e['n_samples']} | {_g(e['error']['median_b'], '.4g')} → "
                 f"{_g(e['error']['median_a'], '.4g')} m | {_g(e['error']['median_ratio'])} | "
                 f"{e['baseline_failure_rate']:.1%} / {e['failure_rate']:.1%} |")
    cb = ab["entry"]["claim_b"]
    L += ["", f"Claim (b) on these plants: {cb['physical']['verdict']} with the physical entry ({cb['physical']['text']}); "
          f"{cb['scaled']['verdict']} with the scaled entry ({cb['scaled']['text']}).", ""]
    ad = ab["adaptation"]
    L += ["### The adaptation law (8) as printed against Θ̂̇ = −Γ Y₂ᵀ Â s (Â = the nominal actuator matrix)", "",
          "| sweep | law | N | failures | growing or > 0.1 m error | worst RMS | median ratio Â/printed (n) |",
          "|---|---|---|---|---|---|---|"]
    for t in ("pm20", "pm50"):
        s = ad[t]["stability"]
        for law in ("printed", "ahat"):
            e = ad[t]["ahat_vs_printed"]["error"]
            ratio = f"{_g(e['median_ratio'])} ({e['n']})" if law == "ahat" else ""
            L.append(f"| {t} ({a.horizon['ablation']:g} s) | {law} | {s[law]['n']} | {s[law]['failure_rate']:.1%} | "
                     f"{s[law]['growing_or_large_error_rate']:.1%} | {_g(s[law]['worst_rms_after_4s'], '.3g')} | {ratio} |")
    for t in ("pm20", "pm50"):
        s = ad[f"{t}_full_horizon_printed"]["printed"]
        L.append(f"| {t} (claim sweep, {a.horizon['circle']:g} s) | printed | {s['n']} | {s['failure_rate']:.1%} | "
                 f"{s['growing_or_large_error_rate']:.1%} | {_g(s['worst_rms_after_4s'], '.3g')} | |")
    L += ["", "\"Growing\": a successful run whose final error exceeds 10× its RMS error after 4 s, or whose RMS after 4 s "
          "exceeds 0.1 m (a fraction of all N). Â = A restores the Lyapunov argument of Theorem 1 only for the nominal "
          "plant; the sampled plants have their own A.", ""]
    L += ["### Robust bound ρ and boundary layer ε", "",
          "b = ‖Θ₀ − Θ₂‖ of the nominal plant (7.575); each plant's own ‖Θ₀ − Θ₂‖ varies, so the table gives the "
          "fraction of plants on which eq. (11) holds.", "",
          f"| variant | ρ | n / N | ρ / own bound (median) | (11) holds | median {key} | median effort | median steps | "
          "p90 steps | failures | ratio vs paper (n) |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for lab, e in ab["robust_bound"].items():
        vp = e["vs_paper"]["error"]
        L.append(f"| {lab}{' (ρ = 8, ε = 0.1)' if lab == 'paper' else ''} | {e['rho']:.3g} | {e['n_error']} / {e['n_samples']} | "
                 f"{_g(e['median_rho_over_true_bound'])} | {e['bound_holds']:.0%} | {_g(e['median_error'], '.4g')} | "
                 f"{_g(e['median_effort'], '.4g')} | {_g(e['median_steps'], '.0f')} | {_g(e['p90_steps'], '.0f')} | "
                 f"{e['failure_rate']:.1%} | {_g(vp['median_ratio'])} ({vp['n']}) |")
    L += ["", f"![robust bound]({FIGURES['robust']})", ""]
    L += ["### Gains Λ and K_s around the paper's values", "",
          f"| controller, gain | n / N | median {key} (paper → variant) | median ratio | effort ratio | failures variant / paper |",
          "|---|---|---|---|---|---|"]
    g = ab["gains"]
    for k, e in g.items():
        if k.startswith("claim_a"):
            continue
        L.append(f"| {k} | {e['error']['n']} / {e['n_samples']} | {_g(e['error']['median_b'], '.4g')} → "
                 f"{_g(e['error']['median_a'], '.4g')} | {_g(e['error']['median_ratio'])} | "
                 f"{_g(e['effort']['median_ratio'])} | {e['failure_rate']:.1%} / {e['baseline_failure_rate']:.1%} |")
    L += ["", "Claim (a) with both controllers' gain scaled: " + "; ".join(
        f"{k.removeprefix('claim_a ')}: {v['verdict']} (median ratio "
        f"{_g(v['evidence']['paired_robust_vs_adaptive']['median_ratio'])}, n = "
        f"{v['evidence']['paired_robust_vs_adaptive']['n']} of {v['evidence']['n']})"
        for k, v in g.items() if k.startswith("claim_a")) + ".", "", f"![gains]({FIGURES['gains']})", ""]
    ns = ab["null_space"]
    L += ["### The free null-space motion (ψ = 0)", "",
          "Fraction of plants whose σ_min(J) falls below 1e-3 on the saved grid, the first time it does (median and "
          "10–90 % range among those plants), and the runs stopped by a terminal event: σ_min < 1e-4 (singular) or "
          "‖q̇‖ > 1e3 (runaway).  A diverging run stops between two saved points, so its grid minimum of σ_min can stay "
          "above 1e-3: *diverged near-singular* counts the stopped runs whose σ_min had already fallen below 0.05 "
          "(the successful runs' σ_min stays near 0.1–0.5), with their stop times; *drift* is the union of both. "
          "Why the adaptive runs diverge: see *Why the adaptive controller fails on some plants* below.", "",
          "| sweep | controller | N | σ_min < 1e-3 | first time [s] median (p10–p90) | stopped singular / runaway | "
          "diverged near-singular | stop time [s] median (p10–p90) | drift | median min σ_min |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for k, e in ns.items():
        if k.startswith("centring") or k.startswith("none"):
            continue
        tag, scen, c = k.split()
        L.append(f"| {tag} {scen} | {c} | {e['n']} | {e['fraction']:.1%} | {_g(e['t_first_median'], '.1f')} "
                 f"({_g(e['t_first_p10'], '.1f')}–{_g(e['t_first_p90'], '.1f')}) | {e['singular_stop_rate']:.1%} / "
                 f"{e['runaway_rate']:.1%} | {e['failed_low_sigma_rate']:.1%} | {_g(e['t_fail_median'], '.2f')} "
                 f"({_g(e['t_fail_p10'], '.2f')}–{_g(e['t_fail_p90'], '.2f')}) | {e['drift_rate']:.1%} | "
                 f"{_g(e['median_min_sigma'], '.3g')} |")
    L += ["", f"With the centring term ½ w ‖q − q(0)‖² (w = {CENTRING_WEIGHT:g} /s) through ψ (first "
          f"{a.ablation_samples} ±20 % plants, claim horizons):", "",
          "| scenario | controller | N | drift (σ_min < 1e-3 or diverged near-singular): none → centring | "
          "tracking (RMS after 4 s) ratio centring/none (n) | centring better |",
          "|---|---|---|---|---|---|"]
    for scen in ("circle", "lines_off"):
        for c in ("adaptive", "robust"):
            x, y = ns[f"centring {scen} {c}"], ns[f"none (same samples) {scen} {c}"]
            tr = x["tracking_vs_none"]
            L.append(f"| {scen} | {c} | {x['n']} | {y['drift_rate']:.1%} → {x['drift_rate']:.1%} | "
                     f"{_g(tr['median_ratio'])} ({tr['n']}) | {_g(tr['fraction_a_better'], '.0%')} |")
    L += ["", f"![null space]({FIGURES['nullspace']})", "", f"![ablations]({FIGURES['ablations']})", ""]
    L += _mechanism_section(res, a)
    hs = res["horizon_sensitivity"]
    mc = res["model_checks"]
    conv = mc["angle_convention"]
    paper_reading = next(iter(conv))
    sm = mc["soft_mass"]
    L += ["## What the paper does not specify", "",
          "| choice | made here | why | sensitive? |", "|---|---|---|---|",
          f"| horizon lengths | circle {a.horizon['circle']:g} s (full mode 24 s: three periods), lines {a.horizon['lines']:g} s "
          f"(the reference ends at 39.5 s); ablations {a.horizon['ablation']:g} s | the figures' time axes; the ablations "
          f"need 4 s of transient plus whole periods, and the robust loop costs ~1 250 Tsit5 steps per simulated second | "
          f"measured: median `{key}` at {a.horizon['ablation']:g} s / at {a.horizon['circle']:g} s on the same plants: adaptive "
          f"{_g(hs['adaptive']['median_ratio'])} (n = {hs['adaptive']['n']}), robust {_g(hs['robust']['median_ratio'])} "
          f"(n = {hs['robust']['n']}) |",
          f"| disturbance entry | JᵀF in eq. (1) (\"physical\") | a force on the tip acts on the physical dynamics | "
          f"measured above: claim (b) {cb['physical']['verdict']} (physical) vs {cb['scaled']['verdict']} (scaled) |",
          "| joint limits | none (not monitored, no joint-limit subtask) | Sec. V gives no limits and none of its runs uses "
          "the joint-limit subtask | not measured: no claim involves them |",
          "| angle convention | orientation [sin φ, cos φ], zero pointing up (+y), relative joint angles | the only reading "
          f"under which h(q(0)) lies next to X_d(0): ‖h(q(0)) − X_d(0)‖ = {conv[paper_reading]:.3f} m, against "
          + ", ".join(f"{v:.2f} m ({k})" for k, v in conv.items() if k != paper_reading)
          + " (docs/conventions.md) | not a free choice. ‖Θ₀ − Θ₂‖ = 7.575 does not depend on it: Θ₂ holds "
          "only masses, inertias, d and k over the gains |",
          "| feed-forward Ẋ_d in eq. (3) | included | eq. (4) holds only with it | measured above |",
          "| adaptation law | eq. (8) as printed | the paper's text | measured above (Â variant) |",
          "| null-space term | none (ψ = 0) except the avoidance subtask | the paper's runs | measured above |", "",
          "Specified by the paper and followed here: the soft-link masses sit at the centre of the chord (Sec. II-A: "
          "\"at the center of the main chord connecting the ends of the soft link\"). Not measured in closed loop; "
          "moving them to the arc centroid would move each by "
          f"{sm['displacement_per_rad_over_L']:.4f}·Lθ (first order in the bending θ, not O(θ²)), so the bending rows "
          "and columns of M change already at θ = 0 (by up to "
          f"{sm['dM_bending_at_straight']:.3g} kg m² in those rows and columns; the rigid block "
          + ("is unchanged there and changes at O(θ)" if sm["dM_rigid_at_straight"] < 1e-9 else
             f"by {sm['dM_rigid_at_straight']:.3g} there") + "); at q(0) the diagonal of M changes by up to "
          f"{sm['dM_over_M_bending_at_q0']:.0%} in the bending entries and {sm['dM_over_M_rigid_at_q0']:.1%} in the "
          f"rigid ones (‖ΔM‖₂/‖M‖₂ = {sm['dM_over_M_at_q0']:.1%}). Θ₂ and the bound 7.575 hold only the masses and do "
          "not change.", ""]
    L += ["## Errata on the paper", "",
          "- **Theorem 2, the radius δ.** The proof concludes from λ_min(Q)‖s‖² > ερ/4 that V̇ < 0 \"or, equivalently\" "
          "for ‖s‖ > ερ/(4λ_min(Q)) =: δ. The equivalent radius is δ = sqrt(ερ/(4λ_min(Q))) "
          "(tests/test_robust_bound.py checks the ultimate bound in this form).",
          "- **The regressor (Sec. II-B).** Y₂(q, q̇, γ, γ̇)Θ₂ is defined as M₀γ̇ + C₀γ + D₀γ̇ + K₀q + G₀; the damping "
          "term is D₀γ, as in eq. (5) (γ = v, γ̇ = a: D̂₀v). The library's Y₂ follows eq. (5).",
          "- **Theorem 1 needs a₁ = a₂.** The proof's step \"using the skew symmetry property\" needs M₀ = A⁻¹M "
          "symmetric (and Ṁ₀ − 2C₀ skew-symmetric), which for a diagonal A holds only when all its entries are equal; "
          "the paper's A = diag(2, 2, 0.1, 0.1) does not satisfy it. Theorem 2's proof (V = ½ sᵀM₀s) uses the same step. "
          "For Theorem 1, with A known, the law Θ̂̇ = −Γ Y₂ᵀ A s and V = ½(sᵀMs + Θ̃ᵀΓ⁻¹Θ̃) restore the argument for any "
          "diagonal A "
          "(see *Why the adaptive controller fails on some plants*).", ""]
    L += ["## Parts of this study", "", "| sweep folder | plants | ±rel | horizon [s] | purpose |", "|---|---|---|---|---|"]
    L += [f"| `sweeps/{p.name}` | {p.samples} | {p.rel:g} | {p.horizon:g} | {p.purpose} |" for p in plan]
    L += ["", "Each sweep folder holds its `manifest.json`, `summary.json` and per-sample chunks (re-run one sample with "
          "the library's `batch_metrics` on the same seed and index).", ""]
    return "\n".join(L) + "\n"



# --- main ----------------------------------------------------------------------------------------


def main(argv=None) -> int:
    from hyriso_jax.cli import _program_cache, _setup_jax

    # first, as the CLI does: float64, loop kernels, the persistent compilation cache
    # (HYRISO_CACHE_DIR; "off" disables it) and equinox's error mode before equinox is imported
    _setup_jax()
    argv = list(sys.argv[1:] if argv is None else argv)
    a = parse_args(argv)
    a.argv = argv
    programs = _program_cache()  # traced sweep programs, kept in the same cache

    from hyriso_jax.controllers import RobustController
    from hyriso_jax.paper import load_paper_runs
    from hyriso_jax.parameters import theta
    from hyriso_jax.runner import atomic_write_text, to_jsonable
    from hyriso_jax.study import table_from_results
    from hyriso_jax.sweep import load_results, run_sweep

    t0 = time.perf_counter()
    runs = load_paper_runs(a.configs)  # validated before any output is written
    robot = runs["circle_adaptive"].scenario.plant
    b = float(np.linalg.norm(np.asarray(RobustController(robot).theta0 - theta(robot))))
    if abs(b - NOMINAL_BOUND) > 1e-3:
        raise SystemExit(f"the nominal bound ‖Θ₀ − Θ₂‖ = {b:.4f} differs from {NOMINAL_BOUND} (changed configs?)")
    plan = build_plan(a)
    cfgs = [sweep_config(p, runs, a) for p in plan]
    out = Path(a.out)
    if a.fresh and (out / "sweeps").exists():
        shutil.rmtree(out / "sweeps")
    (out / "sweeps").mkdir(parents=True, exist_ok=True)
    T, P, compute = {}, {}, 0.0
    for k, cfg in enumerate(cfgs):
        if not a.no_progress:
            print(f"[{k + 1}/{len(cfgs)}] {cfg.name}: {cfg.samples} plants, {float(cfg.run.scenario.t1):g} s", flush=True)
        summary = run_sweep(cfg, out / "sweeps" / cfg.name, progress=not a.no_progress, report=False,
                            programs=programs, upgrade=a.upgrade)
        compute += float(summary.get("wall_s", 0.0))
        flat = load_results(out / "sweeps" / cfg.name)
        T[cfg.name] = table_from_results(flat, list(cfg.controllers))
        P[cfg.name] = flat["params"]
    res = analyse(T, a, runs, P)
    r_safe = float(np.min(np.asarray(runs["lines_adaptive"].scenario.obstacles.r)))
    _fig_claims(out / FIGURES["claims"], T, res, r_safe)
    _fig_robust(out / FIGURES["robust"], res["ablations"]["robust_bound"], res["ablation_metric"])
    _fig_gains(out / FIGURES["gains"], res["ablations"]["gains"], res["ablation_metric"])
    _fig_nullspace(out / FIGURES["nullspace"], T, a.ablation_samples)
    _fig_ablations(out / FIGURES["ablations"], T, a)
    wall = time.perf_counter() - t0
    payload = {"command": ["experiments/reproduction_study.py", *argv], "quick": a.quick, "samples": a.samples,
               "ablation_samples": a.ablation_samples, "chunk": a.chunk, "seed": a.seed, "horizons": a.horizon,
               "wall_s": wall, "sweep_compute_s": compute, "nominal_bound": b,
               "parts": [part_record(p) for p in plan], "figures": list(FIGURES.values()), **res}
    atomic_write_text(out / "results.json", json.dumps(to_jsonable(payload), indent=2))
    atomic_write_text(out / "REPORT.md", report_markdown(res, a, wall, compute, plan))
    if not a.no_progress:
        print(f"wrote {out / 'REPORT.md'} in {wall:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
