"""The reproduction study (hyriso_jax.study, experiments/reproduction_study.py): the verdict
rules on constructed metric tables, the joint-centring subtask, every ablation switch (it changes
the trajectory; its neutral value reproduces the configured paper run), and ``--quick`` end to end
(slow).

Cost control: every simulation is 1 s with 51 save points; the circle family compiles once per
controller kind and static switch (adaptive, robust, feed-forward off, scaled entry), the paper's
own configs once per structure (module fixtures share them).
"""

import jax

jax.config.update("jax_enable_x64", True)

import dataclasses  # noqa: E402
import importlib.util  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hyriso_jax import study  # noqa: E402
from hyriso_jax.config import controller_kind  # noqa: E402
from hyriso_jax.dynamics import actuator_gains  # noqa: E402
from hyriso_jax.paper import VERDICTS, judge_claims, load_paper_runs  # noqa: E402
from hyriso_jax.runner import with_horizon  # noqa: E402
from hyriso_jax.simulation import simulate  # noqa: E402
from hyriso_jax.subtasks import JointCentring, null_space_velocity  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REPRO, PARTLY, NOT = VERDICTS
HORIZON, N_SAVE = 1.0, 51
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


# --- verdicts on constructed tables -----------------------------------------------------------


def tab(**ctrls):
    """{controller: {metric: array}} with status 0 unless given."""
    out = {}
    for c, m in ctrls.items():
        m = {k: np.asarray(v, dtype=float) for k, v in m.items()}
        n = next(iter(m.values())).shape[0]
        m.setdefault("status", np.zeros(n, int))
        out[c] = m
    return out


RNG = np.random.default_rng(0)
BASE = RNG.uniform(0.005, 0.02, 50)  # 50 plants' adaptive RMS errors after 4 s


def test_verdict_thresholds():
    assert study.verdict([1.0, 0.95]) == REPRO
    assert study.verdict([0.0, 0.49]) == NOT
    assert study.verdict([0.95, 0.3]) == PARTLY
    assert study.verdict([0.6]) == PARTLY
    with pytest.raises(ValueError):
        study.verdict([np.nan])


def test_claim_a_holds_fails_partial():
    k = study.KEY
    holds = study.judge_a(tab(adaptive={k: BASE}, robust={k: 1.3 * BASE}))
    fails = study.judge_a(tab(adaptive={k: BASE}, robust={k: 10 * BASE}))
    part = study.judge_a(tab(adaptive={k: BASE}, robust={k: 3 * BASE}))  # within 4x but not 2x
    assert (holds["verdict"], fails["verdict"], part["verdict"]) == (REPRO, NOT, PARTLY)
    assert holds["conditions"]["ratio in [1/2, 2]"] == 1.0
    assert part["conditions"] == {"ratio in [1/2, 2]": 0.0, "ratio in [1/4, 4]": 1.0}
    assert holds["evidence"]["paired_robust_vs_adaptive"]["median_ratio"] == pytest.approx(1.3)
    assert holds["evidence"]["paired_robust_vs_adaptive"]["fraction_a_better"] == 0.0


def test_claim_a_failures_count_against():
    k = study.KEY
    st = np.zeros(50, int)
    st[:10] = 2  # 20 % of the robust runs stopped (singular J)
    v = study.judge_a(tab(adaptive={k: BASE}, robust={k: BASE, "status": st}))
    assert v["verdict"] == PARTLY and v["conditions"]["ratio in [1/2, 2]"] == pytest.approx(0.8)
    assert v["evidence"]["robust"]["failure_rate"] == pytest.approx(0.2)


