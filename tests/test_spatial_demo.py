"""The spatial demonstration (configs/spatial/, issue #28): spatial_2R2S tracks a helix that winds
around a sphere.  The collision claim under each law: without the obstacle subtask some part of
the arm comes inside the sphere's safe distance r, with it the whole arm stays outside, and both
runs succeed and track.  The run goes through ``runner.execute``, what ``hyriso run`` calls.

"Without" is the subtask at weight 0 (ψ = −0·∇f = 0, the loop of ``subtask = false``), so that
the two runs of a law share one compiled program; the horizon is cut to 3.5 s (the arm meets the
sphere at about 2.5 s).  Cost: one compile per law, about 30 s each.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import numpy as np
import pytest

from hyriso_jax.config import load_run
from hyriso_jax.runner import execute, with_horizon


def test_the_demonstration_configs_differ_only_by_the_subtask():
    """helix_L and helix_L_subtask: the same plant, reference, obstacle and gains, and the second
    has the obstacle (and nothing else) as its subtask."""
    for law in ("adaptive", "robust"):
        off, on = load_run(f"spatial/helix_{law}").scenario, load_run(f"spatial/helix_{law}_subtask").scenario
        assert off.subtasks == () and len(on.subtasks) == 1 and on.subtasks[0] is on.obstacles
        same = eqx.tree_at(lambda s: s.subtasks, on, ())
        assert jax.tree.all(jax.tree.map(lambda a, b: bool(np.array_equal(a, b)), same, off))


@pytest.mark.parametrize("law", ["adaptive", "robust"])
def test_collision_claim_with_and_without_the_subtask(law):
    rc = with_horizon(load_run(f"spatial/helix_{law}_subtask"), 3.5, 141)
    off = dataclasses.replace(rc, scenario=eqx.tree_at(lambda s: s.subtasks, rc.scenario, (rc.scenario.obstacles.switched_off(),)))
    with_, without = execute(rc).metrics, execute(off).metrics
    for m in (with_, without):
        assert m["status_name"] == "success" and m["t_end"] == pytest.approx(3.5)
        assert m["min_body_distance"] <= m["min_obstacle_distance"] + 1e-12  # the points lie on the links
    assert without["body_collided"] and without["min_body_clearance"] < -0.02, without["min_body_clearance"]
    assert not with_["body_collided"] and with_["min_body_clearance"] > 0.02, with_["min_body_clearance"]
    # the subtask acts in the null space: the tip keeps to the helix (‖e‖ ≤ 0.3 m over the run)
    assert with_["final_error"] < 0.2 and with_["rms_error"] < 0.3, (with_["final_error"], with_["rms_error"])
