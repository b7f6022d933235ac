"""An independent derivation of a spatial chain's dynamics, for the tests: no hyriso_jax code.

Kinematics by the product of exponentials: a revolute joint is ``expm`` of its twist ``(u q, 0)``,
a rigid link the translation ``L e_z``, a constant-curvature soft segment ``expm`` of the
se(3) twist ``(ω, v) = ((−θy, θx, 0), (0, 0, L))`` (unit body velocity along the tangent, constant
body curvature, no twist), all as 4 × 4 homogeneous matrices through a Taylor-series matrix
exponential (the library uses Rodrigues' closed forms instead).  The soft tip is also available as the
numerical arc integral ``∫₀ᴸ R(s) e_z ds`` (Gauss–Legendre), with ``R(s) = expm(s/L [w]×)``.

The kinetic energy uses the bodies' *body-frame* angular velocities ``Rᵀ Ṙ`` and constant
body-frame inertia tensors; M is its Hessian in q̇, C the Christoffel symbols of M written out
index by index, G the gradient of the potential energy.

A chain is described by plain tuples (see :func:`make_chain`), in the library's conventions:
link by link, the joint angle then θx, θy; motors at revolute joints (not on link 1), masses at
rigid centroids and soft chord centres, m* at the tip.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg


def expm(A, order: int = 12, squarings: int = 6):
    """The matrix exponential by its Taylor series with scaling and squaring (fixed order: a
    small graph to differentiate three times); for the ‖A‖ ≤ 5 here, exact to rounding."""
    B = A / 2.0**squarings
    term = jnp.eye(A.shape[0], dtype=A.dtype)
    out = term
    for k in range(1, order + 1):
        term = term @ B / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def _hat(w, v):
    z = jnp.zeros((), jnp.result_type(w[0], v[0], 1.0))
    W = jnp.stack([jnp.stack([z, -w[2], w[1], v[0]]), jnp.stack([w[2], z, -w[0], v[1]]),
                   jnp.stack([-w[1], w[0], z, v[2]]), jnp.stack([z, z, z, z])])
    return W


def make_chain(links, end_effector_mass=0.0, gravity=(0.0, 0.0, 0.0)):
    """``links``: dicts with kind ("rigid"/"soft"), axis (3 numbers or None: fixed), length,
    mass, inertia, axial_inertia, motor_mass, stiffness, damping."""
    return {"links": links, "mee": end_effector_mass, "g": np.asarray(gravity, float)}


def _variables(chain):
    out, k = [], 0
    for ln in chain["links"]:
        j = None
        if ln.get("axis") is not None:
            j, k = k, k + 1
        b = None
        if ln["kind"] == "soft":
            b, k = (k, k + 1), k + 2
        out.append((j, b))
    return out, k


def n_vars(chain) -> int:
    return _variables(chain)[1]


def bodies(chain, q):
    """``(points, rotations)``: [(mass, x)] and [(I_body 3×3, R)] at q."""
    T = jnp.eye(4, dtype=q.dtype)
    pts, rots = [], []
    zero3 = jnp.zeros(3, q.dtype)
    for i, (ln, (j, b)) in enumerate(zip(chain["links"], _variables(chain)[0])):
        if j is not None:
            u = jnp.asarray(np.asarray(ln["axis"], float) / np.linalg.norm(ln["axis"]), q.dtype)
            T = T @ expm(_hat(u * q[j], zero3))
            if i > 0 and ln.get("motor_mass"):
                pts.append((ln["motor_mass"], T[:3, 3]))
        L = ln["length"]
        if ln["kind"] == "rigid":
            half = T @ expm(_hat(zero3, jnp.asarray([0.0, 0.0, L / 2], q.dtype)))
            pts.append((ln["mass"], half[:3, 3]))
            Ib = np.diag([ln["inertia"], ln["inertia"], ln.get("axial_inertia", 0.0)])
            rots.append((jnp.asarray(Ib, q.dtype), T[:3, :3]))
            T = T @ expm(_hat(zero3, jnp.asarray([0.0, 0.0, L], q.dtype)))
        else:
            w = jnp.stack([-q[b[1]], q[b[0]], jnp.zeros((), q.dtype)])
            Tn = T @ expm(_hat(w, jnp.asarray([0.0, 0.0, L], q.dtype)))
            pts.append((ln["mass"], 0.5 * (T[:3, 3] + Tn[:3, 3])))  # the chord centre
            T = Tn
    if chain["mee"]:
        pts.append((chain["mee"], T[:3, 3]))
    return pts, rots, T


def tip(chain, q):
    return bodies(chain, q)[2][:3, 3]


def arc_tip(L, bx, by, n_nodes: int = 24):
    """A soft segment's local tip ``∫₀ᴸ expm(s/L [w]×) e_z ds`` by Gauss–Legendre quadrature."""
    x, wts = np.polynomial.legendre.leggauss(n_nodes)
    s = 0.5 * L * (x + 1.0)
    out = np.zeros(3)
    for si, wi in zip(s, wts):
        K = np.array([[0.0, 0.0, bx], [0.0, 0.0, by], [-bx, -by, 0.0]]) * (si / L)
        out += 0.5 * L * wi * scipy.linalg.expm(K)[:, 2]
    return out