def test_claim_b_holds_fails_partial():
    k = study.KEY
    und = tab(adaptive={k: BASE}, robust={k: BASE})
    holds = study.judge_b(und, tab(adaptive={k: 5 * BASE}, robust={k: 1.5 * BASE}))
    fails = study.judge_b(und, tab(adaptive={k: 1.1 * BASE}, robust={k: 3 * BASE}))
    # robust degrades more than 2x on half the plants, the rest holds: a split
    mixed = np.where(np.arange(50) < 25, 1.5, 2.5)
    part = study.judge_b(und, tab(adaptive={k: 5 * BASE}, robust={k: mixed * BASE}))
    assert (holds["verdict"], fails["verdict"], part["verdict"]) == (REPRO, NOT, PARTLY)
    assert part["conditions"]["robust degrades <= 2x"] == pytest.approx(0.5)
    # each condition judged alone by the same thresholds: the merged "partly" comes from one condition
    assert part["condition_verdicts"] == {"robust degrades <= 2x": PARTLY, "adaptive degrades >= 2x": REPRO,
                                          "robust below adaptive with F": REPRO}
    assert fails["condition_verdicts"] == {"robust degrades <= 2x": NOT, "adaptive degrades >= 2x": NOT,
                                           "robust below adaptive with F": NOT}
    assert holds["evidence"]["median_degradation_adaptive"] == pytest.approx(5.0)
    with pytest.raises(ValueError, match="different samples"):
        study.judge_b(und, tab(adaptive={k: BASE[:3]}, robust={k: BASE[:3]}))


def test_claim_c_holds_fails_partial():
    n = 20
    yes, no = np.ones(n), np.zeros(n)
    d = np.full(n, 0.5)

    def t(col_a, col_r):
        return tab(adaptive={"collided": col_a, "min_obstacle_distance": d}, robust={"collided": col_r, "min_obstacle_distance": d})

    assert study.judge_c(t(yes, yes), t(no, no), 0.3)["verdict"] == REPRO
    assert study.judge_c(t(no, no), t(yes, yes), 0.3)["verdict"] == NOT
    part = study.judge_c(t(yes, yes), t(yes, no), 0.3)  # the adaptive one still collides with the subtask
    assert part["verdict"] == PARTLY
    assert part["conditions"]["adaptive clear of r with subtask"] == 0.0
    assert part["evidence"]["adaptive"]["collision_rate_with"] == 1.0


def test_claim_c_whole_body_condition():
    """The whole-body condition is its own: three points clear of r with the subtask but the arc
    or a rigid link inside r fails it (and the verdict); tables without the whole-body metric (a
    sweep folder from before it) report it as not computed and are judged on the rest."""
    n = 20
    yes, no = np.ones(n), np.zeros(n)
    d = np.full(n, 0.5)
    off = tab(adaptive={"collided": yes, "min_obstacle_distance": d}, robust={"collided": yes, "min_obstacle_distance": d})
    body_hit = np.where(np.arange(n) < 15, 1.0, 0.0)  # 75 % of the plants touch an obstacle with the arc

    def on(body_a, body_r, dist=0.25):
        m = lambda b: {"collided": no, "min_obstacle_distance": d, "body_collided": b, "min_body_distance": np.full(n, dist)}  # noqa: E731
        return tab(adaptive=m(body_a), robust=m(body_r))

    clear = study.judge_c(off, on(no, no, 0.35), 0.3)
    assert clear["verdict"] == REPRO and clear["not_computed"] == []
    assert clear["conditions"]["robust whole body clear of r with subtask"] == 1.0
    hit = study.judge_c(off, on(body_hit, no), 0.3)
    assert hit["verdict"] == PARTLY
    assert hit["conditions"]["adaptive clear of r with subtask"] == 1.0
    assert hit["conditions"]["adaptive whole body clear of r with subtask"] == pytest.approx(0.25)
    assert hit["evidence"]["adaptive"]["body_collision_rate_with"] == pytest.approx(0.75)
    assert "whole body: collisions 75% with the subtask" in hit["text"]
    old = study.judge_c(off, tab(adaptive={"collided": no, "min_obstacle_distance": d},
                                 robust={"collided": no, "min_obstacle_distance": d}), 0.3)
    assert old["verdict"] == REPRO
    assert old["not_computed"] == ["adaptive whole body clear of r with subtask", "robust whole body clear of r with subtask"]
    assert np.isnan(old["conditions"]["adaptive whole body clear of r with subtask"])
    assert "whole body: not computed" in old["text"]
    # a folder resumed after the metric existed: NaN on the older chunks' samples -> not computed
    part = on(np.where(np.arange(n) < 4, np.nan, 0.0), no)
    assert study.judge_c(off, part, 0.3)["not_computed"] == ["adaptive whole body clear of r with subtask"]


