import os, sys
REC = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "2026-12-24_evening")
ADD = '''
from hyriso_jax.controllers import reference_signals_unrolled, damped_pinv_unrolled, _fill
from hyriso_jax.references import reference_velocity
def part4(name, y):
    yy = yunr(y)
    q, qd = yy["q"], yy["qd"]
    ql, qdl = _u.unstack(q), _u.unstack(qd)
    ctrl, plant, reference = sc.controller, sc.plant, sc.reference
    ck = _u.barrier(model.kinematics(plant, ql, qdl))
    x, J, Jdot = model.tip(plant, ck)
    x = [_fill(z, q) for z in x]
    J = [[_fill(z, q) for z in row] for row in J]
    Jdot = [[_fill(z, q) for z in row] for row in Jdot]
    x, J, Jdot = _u.barrier((x, J, Jdot))
    dim = 2
    t = jnp.asarray(0.3)
    xdot = [_u.dot(J[c], qdl) for c in range(dim)]
    lam = [[ctrl.lam[c, d] for d in range(dim)] for c in range(dim)]
    def v_fn(t_, x_, J_):
        xd, xd_dot = reference_velocity(reference, t_)
        e = [x_[c] - xd[c] for c in range(dim)]
        Jp, smin, mu2 = damped_pinv_unrolled(J_, ctrl.pinv_threshold, ctrl.pinv_max_damping)
        task = [-(lam[c][0] * e[0] + lam[c][1] * e[1]) + xd_dot[c] for c in range(2)]
        v = [_u.dot(Jp[j], task) for j in range(n)]
        return v, (xd, e, smin, mu2)
    if name == "vonly":
        return ravel_pytree(v_fn(t, x, J))[0]
    if name == "vjvp":
        return ravel_pytree(jax.jvp(v_fn, (t, x, J), (jnp.ones_like(t), xdot, Jdot)))[0]
    if name == "vjvp_x":   # t's tangent handled outside: reference's derivatives precomputed
        xd, xd_dot = reference_velocity(reference, t)
        xdd = jax.jvp(lambda t: reference_velocity(reference, t)[1], (t,), (jnp.ones_like(t),))[1]
        def v2(x_, J_, xd_, xdd_):
            e = [x_[c] - xd_[c] for c in range(dim)]
            Jp, smin, mu2 = damped_pinv_unrolled(J_, ctrl.pinv_threshold, ctrl.pinv_max_damping)
            task = [-(lam[c][0] * e[0] + lam[c][1] * e[1]) + xdd_[c] for c in range(2)]
            return [_u.dot(Jp[j], task) for j in range(n)], (e, smin, mu2)
        return ravel_pytree(jax.jvp(v2, (x, J, list(xd), list(xd_dot)), (xdot, Jdot, list(xd_dot), list(xdd))))[0]
    if name == "vman":     # a = dJ+ . task + J+ . dtask
        xd, xd_dot = reference_velocity(reference, t)
        xdd = jax.jvp(lambda t: reference_velocity(reference, t)[1], (t,), (jnp.ones_like(t),))[1]
        f = lambda J_: damped_pinv_unrolled(J_, ctrl.pinv_threshold, ctrl.pinv_max_damping)
        (Jp, smin, mu2), (dJp, _, _) = jax.jvp(f, (J,), (Jdot,))
        e = [x[c] - xd[c] for c in range(dim)]
        de = [xdot[c] - xd_dot[c] for c in range(dim)]
        task = [-(lam[c][0] * e[0] + lam[c][1] * e[1]) + xd_dot[c] for c in range(2)]
        dtask = [-(lam[c][0] * de[0] + lam[c][1] * de[1]) + xdd[c] for c in range(2)]
        v = [_u.dot(Jp[j], task) for j in range(n)]
        a = [_u.dot(dJp[j], task) + _u.dot(Jp[j], dtask) for j in range(n)]
        return ravel_pytree((v, a, e, smin, mu2))[0]
_part = part
def part(name, y):
    return part4(name, y) if name in ("vonly", "vjvp", "vjvp_x", "vman") else _part(name, y)
'''
src = open(os.path.join(REC, "vjpparts.py")).read()
src = src.replace('os.path.join(os.path.dirname(os.path.abspath(__file__)), "rhs2.py")', repr(os.path.join(REC, "rhs2.py")))
exec(src.replace("def loopv(y, name):", ADD + "def loopv(y, name):", 1))
