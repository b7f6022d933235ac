"""``hyriso gallery`` and its scenarios beyond the paper: the vertical plane and joint limits.

- The vertical-plane configs are the paper's circle runs with only gravity and the joint-centring
  term changed, and the vertical robot file is the paper's robot with only gravity changed.
- The joint-limit scenario, end to end through the CLI on the full 45 s horizon: without the
  subtask a bending angle leaves [−2, 2] rad, with it neither does and the tip converges;
  checked on the written trajectories (not on the library's own violation metric), and the
  verdict in gallery.json agrees.
- Run again, the gallery reads every finished run back instead of running it, and writes the
  same gallery.json; a run whose fingerprint differs runs again.
- The claim rule on hand-made tables, and bad input refused before anything is written.
"""

import dataclasses
import json

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax import gallery as G  # noqa: E402
from hyriso_jax.cli import main  # noqa: E402
from hyriso_jax.config import load_robot, load_run  # noqa: E402


def test_vertical_robot_is_the_paper_robot_with_gravity():
    v, p = load_robot("robots/paper_2R2S_vertical"), hj.paper_robot()
    np.testing.assert_array_equal(np.asarray(v.gravity), [0.0, -9.81])
    assert v.structure.name == "paper_2R2S_vertical"
    assert dataclasses.replace(v.structure, name=p.structure.name) == p.structure
    np.testing.assert_array_equal(np.asarray(v.values), np.asarray(p.values))
    np.testing.assert_array_equal(np.asarray(v.lengths), np.asarray(p.lengths))


@pytest.mark.parametrize("name", ["circle_adaptive", "circle_robust", "circle_adaptive_disturbed", "circle_robust_disturbed"])
def test_vertical_runs_are_the_paper_runs_with_gravity_and_centring(name):
    v, p = load_run(f"extended/vertical_{name}").scenario, load_run(f"paper/{name}").scenario
    (st,) = v.subtasks
    assert isinstance(st, hj.JointCentring) and float(st.weight) == 1.0
    np.testing.assert_array_equal(np.asarray(st.center), np.asarray(p.q0))
    same = eqx.tree_at(lambda s: (s.plant.gravity, s.subtasks), v, (p.plant.gravity, p.subtasks))
    a, b = (jax.tree.leaves(eqx.filter(x, eqx.is_array)) for x in (same, p))
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert dataclasses.replace(v.plant.structure, name=p.plant.structure.name) == p.plant.structure
    assert (type(v.controller), type(v.reference), type(v.disturbance)) == (type(p.controller), type(p.reference),
                                                                          type(p.disturbance))


def _table(**metrics):
    return {c: {k: np.asarray(v, float) for k, v in metrics.items()} for c in G.CONTROLLERS}


def test_judge_limits_rule():
    ok = _table(status=[0, 0], joint_limit_violation=[0.0, 0.0], final_error=[1e-3, 2e-3])
    off = _table(status=[0, 0], joint_limit_violation=[0.5, 0.0], final_error=[1e-3, 1e-3])
    c = G.judge_limits(off, ok)
    assert c["conditions"]["adaptive exceeds the limits without subtask"] == 0.5
    assert c["conditions"]["robust within the limits with subtask"] == 1.0
    assert c["verdict"] == "partly"
    assert G.judge_limits(_table(status=[0], joint_limit_violation=[0.1], final_error=[0.0]),
                          _table(status=[0], joint_limit_violation=[0.0], final_error=[0.005]))["verdict"] == "reproduced"
    # a failed run counts against its conditions; a far final error against tracking
    c = G.judge_limits(_table(status=[0], joint_limit_violation=[0.1], final_error=[0.0]),
                       _table(status=[3], joint_limit_violation=[0.0], final_error=[0.5]))
    assert c["conditions"]["adaptive within the limits with subtask"] == 0.0
    assert c["verdict"] == "partly"