def test_claim_c_whole_body_on_the_committed_study():
    """The committed N = 1000 study's line-segment sweeps hold the whole-body metric: claim (c)
    recomputed from their chunks equals the committed results (every condition computed), and
    each whole-body fraction equals a plain count over the chunks: plants that solved and whose
    least body-to-centre distance stayed at or beyond r."""
    from hyriso_jax.sweep import load_results

    base = ROOT / "benchmarks" / "reproduction_study_n1000"
    if not (base / "sweeps" / "pm20_lines_on" / "chunks").is_dir():
        pytest.skip("the committed study's sweep folders are not in this checkout")
    claims = json.loads((base / "results.json").read_text())["claims"]
    for cond in ("nominal", "pm20", "pm50"):
        raw = {k: load_results(base / "sweeps" / f"{cond}_lines_{k}") for k in ("off", "on")}
        t = {k: study.table_from_results(raw[k], ("adaptive", "robust")) for k in raw}
        c = study.judge_c(t["off"], t["on"], 0.3)
        committed = claims[cond][2]
        assert c["not_computed"] == [] and c["verdict"] == committed["verdict"]
        assert c["conditions"] == pytest.approx(committed["conditions"], rel=0, abs=0)
        r = 0.3
        for ctrl in ("adaptive", "robust"):
            on = raw["on"]
            count = np.mean((on[f"{ctrl}/status"] == 0) & (on[f"{ctrl}/min_body_distance"] >= r))
            assert committed["conditions"][f"{ctrl} whole body clear of r with subtask"] == pytest.approx(count, abs=1e-12)


@pytest.mark.parametrize("case", range(6))
def test_one_plant_reduces_to_the_paper_rules(case):
    """On the nominal plant the study's verdicts are hyriso_jax.paper.judge_claims'."""
    rng = np.random.default_rng(case)
    k = study.KEY
    m = {}
    for name in ("circle_adaptive", "circle_robust", "circle_adaptive_disturbed", "circle_robust_disturbed"):
        m[name] = {k: float(10 ** rng.uniform(-2.5, -0.5)), "status": 0, "collided": False, "min_obstacle_distance": 1.0}
    for name in ("lines_adaptive", "lines_robust", "lines_adaptive_subtask", "lines_robust_subtask"):
        col = bool(rng.integers(2))
        body = col or bool(rng.integers(2))  # the whole body collides whenever a point does
        m[name] = {k: 0.01, "status": 0, "collided": col, "min_obstacle_distance": 0.2 if col else 0.4}
        if case % 3:  # and metrics without the whole-body ones (from before them)
            m[name].update(body_collided=body, min_body_distance=0.1 if body else 0.35)
    paper = [c.verdict for c in judge_claims(m)]
    nt = lambda a, r: study.nominal_table(m, {"adaptive": a, "robust": r})  # noqa: E731
    mine = [study.judge_a(nt("circle_adaptive", "circle_robust"))["verdict"],
            study.judge_b(nt("circle_adaptive", "circle_robust"),
                          nt("circle_adaptive_disturbed", "circle_robust_disturbed"))["verdict"],
            study.judge_c(nt("lines_adaptive", "lines_robust"), nt("lines_adaptive_subtask", "lines_robust_subtask"), 0.3)["verdict"]]
    assert mine == paper


def test_paired_comparison_and_near_singular_summary():
    a, b = np.array([1.0, 2.0, 3.0, np.nan]), np.array([2.0, 2.0, 1.0, 1.0])
    pc = study.paired_comparison(a, b, np.array([True, True, True, False]))
    assert pc["n"] == 3 and pc["median_difference"] == 0.0 and pc["fraction_a_better"] == pytest.approx(1 / 3)
    assert pc["median_ratio"] == pytest.approx(1.0)
    t = {"min_singular_value_J": np.array([1e-5, 0.5, 5e-4, 0.2]), "t_near_singular": np.array([3.0, np.inf, 9.0, np.inf]),
         "status": np.array([2, 0, 0, 0])}
    s = study.near_singular_summary(t)
    assert s["fraction"] == 0.5 and s["singular_stop_rate"] == 0.25 and s["t_first_median"] == pytest.approx(6.0)
    # runs that diverge between two saved points: a runaway after σ_min fell to 0.02 is drift,
    # a runaway at σ_min = 0.3 (absurd gains, say) is not
    t = {"min_singular_value_J": np.array([0.02, 0.3, 0.4, 5e-4]), "t_near_singular": np.array([np.inf] * 3 + [2.0]),
         "status": np.array([3, 3, 0, 0]), "t_end": np.array([5.36, 1.0, 24.0, 24.0])}
    s = study.near_singular_summary(t)
    assert s["fraction"] == 0.25 and s["runaway_rate"] == 0.5 and s["failed_low_sigma_rate"] == 0.25
    assert s["drift_rate"] == 0.5 and s["t_fail_median"] == pytest.approx(5.36)


