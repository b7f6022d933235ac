"""The ``hyriso`` command line (hyriso_jax.cli.main) and the paper layer (hyriso_jax.paper):
``run`` outputs, errors before any output, the claim verdicts (``reproduce --quick`` end to end is
in test_paper_batch.py)."""

import jax

jax.config.update("jax_enable_x64", True)

import json  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hyriso_jax import cli  # noqa: E402
from hyriso_jax.metrics import SCALAR_METRICS  # noqa: E402
from hyriso_jax.paper import RUN_NAMES, VERDICTS, judge_claims  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "paper"
# the disturbed adaptive circle: an adaptive run (so its controller state Θ̂ is saved) whose compile is shared with
# the disturbance test of tests/test_closed_loop.py (same structure and solver config)
RUN_CONFIG = CONFIGS / "circle_adaptive_disturbed.toml"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    """The CLI turns on JAX's persistent compilation cache in ~/.cache; keep the tests hermetic."""
    monkeypatch.setenv("HYRISO_CACHE_DIR", "off")


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    mp = pytest.MonkeyPatch()
    mp.setenv("HYRISO_CACHE_DIR", "off")
    try:
        code = cli.main(["run", str(RUN_CONFIG), "--out", str(out), "--horizon", "1.0"])
    finally:
        mp.undo()
    return code, out


def test_run_exit_code_and_files(cli_run):
    code, out = cli_run
    assert code == 0
    for f in ("summary.json", "trajectory.npz", "pose.png", "error.png"):
        assert (out / f).is_file(), f
    for f in ("pose.png", "error.png"):
        assert (out / f).read_bytes()[:8] == PNG_MAGIC


def test_run_summary_has_metrics(cli_run):
    _, out = cli_run
    summary = json.loads((out / "summary.json").read_text())
    assert summary["name"] == "circle_adaptive_disturbed"
    m = summary["metrics"]
    for k in SCALAR_METRICS:
        assert k in m, k
    assert m["status"] == 0 and m["status_name"] == "success"
    assert m["t_end"] == pytest.approx(1.0)
    assert m["min_obstacle_distance"] == "inf"  # no obstacles: inf written as a string (standard JSON)
    assert len(m["final_controller_state"]) == 13
    assert 0 < m["rms_error"] < 0.2


def test_run_trajectory_arrays(cli_run):
    _, out = cli_run
    with np.load(out / "trajectory.npz") as z:
        arrays = {k: z[k] for k in z.files}
    for k in ("t", "q", "qd", "x", "xd", "e", "p", "controller_state"):
        assert k in arrays, k
    t = arrays["t"]
    n = t.shape[0]
    assert n == 2401  # the file's save grid, over the --horizon override
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.0)
    assert arrays["q"].shape == arrays["qd"].shape == arrays["p"].shape == (n, 4)
    assert arrays["x"].shape == arrays["xd"].shape == arrays["e"].shape == (n, 2)
    assert arrays["controller_state"].shape == (n, 13)
    np.testing.assert_allclose(arrays["controller_state"][0], 0.05)  # Θ̂(0) = Θ₀
    np.testing.assert_allclose(arrays["e"], arrays["x"] - arrays["xd"], atol=1e-12)
    np.testing.assert_allclose(arrays["q"][0], [-np.pi / 16, -np.pi / 6, np.pi / 5, np.pi / 3])
    w = 0.25 * np.pi
    np.testing.assert_allclose(arrays["xd"], np.stack([-0.75 + 1.75 * np.sin(w * t), 2.5 + np.cos(w * t)], 1), atol=1e-12)


def _bad_config(tmp_path):
    text = (CONFIGS / "_circle.toml").read_text() + "\n[controller]\nkind = \"adaptive\"\nlam = -1.0\n"
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def test_run_malformed_config_exit_2_and_no_output(tmp_path, capsys):
    out = tmp_path / "out"
    code = cli.main(["run", str(_bad_config(tmp_path)), "--out", str(out), "--horizon", "1.0"])
    assert code == 2
    err = capsys.readouterr().err
    assert "hyriso: error:" in err and "controller.lam" in err and "bad.toml" in err
    assert not out.exists()


def test_run_unknown_kind_exit_2(tmp_path, capsys):
    path = tmp_path / "kind.toml"
    path.write_text((CONFIGS / "_circle.toml").read_text() + "\n[controller]\nkind = \"lqr\"\n")
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "controller.kind" in err and "'lqr'" in err
    assert not out.exists()