def kinetic_energy(chain, q, qd):
    def parts(q_):
        pts, rots, _ = bodies(chain, q_)
        return [x for _, x in pts], [R for _, R in rots]
    (xs, Rs), (xds, Rds) = jax.jvp(parts, (q,), (qd,))
    pts, rots, _ = bodies(chain, q)
    T = sum(0.5 * m * jnp.dot(xd, xd) for (m, _), xd in zip(pts, xds))
    for (Ib, _), R, Rd in zip(rots, Rs, Rds):
        Wb = R.T @ Rd  # body-frame [ω]×
        wb = jnp.stack([Wb[2, 1], Wb[0, 2], Wb[1, 0]])
        T = T + 0.5 * wb @ Ib @ wb
    return T


def _soft_diag(chain, key):
    out = np.zeros(n_vars(chain))
    for ln, (_, b) in zip(chain["links"], _variables(chain)[0]):
        if b is not None:
            out[list(b)] = ln[key]
    return out


def potential_energy(chain, q):
    pts, _, _ = bodies(chain, q)
    U = -sum(m * jnp.dot(jnp.asarray(chain["g"], q.dtype), x) for m, x in pts)
    return U + 0.5 * jnp.sum(jnp.asarray(_soft_diag(chain, "stiffness")) * q**2)


class Compiled:
    """The derivation's functions of one chain, jit-compiled (the chain is static)."""

    def __init__(self, chain):
        self.chain = chain
        self.tip = jax.jit(lambda q: tip(chain, q))
        self.tip_jacobian = jax.jit(jax.jacfwd(lambda q: tip(chain, q)))
        self.tip_hessian = jax.jit(jax.jacfwd(jax.jacfwd(lambda q: tip(chain, q))))
        self.mass_matrix = jax.jit(lambda q: _mass_matrix(chain, q))
        self.mass_matrix_derivative = jax.jit(jax.jacfwd(lambda q: _mass_matrix(chain, q)))  # [i, j, k] = ∂_k M_ij
        self.gravity_vector = jax.jit(lambda q: _gravity_vector(chain, q))

    def coriolis_matrix(self, q, qd):
        """C_ij = Σ_k ½ (∂M_ij/∂q_k + ∂M_ik/∂q_j − ∂M_jk/∂q_i) q̇_k, index by index."""
        return _christoffel(np.asarray(self.mass_matrix_derivative(q)), np.asarray(qd))

    def inverse_dynamics(self, q, qd, v, a):
        """M a + C v + D v + K q + G."""
        chain = self.chain
        return (np.asarray(self.mass_matrix(q)) @ np.asarray(a) + self.coriolis_matrix(q, qd) @ np.asarray(v)
                + _soft_diag(chain, "damping") * np.asarray(v) + _soft_diag(chain, "stiffness") * np.asarray(q)
                + np.asarray(self.gravity_vector(q)))


def _mass_matrix(chain, q):
    """The Hessian of T in q̇ (forward over forward: T is quadratic in q̇)."""
    return jax.jacfwd(jax.jacfwd(lambda qd: kinetic_energy(chain, q, qd)))(jnp.zeros_like(q))


def _christoffel(dM, qd):
    n = len(qd)
    C = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            C[i, j] = sum(0.5 * (dM[i, j, k] + dM[i, k, j] - dM[j, k, i]) * qd[k] for k in range(n))
    return C


def _gravity_vector(chain, q):
    K = jnp.asarray(_soft_diag(chain, "stiffness"))
    return jax.grad(lambda q_: potential_energy(chain, q_) - 0.5 * jnp.sum(K * q_**2))(q)


def link_samples(chain, q, n: int = 2001):
    """Per link, ``(n, 3)`` points of its centreline at arc fractions σ = 0 … 1, in NumPy by the
    product of exponentials with SciPy's expm (a link's points: the base transform times
    expm(σ [w, v]×) of its twist), sharing nothing with hyriso_jax or the jax code above."""
    q = np.asarray(q, float)
    T = np.eye(4)
    out = []
    sig = np.linspace(0.0, 1.0, n)

    def hat(w, v):
        return np.array([[0.0, -w[2], w[1], v[0]], [w[2], 0.0, -w[0], v[1]], [-w[1], w[0], 0.0, v[2]],
                         [0.0, 0.0, 0.0, 0.0]])

    for ln, (j, b) in zip(chain["links"], _variables(chain)[0]):
        if j is not None:
            u = np.asarray(ln["axis"], float) / np.linalg.norm(ln["axis"])
            T = T @ scipy.linalg.expm(hat(u * q[j], np.zeros(3)))
        L = ln["length"]
        w = np.zeros(3) if ln["kind"] == "rigid" else np.array([-q[b[1]], q[b[0]], 0.0])
        X = hat(w, np.array([0.0, 0.0, L]))
        out.append(np.stack([(T @ scipy.linalg.expm(s * X))[:3, 3] for s in sig]))
        T = T @ scipy.linalg.expm(X)
    return out