# --- the joint-centring subtask -----------------------------------------------------------------


def test_joint_centring_potential_and_psi():
    robot = load_paper_runs(ROOT / "configs" / "paper")["circle_adaptive"].scenario.plant
    qc = np.array([0.1, -0.2, 0.3, 0.4])
    q = jnp.array([0.5, 0.1, -0.2, 0.0])
    st = JointCentring(qc, weight=2.0)
    assert float(st.potential(robot, q)) == pytest.approx(0.5 * 2.0 * np.sum((np.asarray(q) - qc) ** 2))
    np.testing.assert_allclose(null_space_velocity((st,), robot, q), -2.0 * (np.asarray(q) - qc), rtol=1e-14)
    zero = null_space_velocity((JointCentring(qc, 0.0),), robot, q)
    assert np.all(np.asarray(zero) == 0.0)
    with pytest.raises(ValueError, match="weight"):
        JointCentring(qc, -1.0)
    with pytest.raises(ValueError, match="vector"):
        JointCentring(np.zeros((2, 2)))


# --- ablation switches: they change the trajectory; neutral = the configured paper run -----------


@pytest.fixture(scope="module")
def runs():
    return {k: with_horizon(v, HORIZON, N_SAVE) for k, v in load_paper_runs(ROOT / "configs" / "paper").items()}


def sim(sc, rc):
    tr = simulate(sc, rc.solver)
    assert int(tr.status) == 0
    return tr


def with_ctrl(sc, c):
    return dataclasses.replace(sc, controller=c)


EARLY = 0.3  # the force onset in the switch tests (inside the 1 s horizon)


@pytest.fixture(scope="module")
def circle(runs):
    """The circle family with the study's adaptive and robust controllers; the force at EARLY s."""
    sc = study.circle_family(runs)
    ctrls = study.study_controllers(sc.plant)
    base = {c: with_ctrl(sc, k) for c, k in ctrls.items()}
    return {"sc": sc, "ctrls": ctrls, "base": base, "traj": {c: sim(s, runs["circle_adaptive"]) for c, s in base.items()},
            "forced": study.with_force(base["adaptive"], study.paper_force(runs), EARLY)}


def close(a, b, tol=1e-6):
    np.testing.assert_allclose(np.asarray(a.q), np.asarray(b.q), rtol=0, atol=tol)


def differ(a, b, tol=1e-6):
    assert float(np.max(np.abs(np.asarray(a.q) - np.asarray(b.q)))) > tol


def test_study_controllers_are_the_configured_ones(runs, circle):
    for kind, name in (("adaptive", "circle_adaptive"), ("robust", "circle_robust")):
        mine, cfg = circle["ctrls"][kind], runs[name].scenario.controller
        own = ("gamma",) if kind == "adaptive" else ("rho", "eps")  # each law has only its own gains
        for f in ("lam", "ks", *own, "theta0"):
            np.testing.assert_array_equal(getattr(mine, f), getattr(cfg, f), err_msg=f"{kind}.{f}")
        assert mine.feedforward == cfg.feedforward and type(mine) is type(cfg)
        assert controller_kind(mine) == controller_kind(cfg) == kind
    assert np.all(np.asarray(circle["ctrls"]["adaptive"].adaptation_gains) == 1.0)


def test_neutral_circle_equals_paper_runs(runs, circle):
    """F = 0, centring weight 0, Â = 1 reproduce circle_adaptive / circle_robust."""
    for kind, name in (("adaptive", "circle_adaptive"), ("robust", "circle_robust")):
        close(circle["traj"][kind], sim(runs[name].scenario, runs[name]))