def test_run_missing_file_exit_2(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["run", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("horizon", ["-1", "0", "inf", "nan"])
def test_run_rejects_a_non_positive_or_non_finite_horizon(tmp_path, horizon):
    out = tmp_path / "out"
    with pytest.raises(SystemExit, match=r"--horizon: expected a finite number > 0, got"):
        cli.main(["run", str(CONFIGS / "circle_adaptive.toml"), "--out", str(out), "--horizon", horizon])
    assert not out.exists()


def test_describe(capsys):
    assert cli.main(["describe"]) == 0
    text = capsys.readouterr().out
    assert "paper_2R2S" in text and "α = 4" in text and "β = 13" in text


def test_describe_unknown_robot_exit_2(capsys):
    assert cli.main(["describe", "no_such_robot"]) == 2
    assert "hyriso: error:" in capsys.readouterr().err


# --- claim verdicts ------------------------------------------------------------------------------------


def metric_table(ad=0.010, rb=0.012, ad_dist=0.050, rb_dist=0.013, collided=(True, True, False, False)):
    """Metrics of the eight runs; ``collided`` for lines_adaptive, lines_robust, and their _subtask runs."""
    key = "rms_error_after_transient"
    m = {n: {key: 0.01, "collided": False, "min_obstacle_distance": float("inf")} for n in RUN_NAMES}
    m["circle_adaptive"][key], m["circle_robust"][key] = ad, rb
    m["circle_adaptive_disturbed"][key], m["circle_robust_disturbed"][key] = ad_dist, rb_dist
    for n, c in zip(("lines_adaptive", "lines_robust", "lines_adaptive_subtask", "lines_robust_subtask"), collided):
        m[n]["collided"] = c
        m[n]["min_obstacle_distance"] = 0.03 if c else 0.45
    return m


def test_claim_c_whole_body_condition():
    """The eight runs' claim (c) lists the whole-body condition of each controller on its own; it
    fails when the robot's body comes within r although the three points stay clear; metrics
    without it (from before it) leave it out of the verdict."""
    m = metric_table()
    claim = judge_claims(m)[2]
    assert claim.verdict == "reproduced" and claim.conditions["adaptive whole body clear of r with subtask"] is None
    assert "whole body not computed" in claim.evidence
    for n in RUN_NAMES:
        m[n].update(body_collided=m[n]["collided"], min_body_distance=0.02 if m[n]["collided"] else 0.35)
    assert judge_claims(m)[2].verdict == "reproduced"
    m["lines_robust_subtask"].update(body_collided=True, min_body_distance=0.123)
    claim = judge_claims(m)[2]
    assert claim.verdict == "partly"
    assert claim.conditions == {"adaptive collides without subtask": True, "adaptive clear of r with subtask": True,
                                "adaptive whole body clear of r with subtask": True,
                                "robust collides without subtask": True, "robust clear of r with subtask": True,
                                "robust whole body clear of r with subtask": False}
    assert "whole body with subtask 0.123 m (collides)" in claim.evidence


def verdicts(m):
    claims = judge_claims(m)
    assert [c.key for c in claims] == ["a", "b", "c"]
    return {c.key: c.verdict for c in claims}


def test_claims_all_hold():
    assert verdicts(metric_table()) == {"a": "reproduced", "b": "reproduced", "c": "reproduced"}


def test_claims_all_fail():
    m = metric_table(ad=0.01, rb=0.2, ad_dist=0.011, rb_dist=1.0, collided=(False, False, True, True))
    # (a) ratio 20; (b) robust degrades 5x, adaptive 1.1x, robust worse under F; (c) every flag inverted
    assert verdicts(m) == {"a": "not reproduced", "b": "not reproduced", "c": "not reproduced"}


def test_claims_partly():
    m = metric_table(ad=0.01, rb=0.03, ad_dist=0.05, rb_dist=0.09, collided=(True, False, False, False))
    # (a) ratio 3 ∈ [1/4, 4]; (b) adaptive degrades 5x, but robust 3x and worse under F; (c) 3 of 4
    assert verdicts(m) == {"a": "partly", "b": "partly", "c": "partly"}


def test_claim_a_tie_is_reproduced():
    m = metric_table(ad=0.0123, rb=0.0123)
    claim = judge_claims(m)[0]
    assert claim.verdict == "reproduced" and "ratio 1" in claim.evidence


@pytest.mark.parametrize("ratio, verdict", [(2.0, "reproduced"), (0.5, "reproduced"), (2.01, "partly"),
                                            (0.25, "partly"), (4.0, "partly"), (4.01, "not reproduced"),
                                            (0.2, "not reproduced")])
def test_claim_a_bounds(ratio, verdict):
    assert verdicts(metric_table(ad=1.0, rb=1.0 * ratio))["a"] == verdict


def test_claim_b_boundaries_inclusive():
    # robust degrades exactly 2x, adaptive exactly 2x, robust still below adaptive under F
    m = metric_table(ad=0.25, rb=0.125, ad_dist=0.5, rb_dist=0.25)
    assert verdicts(m)["b"] == "reproduced"


def test_claims_evidence_quotes_numbers():
    claims = judge_claims(metric_table())
    assert "0.01" in claims[0].evidence and "0.012" in claims[0].evidence
    assert "5x" in claims[1].evidence
    assert "0.03" in claims[2].evidence and "0.45" in claims[2].evidence
    assert all(c.verdict in VERDICTS for c in claims)


# reproduce --quick end to end: tests/test_paper_batch.py (one run of it checks the numbers and the files)
