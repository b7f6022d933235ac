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
    return P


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
    robot = sc.plant
    ctrls = study.study_controllers(robot, **({"feedforward": False} if fam == "circle_ff" else {}))
    bound = float(jnp.linalg.norm(ctrls["robust"].theta0 - theta(robot)))  # ‖Θ₀ − Θ₂‖ of the nominal plant
    ctrls = {"adaptive": _controller(ctrls["adaptive"], part.adaptive[1], robot, bound),
             "robust": _controller(ctrls["robust"], part.robust[1], robot, bound)}
    model = make_uncertainty(robot, default={"dist": "uniform_rel", "rel": part.rel})
    raw = {"study": "reproduction_study", **{k: v for k, v in dataclasses.asdict(part).items()},
           "quick": a.quick, "n_save": n_save}
    run = RunConfig(part.name, sc, solver, "experiments/reproduction_study.py")
    return SweepConfig(part.name, run, ctrls, model, part.samples, a.chunk, a.seed, "experiments/reproduction_study.py", raw)


# --- analysis ----------------------------------------------------------------------------------


def _first(table, n):
    return {c: {k: v[:n] for k, v in m.items()} for c, m in table.items()}


def analyse(T: dict, a, runs) -> dict:
    """Claims, ablations and sensitivities from the tables of every part (``T[name]``)."""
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
                "baseline_failure_rate": float(np.mean(np.asarray(y["status"]) != 0))}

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
    res["ablations"]["entry"] = {c: {"error": paired(scal[c], phys[c], study.KEY)} for c in ("adaptive", "robust")}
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
                     "median_rho_over_true_bound": _med(_rho_of(label) / np.asarray(x["theta_error_norm"], float))}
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
    return res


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