def test_force_switch(runs, circle):
    forced = sim(circle["forced"], runs["circle_adaptive"])
    differ(forced, circle["traj"]["adaptive"])
    paper = runs["circle_adaptive_disturbed"]
    paper_sc = eqx.tree_at(lambda s: s.disturbance.onset, paper.scenario, jnp.asarray(EARLY))
    close(forced, sim(paper_sc, paper))  # the default entry is the configured one


def test_entry_switch(runs, circle):
    forced = sim(circle["forced"], runs["circle_adaptive"])
    scaled = study.with_entry(circle["forced"], "scaled")
    assert scaled.disturbance.entry == "scaled" and circle["forced"].disturbance.entry == "physical"
    differ(sim(scaled, runs["circle_adaptive"]), forced)
    with pytest.raises(ValueError, match="entry"):
        study.with_entry(circle["forced"], "nowhere")


def test_feedforward_switch(runs, circle):
    off = with_ctrl(circle["sc"], study.with_feedforward(circle["ctrls"]["adaptive"], False))
    differ(sim(off, runs["circle_adaptive"]), circle["traj"]["adaptive"])
    assert circle["ctrls"]["adaptive"].feedforward is True  # the default: eq. (4) holds
    assert study.with_feedforward(circle["ctrls"]["adaptive"], False).feedforward is False


def test_adaptation_law_switch(runs, circle):
    c = circle["ctrls"]["adaptive"]
    ahat = study.with_adaptation_gains(c, actuator_gains(circle["sc"].plant))
    differ(sim(with_ctrl(circle["sc"], ahat), runs["circle_adaptive"]), circle["traj"]["adaptive"])
    # the default Â = 1 is eq. (8) as printed: the configured controller (adaptation_gains None)
    printed = sim(runs["circle_adaptive"].scenario, runs["circle_adaptive"])
    np.testing.assert_allclose(np.asarray(circle["traj"]["adaptive"].controller_state), np.asarray(printed.controller_state), atol=1e-7)


@pytest.mark.parametrize("kind,kw", [("adaptive", {"lam_scale": 2.0}), ("adaptive", {"ks_scale": 0.5}),
                                     ("robust", {"rho": 4.0}), ("robust", {"eps": 1.0}), ("robust", {"lam_scale": 0.5})])
def test_gain_switches(runs, circle, kind, kw):
    v = study.with_gains(circle["ctrls"][kind], **kw)
    differ(sim(with_ctrl(circle["sc"], v), runs["circle_adaptive"]), circle["traj"][kind])


def test_centring_switch(runs, circle):
    on = study.with_centring(circle["base"]["adaptive"], 1.0)
    assert float(on.subtasks[0].weight) == 1.0 and float(circle["sc"].subtasks[0].weight) == 0.0
    differ(sim(on, runs["circle_adaptive"]), circle["traj"]["adaptive"])


def test_lines_family_equals_paper_runs(runs):
    ctrl = study.study_controllers(runs["lines_adaptive"].scenario.plant)["adaptive"]
    for on, name in ((True, "lines_adaptive_subtask"), (False, "lines_adaptive")):
        sc = with_ctrl(study.lines_family(runs, obstacle_subtask=on), ctrl)
        close(sim(sc, runs[name]), sim(runs[name].scenario, runs[name]))


# --- the command, end to end ------------------------------------------------------------------------