def test_judge_collision_rule():
    """The spatial claim: collided without, clear with, tracking with; a failed run counts against."""
    off = _table(status=[0, 0], body_collided=[True, False], min_body_clearance=[-0.1, 0.05],
                 rms_error_after_transient=[0.05, 0.05])
    on = _table(status=[0, 0], body_collided=[False, False], min_body_clearance=[0.1, 0.2],
                rms_error_after_transient=[0.05, 0.3])
    c = G.judge_collision(off, on)
    assert c["conditions"]["adaptive collides without subtask"] == 0.5
    assert c["conditions"]["robust clear of the sphere with subtask"] == 1.0
    assert c["conditions"][f"adaptive tracks with subtask (RMS error after the transient <= {G.SPATIAL_TRACKING:g} m)"] == 0.5
    assert c["verdict"] == "partly"
    assert c["evidence"]["adaptive"]["min_clearance_with"] == pytest.approx(0.1)
    one = dict(status=[0], rms_error_after_transient=[0.02])
    assert G.judge_collision(_table(body_collided=[True], min_body_clearance=[-0.1], **one),
                             _table(body_collided=[False], min_body_clearance=[0.1], **one))["verdict"] == "reproduced"
    c = G.judge_collision(_table(body_collided=[True], min_body_clearance=[-0.1], **one),
                          _table(status=[3], body_collided=[False], min_body_clearance=[0.1], rms_error_after_transient=[0.02]))
    assert c["conditions"]["adaptive clear of the sphere with subtask"] == 0.0


def test_cli_gallery_parts_are_the_library_s():
    from hyriso_jax.cli import GALLERY_PARTS

    assert GALLERY_PARTS == G.PARTS


def test_gallery_refuses_bad_input_before_writing(tmp_path):
    with pytest.raises(ValueError, match="gallery parts: unknown \\['planets'\\].*allowed: \\['fig1', 'vertical', 'limits', 'spatial'\\]"):
        G.gallery(tmp_path / "a", parts=("limits", "planets"))
    with pytest.raises(ValueError, match="gallery samples: expected a whole number >= 0"):
        G.gallery(tmp_path / "b", samples=-1)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    with pytest.raises(SystemExit):
        main(["gallery", "--parts", "planets", "--out", str(tmp_path / "c")])
    assert not (tmp_path / "c").exists()


def test_joint_limit_scenario_through_the_cli(tmp_path, monkeypatch):
    monkeypatch.setenv("HYRISO_CACHE_DIR", "off")
    out = tmp_path / "g"
    assert main(["gallery", "--parts", "limits", "--samples", "0", "--no-progress", "--out", str(out)]) == 0
    lim = load_run("extended/lines_adaptive_limits").scenario.limits
    lo, hi = np.asarray(lim.q_min)[2:], np.asarray(lim.q_max)[2:]
    np.testing.assert_array_equal(lo, [-2.0, -2.0])
    np.testing.assert_array_equal(hi, [2.0, 2.0])
    assert lim.active == (False, False, True, True)
    for c in G.CONTROLLERS:
        without = np.load(out / "runs" / f"lines_{c}_limits" / "trajectory.npz")
        with_ = np.load(out / "runs" / f"lines_{c}_limits_subtask" / "trajectory.npz")
        th_off, th_on = without["q"][:, 2:], with_["q"][:, 2:]
        assert np.all(np.isfinite(th_on)) and with_["t"][-1] == pytest.approx(45.0)
        assert np.max(th_off - hi) > 0.5 or np.max(lo - th_off) > 0.5, c  # far outside, not by rounding
        assert np.all((th_on >= lo) & (th_on <= hi)), c
        assert np.linalg.norm(with_["e"][-1]) <= G.FINAL_ERROR, c
        # and the tracking converged: the last 5 s within 2 cm of the reference all along
        tail = with_["t"] >= 40.0
        assert np.max(np.linalg.norm(with_["e"][tail], axis=1)) < 0.02, c
    res = json.loads((out / "gallery.json").read_text())
    claim = res["parts"]["limits"]["claims"]["limits"]
    assert claim["verdict"] == "reproduced", claim
    for f in ("limits_poses.png", "limits_errors.png", "limits_angles.png", "gallery.md"):
        assert (out / f).stat().st_size > 0, f
    assert "**reproduced**" in (out / "gallery.md").read_text()

    # resumed: every run is read back (nothing executes) and gallery.json is the same but the wall time
    def refuse(runs, *a, **k):
        if runs:
            raise AssertionError("a finished run was executed again")
        return (r for r in ())

    monkeypatch.setattr(G, "execute_each", refuse)
    G.gallery(out, parts=("limits",), samples=0, progress=False)
    again = json.loads((out / "gallery.json").read_text())
    assert {**again, "wall_s": 0} == {**res, "wall_s": 0}
    # a run whose config changed is not read back: its mark no longer matches
    (out / "runs" / "lines_adaptive_limits" / "fingerprint.txt").write_text("0" * 64)
    with pytest.raises(AssertionError, match="executed again"):
        G.gallery(out, parts=("limits",), samples=0, progress=False)


