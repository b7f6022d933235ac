"""vjpparts.py with two more parts: "ref" (kinematics + reference signals) and "ctrl" (those + the
adaptive law); run as `python vjpparts2.py ref ctrl`."""
import os
ADD = '''
from hyriso_jax.controllers import reference_signals_unrolled, ControlInputs
def part2(name, y):
    yy = yunr(y)
    q, qd = yy["q"], yy["qd"]
    ql, qdl = _u.unstack(q), _u.unstack(qd)
    ctrl, plant = sc.controller, sc.plant
    ck = _u.barrier(model.kinematics(plant, ql, qdl))
    rs = _u.barrier(reference_signals_unrolled(ctrl, plant, sc.reference, sc.subtasks, jnp.asarray(0.3), q, qd, ck))
    if name == "ref":
        return ravel_pytree(rs)[0]
    s_ = [qdl[j] - rs.v[j] for j in range(n)]
    p_, rate = ctrl.control(ControlInputs(jnp.asarray(0.3), plant, ql, qdl, ck, rs, s_), yy.get("xc"))
    if isinstance(p_, jax.Array):
        p_ = _u.unstack(p_)
    return ravel_pytree((_u.stack(p_, ql[0]), rate))[0]
_part = part
def part(name, y):
    return part2(name, y) if name in ("ref", "ctrl") else _part(name, y)
'''
src = open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "vjpparts.py")).read()
exec(src.replace("def loopv(y, name):", ADD + "def loopv(y, name):", 1))