def load_script():
    spec = importlib.util.spec_from_file_location("reproduction_study", ROOT / "experiments" / "reproduction_study.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["reproduction_study"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_argument_errors():
    mod = load_script()
    with pytest.raises(SystemExit):
        mod.parse_args(["--samples", "4", "--ablation-samples", "8"])
    a = mod.parse_args(["--quick"])
    assert a.samples == 4 and a.horizon["circle"] == mod.QUICK["circle"]
    plan = mod.build_plan(mod.parse_args([]))
    assert {p.samples for p in plan if p.name.startswith("pm")} == {1000}


def strict_json(path):
    def bad(token):
        raise AssertionError(f"{path}: non-standard JSON constant {token}")

    return json.loads(Path(path).read_text(), parse_constant=bad)


@pytest.mark.slow
def test_quick_writes_everything(tmp_path, monkeypatch):
    monkeypatch.setenv("HYRISO_CACHE_DIR", "off")
    mod = load_script()
    out = tmp_path / "repro"
    assert mod.main(["--quick", "--samples", "2", "--chunk", "2", "--out", str(out), "--no-progress"]) == 0
    md = (out / "REPORT.md").read_text()
    res = strict_json(out / "results.json")
    assert "Quick mode" in md and "wall time" in md
    figs = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert set(figs) == set(mod.FIGURES.values())
    for f in figs:
        assert (out / f).read_bytes()[:8] == PNG_MAGIC, f
    for tag in ("nominal", "pm20", "pm50"):
        assert [c["key"] for c in res["claims"][tag]] == ["a", "b", "c"]
        for c in res["claims"][tag]:
            assert c["verdict"] in VERDICTS and f"**{c['verdict']}**" in md
    for k in ("feedforward", "entry", "adaptation", "robust_bound", "gains", "null_space"):
        assert k in res["ablations"], k
    for p in res["parts"]:
        assert (out / "sweeps" / p["name"] / "summary.json").is_file(), p["name"]
    assert res["wall_s"] > 0
    for k in ("gain_ratio", "fixed_gains", "ahat", "centring"):
        assert k in res["failure_mechanisms"], k
    assert "## Errata on the paper" in md and "## Why the adaptive controller fails on some plants" in md
    check_report(out)


# --- the report's numbers, recomputed from the sweeps' chunk files with numpy alone ---------------

STUDY_N1000 = ROOT / "benchmarks" / "reproduction_study_n1000"
_OLD_NAMES = {"rms_error_after_4s": "rms_error_after_transient"}  # chunk files of before manifest version 3


def sweep_arrays(folder):
    """A sweep folder's chunk files (np.load only), concatenated in sample order."""
    files = sorted((Path(folder) / "chunks").glob("chunk_*.npz"))
    assert files, folder
    parts = [dict(np.load(f)) for f in files]
    out = {}
    for k in parts[0]:
        head, _, m = k.rpartition("/")
        out[f"{head}/{_OLD_NAMES.get(m, m)}" if head else k] = np.concatenate([p[k] for p in parts])
    np.testing.assert_array_equal(out["index"], np.arange(out["index"].size))
    return out


def rule(f):
    """The verdict thresholds of hyriso_jax.study (≥ 0.9 / < 0.5), applied to one fraction."""
    return REPRO if f >= 0.9 else NOT if f < 0.5 else PARTLY


def md_rows(md, first=None, second=None):
    """The cells of every markdown table row (optionally: whose first / second cell is given)."""
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in md.splitlines() if line.startswith("|")]
    return [r for r in rows if (first is None or r[0] == first) and (second is None or (len(r) > 1 and r[1] == second))]


def recomputed_conditions(sw, tag):
    """Claims (a) and (b) per sample, from the circle sweeps of ``tag`` (a failed run counts against)."""
    K = "rms_error_after_transient"
    c, f = sw(f"{tag}_circle"), sw(f"{tag}_circle_F")

    def ok(x, ctrl):
        return (x[f"{ctrl}/status"] == 0) & np.isfinite(x[f"{ctrl}/{K}"])

    both = ok(c, "adaptive") & ok(c, "robust")
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = c[f"robust/{K}"] / c[f"adaptive/{K}"]
        g_r = f[f"robust/{K}"] / c[f"robust/{K}"]
        g_a = f[f"adaptive/{K}"] / c[f"adaptive/{K}"]
    return {"ratio in [1/2, 2]": both & (ratio >= 0.5) & (ratio <= 2),
            "ratio in [1/4, 4]": both & (ratio >= 0.25) & (ratio <= 4),
            "robust degrades <= 2x": ok(c, "robust") & ok(f, "robust") & (g_r <= 2),
            "adaptive degrades >= 2x": ok(c, "adaptive") & ok(f, "adaptive") & (g_a >= 2),
            "robust below adaptive with F": ok(f, "robust") & ok(f, "adaptive") & (f[f"robust/{K}"] < f[f"adaptive/{K}"])}