def test_the_committed_gallery_verdicts_follow_from_its_data():
    """benchmarks/gallery_n64: every verdict and condition fraction of gallery.json, recomputed
    by the rules from the runs' metrics it records and from the sweeps' committed chunks."""
    from pathlib import Path

    from hyriso_jax.config import load_sweep
    from hyriso_jax.study import table_from_results
    from hyriso_jax.sweep import fingerprint, load_results

    where = Path(__file__).resolve().parents[1] / "benchmarks" / "gallery_n64"
    res = json.loads((where / "gallery.json").read_text())
    assert set(res["parts"]) == set(G.PARTS) and res["samples"] == 64 and not res["quick"]
    for part, e in res["parts"].items():
        assert set(e["metrics"]) == set(G._run_names(part))
        again = G._claims(part, G._run_tables(part, e["metrics"]))
        tables = {}
        for key, cfg_name in G.SWEEPS[part].items():
            cfg = load_sweep(cfg_name, samples=64, chunk=16)
            folder = where / "sweeps" / cfg.name
            manifest = json.loads((folder / "manifest.json").read_text())
            if jax.default_backend() == "cpu":  # (the layout "auto" stands for, hashed too, is the CPU's)
                assert manifest["fingerprint"] == fingerprint(cfg), cfg.name  # the shipped config as it is today
            flat = load_results(folder)
            np.testing.assert_array_equal(flat["index"], np.arange(64))
            tables[key] = table_from_results(flat, list(cfg.controllers))
        for mine, theirs in ((again, e["claims"]), (G._claims(part, tables), e.get("sweep_claims", {}))):
            assert set(mine) == set(theirs), part
            for k, c in mine.items():
                assert c["verdict"] == theirs[k]["verdict"], (part, k)
                assert c["conditions"] == pytest.approx(theirs[k]["conditions"], nan_ok=True), (part, k)
    assert res["parts"]["limits"]["sweep_claims"]["limits"]["verdict"] == "reproduced"


def test_a_resumed_run_reads_nonfinite_metrics_back_as_numbers(tmp_path):
    """summary.json holds inf/NaN as strings; a run read back has them as floats again, as a
    fresh run has them (the claims compare numbers)."""
    from hyriso_jax.runner import run_fingerprint

    rc = load_run("extended/lines_adaptive_limits")
    where = tmp_path / "run"
    where.mkdir()
    n = 5
    q = np.tile(np.asarray(rc.scenario.q0), (n, 1))
    np.savez(where / "trajectory.npz", t=np.linspace(0, 1, n), q=q, qd=np.zeros_like(q))
    (where / "summary.json").write_text(json.dumps({"name": rc.name, "metrics": {
        "status": 3, "status_name": "runaway", "final_error": "nan", "min_obstacle_distance": "inf"}}))
    (where / "fingerprint.txt").write_text(run_fingerprint(rc))
    m, arrays = G._read_back(where, rc)
    assert np.isnan(m["final_error"]) and m["min_obstacle_distance"] == np.inf and m["status_name"] == "runaway"
    assert arrays["shapes"].shape[0] == 8 and np.all(np.isfinite(arrays["shapes"]))


def test_a_folder_with_another_sweep_is_refused_before_anything_runs(tmp_path):
    from hyriso_jax.sweep import SweepError

    man = tmp_path / "sweeps" / "lines_limits_pm20" / "manifest.json"
    man.parent.mkdir(parents=True)
    man.write_text(json.dumps({"fingerprint": "0" * 64}))
    with pytest.raises(SweepError, match="holds a different sweep"):
        G.gallery(tmp_path, parts=("limits",), samples=4, progress=False)
    assert not (tmp_path / "runs").exists()