def report_markdown(res: dict, a, wall: float, compute: float, plan: list[Part]) -> str:
    from hyriso_jax.study import FAILS, HOLDS

    key = res["ablation_metric"]
    L = ["# Reproduction study: the paper's claims under uncertainty, and the ablations", ""]
    if a.quick:
        L += ["**Quick mode** — a smoke run of every part (tiny N, short horizons, the force at "
              f"{QUICK['onset']} s): the verdicts below are *not* the study's result.", ""]
    L += [f"Generated by `python experiments/reproduction_study.py {' '.join(a.argv)}` in **{wall:.0f} s** of wall time "
          f"(this invocation; the sweeps took {compute:.0f} s of compute in total, compile included, summed over every "
          f"invocation that computed their chunks: finished chunks are reused). Nothing here is hand-edited.", "",
          f"Claim sweeps: N = {a.samples} plants (every physical parameter and actuator gain uniform within ±20 % / ±50 % "
          f"of the paper's values, seed {a.seed}); horizons: circle {a.horizon['circle']:g} s, line segments "
          f"{a.horizon['lines']:g} s. Ablations: the first {a.ablation_samples} of the same ±20 % plants (paired), "
          f"horizon {a.horizon['ablation']:g} s for the gain/ρ/ε/feed-forward/adaptation-law ablations (judged on "
          f"`{key}`), the claim horizons for the disturbance-entry and null-space ablations.", "",
          "## Verdict rules", "",
          f"Each rule of `hyriso_jax.paper` (fixed before any run) is split into per-sample conditions; a claim is "
          f"**reproduced** if every condition holds on ≥ {HOLDS:.0%} of the plants, **not reproduced** if every one holds "
          f"on < {FAILS:.0%}, **partly** otherwise (a failed run counts against every condition). On one plant this is "
          "exactly the paper layer's rule. (a): ratio robust/adaptive of the RMS error after 4 s in [1/2, 2] and in "
          "[1/4, 4]; (b): robust degrades ≤ 2×, adaptive ≥ 2×, robust below adaptive with F; (c): each controller "
          "collides without the subtask and stays clear of r with it.", "",
          "## The three claims (Sec. V-B)", "", "| claim | nominal | ±20 % | ±50 % |", "|---|---|---|---|"]
    for i in range(3):
        c = [res["claims"][t][i] for t in ("nominal", "pm20", "pm50")]
        L.append(f"| ({c[0]['key']}) {c[0]['statement']} | **{c[0]['verdict']}** | **{c[1]['verdict']}** | **{c[2]['verdict']}** |")
    L += ["", "Evidence (conditions: fraction of plants on which each holds):", ""]
    for t, lab in (("nominal", "nominal plant"), ("pm20", "±20 %"), ("pm50", "±50 %")):
        L.append(f"**{lab}**")
        L.append("")
        for c in res["claims"][t]:
            conds = ", ".join(f"{k}: {v:.0%}" for k, v in c["conditions"].items())
            L.append(f"- ({c['key']}) {c['verdict']} — {c['text']}. Conditions: {conds}.")
        L.append("")
    L += [f"![claims]({FIGURES['claims']})", "",
          "Left: per-plant RMS error after 4 s, robust against adaptive (solid: equal; dashed: factor 2). Middle: "
          "per-plant degradation under F (dashed: the 2× thresholds). Right: closest approach to an obstacle without "
          "and with the avoidance subtask (red: r).", ""]
    ab = res["ablations"]
    L += ["## Ablations of what the paper leaves open", "",
          f"Paired on the same plants: *median ratio* is the median over plants of variant/default of `{key}` "
          "(below 1: the variant tracks better), *better* the fraction of plants where the variant's error is lower.", ""]
    L += ["### Eq. (3) as printed (no Ẋ_d) against the feed-forward form (default)", "",
          "| controller | median error default → printed | median ratio | printed better | failures printed / default |",
          "|---|---|---|---|---|"]
    for c in ("adaptive", "robust"):
        e = ab["feedforward"][c]
        L.append(f"| {c} | {_g(e['error']['median_b'], '.4g')} → {_g(e['error']['median_a'], '.4g')} m | "
                 f"{_g(e['error']['median_ratio'])} | {_g(e['error']['fraction_a_better'], '.0%')} | "
                 f"{_g(e['failure_rate'], '.1%')} / {_g(e['baseline_failure_rate'], '.1%')} |")
    ca = ab["feedforward"]["claim_a"]
    L += ["", f"Claim (a) on these plants: {ca['with_feedforward']['verdict']} with the feed-forward, "
          f"{ca['as_printed']['verdict']} as printed ({ca['as_printed']['text']}).", ""]
    L += ["### The tip force entering eq. (1) as JᵀF (default) or eq. (2)", "",
          "| controller | median error with F, physical → scaled | median ratio |", "|---|---|---|"]
    for c in ("adaptive", "robust"):
        e = ab["entry"][c]["error"]
        L.append(f"| {c} | {_g(e['median_b'], '.4g')} → {_g(e['median_a'], '.4g')} m | {_g(e['median_ratio'])} |")
    cb = ab["entry"]["claim_b"]
    L += ["", f"Claim (b) on these plants: {cb['physical']['verdict']} with the physical entry ({cb['physical']['text']}); "
          f"{cb['scaled']['verdict']} with the scaled entry ({cb['scaled']['text']}).", ""]
    ad = ab["adaptation"]
    L += ["### The adaptation law (8) as printed against Θ̂̇ = −Γ Y₂ᵀ Â s (Â = the nominal actuator matrix)", "",
          "| sweep | law | failures | growing or > 0.1 m error | worst RMS | median ratio Â/printed |", "|---|---|---|---|---|---|"]
    for t in ("pm20", "pm50"):
        s = ad[t]["stability"]
        for law in ("printed", "ahat"):
            ratio = _g(ad[t]["ahat_vs_printed"]["error"]["median_ratio"]) if law == "ahat" else ""
            L.append(f"| {t} ({a.horizon['ablation']:g} s) | {law} | {s[law]['failure_rate']:.1%} | "
                     f"{s[law]['growing_or_large_error_rate']:.1%} | {_g(s[law]['worst_rms_after_4s'], '.3g')} | {ratio} |")
    for t in ("pm20", "pm50"):
        s = ad[f"{t}_full_horizon_printed"]["printed"]
        L.append(f"| {t} (claim sweep, {a.horizon['circle']:g} s, N = {s['n']}) | printed | {s['failure_rate']:.1%} | "
                 f"{s['growing_or_large_error_rate']:.1%} | {_g(s['worst_rms_after_4s'], '.3g')} | |")
    L += ["", "\"Growing\": a successful run whose final error exceeds 10× its RMS error after 4 s, or whose RMS after 4 s "
          "exceeds 0.1 m. Â = A restores the Lyapunov argument of Theorem 1 only for the nominal plant; the "
          "sampled plants have their own A.", ""]
    L += ["### Robust bound ρ and boundary layer ε", "",
          "b = ‖Θ₀ − Θ₂‖ of the nominal plant (7.575); each plant's own ‖Θ₀ − Θ₂‖ varies, so the table gives the "
          "fraction of plants on which eq. (11) holds.", "",
          f"| variant | ρ | ρ / own bound (median) | (11) holds | median {key} | median effort | median steps | p90 steps | failures | ratio vs paper |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for lab, e in ab["robust_bound"].items():
        L.append(f"| {lab}{' (ρ = 8, ε = 0.1)' if lab == 'paper' else ''} | {e['rho']:.3g} | "
                 f"{_g(e['median_rho_over_true_bound'])} | {e['bound_holds']:.0%} | {_g(e['median_error'], '.4g')} | "
                 f"{_g(e['median_effort'], '.4g')} | {_g(e['median_steps'], '.0f')} | {_g(e['p90_steps'], '.0f')} | "
                 f"{e['failure_rate']:.1%} | {_g(e['vs_paper']['error']['median_ratio'])} |")
    L += ["", f"![robust bound]({FIGURES['robust']})", ""]
    L += ["### Gains Λ and K_s around the paper's values", "",
          f"| controller, gain | median {key} (paper → variant) | median ratio | effort ratio | failures |", "|---|---|---|---|---|"]
    g = ab["gains"]
    for k, e in g.items():
        if k.startswith("claim_a"):
            continue
        L.append(f"| {k} | {_g(e['error']['median_b'], '.4g')} → {_g(e['error']['median_a'], '.4g')} | "
                 f"{_g(e['error']['median_ratio'])} | {_g(e['effort']['median_ratio'])} | {e['failure_rate']:.1%} |")
    L += ["", "Claim (a) with both controllers' gain scaled: " + "; ".join(
        f"{k.removeprefix('claim_a ')}: {v['verdict']} (median ratio {_g(v['evidence']['paired_robust_vs_adaptive']['median_ratio'])})"
        for k, v in g.items() if k.startswith("claim_a")) + ".", "", f"![gains]({FIGURES['gains']})", ""]
    ns = ab["null_space"]
    L += ["### The free null-space motion (ψ = 0)", "",
          "Fraction of plants whose σ_min(J) falls below 1e-3 on the saved grid, the first time it does (median and "
          "10–90 % range among those plants), and the runs stopped by a terminal event: σ_min < 1e-4 (singular) or "
          "‖q̇‖ > 1e3 (runaway).  A diverging run stops between two saved points, so its grid minimum of σ_min can stay "
          "above 1e-3: *diverged near-singular* counts the stopped runs whose σ_min had already fallen below 0.05 "
          "(the successful runs' σ_min stays near 0.1–0.5), with their stop times; *drift* is the union of both.", "",
          "| sweep | controller | σ_min < 1e-3 | first time [s] median (p10–p90) | stopped singular / runaway | "
          "diverged near-singular | stop time [s] median (p10–p90) | drift | median min σ_min |",
          "|---|---|---|---|---|---|---|---|---|"]
    for k, e in ns.items():
        if k.startswith("centring") or k.startswith("none"):
            continue
        tag, scen, c = k.split()
        L.append(f"| {tag} {scen} | {c} | {e['fraction']:.1%} | {_g(e['t_first_median'], '.1f')} "
                 f"({_g(e['t_first_p10'], '.1f')}–{_g(e['t_first_p90'], '.1f')}) | {e['singular_stop_rate']:.1%} / "
                 f"{e['runaway_rate']:.1%} | {e['failed_low_sigma_rate']:.1%} | {_g(e['t_fail_median'], '.2f')} "
                 f"({_g(e['t_fail_p10'], '.2f')}–{_g(e['t_fail_p90'], '.2f')}) | {e['drift_rate']:.1%} | "
                 f"{_g(e['median_min_sigma'], '.3g')} |")
    L += ["", f"With the centring term ½ w ‖q − q(0)‖² (w = {CENTRING_WEIGHT:g} /s) through ψ (first "
          f"{a.ablation_samples} ±20 % plants, claim horizons):", "",
          "| scenario | controller | drift (σ_min < 1e-3 or diverged near-singular): none → centring | tracking (RMS after 4 s) ratio centring/none | centring better |",
          "|---|---|---|---|---|"]
    for scen in ("circle", "lines_off"):
        for c in ("adaptive", "robust"):
            x, y = ns[f"centring {scen} {c}"], ns[f"none (same samples) {scen} {c}"]
            tr = x["tracking_vs_none"]
            L.append(f"| {scen} | {c} | {y['drift_rate']:.1%} → {x['drift_rate']:.1%} | {_g(tr['median_ratio'])} | "
                     f"{_g(tr['fraction_a_better'], '.0%')} |")
    L += ["", f"![null space]({FIGURES['nullspace']})", "", f"![ablations]({FIGURES['ablations']})", ""]
    hs = res["horizon_sensitivity"]
    L += ["## What the paper does not specify", "",
          "| choice | made here | why | sensitive? |", "|---|---|---|---|",
          f"| horizon lengths | circle {a.horizon['circle']:g} s (full mode 24 s: three periods), lines {a.horizon['lines']:g} s "
          f"(the reference ends at 39.5 s); ablations {a.horizon['ablation']:g} s | the figures' time axes; the ablations "
          f"need 4 s of transient plus whole periods, and the robust loop costs ~1 250 Tsit5 steps per simulated second | "
          f"measured: median `{key}` at {a.horizon['ablation']:g} s / at {a.horizon['circle']:g} s on the same plants: adaptive "
          f"{_g(hs['adaptive']['median_ratio'])}, robust {_g(hs['robust']['median_ratio'])} |",
          f"| disturbance entry | JᵀF in eq. (1) (\"physical\") | a force on the tip acts on the physical dynamics | "
          f"measured above: claim (b) {cb['physical']['verdict']} (physical) vs {cb['scaled']['verdict']} (scaled) |",
          "| joint limits | none (not monitored, no joint-limit subtask) | Sec. V gives no limits and none of its runs uses "
          "the joint-limit subtask | not measured: no claim involves them |",
          "| angle convention | orientation [sin φ, cos φ], zero pointing up (+y), relative joint angles | the only reading "
          "under which h(q(0)) lies next to X_d(0) and ‖Θ̃₀‖ = 7.576 (design/model_conventions.md) | not a free choice: "
          "other conventions put the tip far from the reference at t = 0 |",
          "| soft-mass location | centre of the chord | model_conventions.md; Θ₂ (and the bound 7.575) does not depend on it | "
          "not measured: it changes M(q) by O(θ²) terms only |",
          "| feed-forward Ẋ_d in eq. (3) | included | eq. (4) holds only with it | measured above |",
          "| adaptation law | eq. (8) as printed | the paper's text | measured above (Â variant) |",
          "| null-space term | none (ψ = 0) except the avoidance subtask | the paper's runs | measured above |", ""]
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
    T, compute = {}, 0.0
    for k, cfg in enumerate(cfgs):
        if not a.no_progress:
            print(f"[{k + 1}/{len(cfgs)}] {cfg.name}: {cfg.samples} plants, {float(cfg.run.scenario.t1):g} s", flush=True)
        summary = run_sweep(cfg, out / "sweeps" / cfg.name, progress=not a.no_progress, report=False,
                            programs=programs, upgrade=a.upgrade)
        compute += float(summary.get("wall_s", 0.0))
        T[cfg.name] = table_from_results(load_results(out / "sweeps" / cfg.name), list(cfg.controllers))
    res = analyse(T, a, runs)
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
               "parts": [dataclasses.asdict(p) for p in plan], "figures": list(FIGURES.values()), **res}
    atomic_write_text(out / "results.json", json.dumps(to_jsonable(payload), indent=2))
    atomic_write_text(out / "REPORT.md", report_markdown(res, a, wall, compute, plan))
    if not a.no_progress:
        print(f"wrote {out / 'REPORT.md'} in {wall:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