def check_report(out):
    """REPORT.md and results.json of a study folder against the sweeps' chunks: the per-condition
    claims table, n and failures of the feed-forward, entry and gain ablation rows, the failure
    rate per bin of a₂/a₁ and the fixed-gain sweeps."""
    out = Path(out)
    md = (out / "REPORT.md").read_text()
    res = json.loads((out / "results.json").read_text())
    cache = {}

    def sw(name):
        if name not in cache:
            cache[name] = sweep_arrays(out / "sweeps" / name)
        return cache[name]

    # per-condition fractions and verdicts, in the table and in results.json
    for col, tag in enumerate(("nominal", "pm20", "pm50")):
        claims = {c["key"]: c for c in res["claims"][tag]}
        for cond, holds in recomputed_conditions(sw, tag).items():
            f = float(np.mean(holds))
            row = md_rows(md, second=cond)
            assert len(row) == 1, cond
            assert row[0][2 + col] == f"{f:.1%} ({rule(f)})", (tag, cond, row[0])
            claim = claims["a" if cond.startswith("ratio") else "b"]
            assert claim["conditions"][cond] == pytest.approx(f, abs=1e-15)
            assert claim["condition_verdicts"][cond] == rule(f)
        for key in ("a", "b"):  # the merged verdict, from the recomputed fractions
            fr = [float(np.mean(v)) for k, v in recomputed_conditions(sw, tag).items() if k.startswith("ratio") == (key == "a")]
            merged = REPRO if min(fr) >= 0.9 else NOT if max(fr) < 0.5 else PARTLY
            assert claims[key]["verdict"] == merged
    merged = [r for r in md_rows(md) if len(r) > 1 and r[1].startswith("**merged**")]
    assert len(merged) == len(res["claims"]["nominal"])
    for k in (0, 1):
        assert merged[k][2:5] == [f"**{res['claims'][t][k]['verdict']}**" for t in ("nominal", "pm20", "pm50")]

    # n and failures per ablation row: n = plants on which both runs succeeded
    def fail(x, ctrl):
        return x[f"{ctrl}/status"] != 0

    Na = res["ablation_samples"]
    labels = {}
    for folder in sorted((out / "sweeps").glob("abl_gains_*")):
        cfg = json.loads((folder / "manifest.json").read_text())["config"]
        for ctrl in ("adaptive", "robust"):
            labels.setdefault((ctrl, cfg[ctrl][0]), folder.name)
    checked = 0
    for (ctrl, label), part in labels.items():
        if not label.startswith(("lam", "ks")):
            continue
        x, y = sw(part), sw(labels[(ctrl, "paper")])
        n = int((~fail(x, ctrl) & ~fail(y, ctrl)).sum())
        row = md_rows(md, first=f"{ctrl} {label}")
        assert len(row) == 1 and row[0][1] == f"{n} / {Na}", (ctrl, label, row)
        assert row[0][-1] == f"{fail(x, ctrl).mean():.1%} / {fail(y, ctrl).mean():.1%}"
        checked += 1
    assert checked == 8
    ff, scaled, phys = sw("abl_ff_off"), sw("abl_entry_scaled"), sw("pm20_circle_F")
    rows = [r for r in md_rows(md) if r[0] in ("adaptive", "robust") and len(r) in (5, 6) and "→" in r[2]]
    assert [r[0] for r in rows] == ["adaptive", "robust"] * 2  # the feed-forward table, then the entry table
    for k, ctrl in enumerate(("adaptive", "robust")):
        base = sw(labels[(ctrl, "paper")])
        f_ff, f_base, f_sc, f_ph = fail(ff, ctrl), fail(base, ctrl), fail(scaled, ctrl), fail(phys, ctrl)[:Na]
        assert rows[k][1] == f"{int((~f_ff & ~f_base).sum())} / {Na}"
        assert rows[k][5] == f"{f_ff.mean():.1%} / {f_base.mean():.1%}"
        assert rows[2 + k][1] == f"{int((~f_sc & ~f_ph).sum())} / {Na}"
        assert rows[2 + k][4] == f"{f_ph.mean():.1%} / {f_sc.mean():.1%}"

    # the adaptive failures against a₂/a₁: the sampled gains are the chunks' params
    names = json.loads((out / "sweeps" / "pm20_circle" / "manifest.json").read_text())["parameter_names"]
    i1, i2 = names.index("a1"), names.index("a2")
    bins = [r for r in md_rows(md) if r[0].startswith("[") and r[0].endswith(")") and len(r) == 7]
    assert bins
    for col, tag in ((1, "pm20"), (4, "pm50")):
        x = sw(f"{tag}_circle")
        ratio = x["params"][:, i2] / x["params"][:, i1]
        failed = fail(x, "adaptive")
        total = 0
        for r in bins:
            lo, hi = (float(v) if v != "∞" else np.inf for v in r[0][1:-1].split(", "))
            m = (ratio >= lo) & (ratio < hi)
            assert r[col] == str(int(m.sum())), (tag, r)
            if m.any():
                assert r[col + 1] == str(int(failed[m].sum())) and r[col + 2] == f"{failed[m].mean():.1%}", (tag, r)
            total += int(m.sum())
        assert total == x["params"].shape[0]
    # the fixed-gain sweeps: the same plants as pm20_circle but for a₁, a₂
    pm20 = sw("pm20_circle")
    other = [k for k in range(len(names)) if k not in (i1, i2)]
    for p in res["parts"]:
        if not p.get("gains"):
            continue
        x = sw(p["name"])
        n = x["params"].shape[0]
        np.testing.assert_array_equal(x["params"][:, other], pm20["params"][:n, other])
        np.testing.assert_array_equal(x["params"][:, [i1, i2]], np.broadcast_to([v for _, v in p["gains"]], (n, 2)))
        row = md_rows(md, first=f"`{p['name']}`")
        assert len(row) == 1
        f_x, f_b = fail(x, "adaptive"), fail(pm20, "adaptive")[:n]
        assert row[0][2:7] == ["yes", str(n), f"{int(f_x.sum())} ({f_x.mean():.1%})", f"{int(f_b.sum())} ({f_b.mean():.1%})",
                               str(int((f_x & f_b).sum()))]


