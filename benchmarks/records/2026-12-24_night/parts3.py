import os, sys
REC = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "2026-12-24_evening")
ADD = '''
from hyriso_jax.controllers import reference_signals_unrolled, ControlInputs, damped_pinv_unrolled
import hyriso_jax.controllers as CC
def part3(name, y):
    yy = yunr(y)
    q, qd = yy["q"], yy["qd"]
    ql, qdl = _u.unstack(q), _u.unstack(qd)
    ctrl, plant = sc.controller, sc.plant
    ck = _u.barrier(model.kinematics(plant, ql, qdl))
    x, J, Jdot = model.tip(plant, ck)
    if name == "tip":
        return ravel_pytree((x, J, Jdot))[0]
    x, J, Jdot = _u.barrier((x, J, Jdot))
    if name == "pinv":
        return ravel_pytree(damped_pinv_unrolled(J, ctrl.pinv_threshold, ctrl.pinv_max_damping))[0]
    if name == "pinvjvp":
        f = lambda J: damped_pinv_unrolled(J, ctrl.pinv_threshold, ctrl.pinv_max_damping)
        return ravel_pytree(jax.jvp(f, (J,), (Jdot,)))[0]
    rs = _u.barrier(reference_signals_unrolled(ctrl, plant, sc.reference, sc.subtasks, jnp.asarray(0.3), q, qd, ck))
    return ravel_pytree(rs)[0]
_part3 = part
def part(name, y):
    return part3(name, y) if name in ("tip", "pinv", "pinvjvp", "ref3") else _part3(name, y)
'''
src = open(os.path.join(REC, "vjpparts.py")).read()
src = src.replace('os.path.join(os.path.dirname(os.path.abspath(__file__)), "rhs2.py")', repr(os.path.join(REC, "rhs2.py")))
exec(src.replace("def loopv(y, name):", ADD + "def loopv(y, name):", 1))