def test_committed_report_numbers_recomputed():
    """The committed N = 1000 report against its own sweep folders (numpy only, no simulation)."""
    check_report(STUDY_N1000)


def test_sampled_parameters_are_a_function_of_seed_and_index():
    """A sweep's ``params`` are the uncertainty model's draw for (seed, i) (``sample_scenario`` of
    ``sample_key(seed, i)``, as in every batch): the committed ±20 % circle plants, and the
    fixed-gain sweep's plants, equal to them but for a₁ = a₂ = 2."""
    from hyriso_jax.uncertainty import make_uncertainty, sample_key

    sc = load_paper_runs(ROOT / "configs" / "paper")["circle_adaptive"].scenario
    robot = sc.plant
    pm20 = sweep_arrays(STUDY_N1000 / "sweeps" / "pm20_circle")["params"]
    eq = sweep_arrays(STUDY_N1000 / "sweeps" / "pm20_circle_equal_gains_2")["params"]
    default = {"dist": "uniform_rel", "rel": 0.2}
    equal = robot.replace(a1=2.0, a2=2.0)
    cases = ((make_uncertainty(robot, default=default), sc, pm20),
             (make_uncertainty(equal, {"a1": {"dist": "uniform_rel", "rel": 0.0}, "a2": {"dist": "uniform_rel", "rel": 0.0}},
                               default=default),
              eqx.tree_at(lambda s: s.plant, sc, equal), eq))
    for i in (0, 8, 517, 999):  # sample 8 failed in pm20_circle (adaptive)
        for model, nominal, ref in cases:
            r = model.sample_scenario(sample_key(0, i), nominal).plant
            got = np.concatenate([np.asarray(r.lengths), np.asarray(r.values), np.asarray(r.gains)])
            np.testing.assert_array_equal(got, ref[i], err_msg=f"sample {i}")
    # within ±20 % of the paper's values; the lengths L1..L4 are never sampled
    nominal = np.concatenate([np.asarray(robot.values), np.asarray(robot.gains)])
    assert np.all((pm20[:, 4:] >= 0.8 * nominal) & (pm20[:, 4:] <= 1.2 * nominal))
    assert np.all(pm20[:, :4] == np.asarray(robot.lengths)) and np.all(np.ptp(pm20[:, 4:], axis=0) > 0.38 * nominal)
