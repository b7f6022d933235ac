"""Independent symbolic (sympy) reference model of the paper's 2R2S HyRiSo robot.

This module does NOT import ``hyriso_jax``; it re-derives the model from
``shared/design/model_conventions.md`` so that the library can be checked against it.

Robot: links rigid, rigid, soft, soft; joints revolute, revolute, fixed, fixed;
q = [q1, q2, theta3, theta4].  Orientation phi points along [sin phi, cos phi].

* Rigid link i: mass m_i at its centroid, inertia I_i about it, angular rate = d/dt(absolute angle).
* Soft link i (constant curvature): chord length c(theta) = L S(theta),
  S(theta) = sin(theta/2)/(theta/2); mass m_i at the centre of the chord; no rotational inertia.
* Motor mass mm at the joint between links 1 and 2 (base motor ignored); m* at the tip.
* T = sum 1/2 m |xdot|^2 + 1/2 I omega^2,  U = -sum m g.x,  M = d^2T/dqdot^2,
  C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qdot_k,  G = dU/dq,
  D = diag(0, 0, d, d), K = diag(0, 0, k, k), A = diag(a1, a1, a2, a2).
* Y2(q, qd, v, a) Theta2 = A^-1 (M a + C v + D v + K q + G), with
  Theta2 = [m1/a1, I1/a1, mm/a1, m2/a1, I2/a1, m3/a1, m3/a2, m4/a1, m4/a2, m*/a1, m*/a2, d/a2, k/a2].

S is kept as a sympy Function (``_S0``) whose derivatives are the Functions ``_S1``, ``_S2``
(and ``_S3``); they are lambdified with numeric implementations that switch to the Taylor series
for |theta| < 1, so every quantity (including derivatives of the chord length that enter J, M, C)
is accurate to machine precision at and near theta = 0.

Public numpy functions (float inputs; parameters as keyword args, paper values as defaults):
    tip, tip_jacobian, mass_matrix, coriolis, gravity_vector, kinetic_energy,
    potential_energy, regressor, theta2
plus the helpers tau0 (A^-1(...) from the numeric matrices), symbolic(), S_num (S and its derivatives) and
PAPER_PARAMS.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import sympy as sp

__all__ = [
    "PAPER_PARAMS",
    "S_num",
    "tip",
    "tip_jacobian",
    "mass_matrix",
    "coriolis",
    "gravity_vector",
    "kinetic_energy",
    "potential_energy",
    "regressor",
    "theta2",
    "tau0",
    "symbolic",
    "damping_matrix",
    "stiffness_matrix",
]

PAPER_PARAMS = dict(
    L=(1.0, 1.0, 1.0, 1.0),
    m=(0.3, 0.3, 0.51, 0.51),
    I=(0.025, 0.025),
    mm=0.1,
    mstar=0.25,
    k=0.03,
    d=0.05,
    a1=2.0,
    a2=0.1,
    g=(0.0, 0.0),
)

# --------------------------------------------------------------------------------------------
# Numeric S(theta) = sin(theta/2)/(theta/2) and its derivatives, series-safe near 0.
# --------------------------------------------------------------------------------------------
# Taylor series: S(theta) = sum_n (-1)^n theta^(2n) / (4^n (2n+1)!)  (entire function).
# For |theta| < _SERIES_SWITCH (u = theta/2 < 0.5) 14 terms give truncation < 1e-40; above it
# the closed forms lose at most ~30 eps to cancellation.
_SERIES_SWITCH = 1.0
_N_TERMS = 14
_COEF = [(-1) ** n / (4.0 ** n * math.factorial(2 * n + 1)) for n in range(_N_TERMS)]


def _series(theta, order):
    """order-th derivative of the Taylor series of S at theta (Horner-free, plain sum)."""
    th = np.asarray(theta, dtype=float)
    out = np.zeros_like(th)
    for n in range(_N_TERMS):
        p = 2 * n
        if p < order:
            continue
        fac = 1.0
        for j in range(order):
            fac *= p - j
        out = out + _COEF[n] * fac * th ** (p - order)
    return out


def _closed(theta, order):
    th = np.asarray(theta, dtype=float)
    u = 0.5 * th
    # avoid division by zero in the (unused) branch for small theta
    u = np.where(np.abs(th) < _SERIES_SWITCH, 1.0, u)
    s, c = np.sin(u), np.cos(u)
    if order == 0:
        return s / u
    if order == 1:
        return 0.5 * (u * c - s) / u**2
    if order == 2:
        return 0.25 * ((2.0 - u**2) * s - 2.0 * u * c) / u**3
    if order == 3:
        # d^3/du^3 (sin u / u) = (3u^2 - 6) sin u / u^4 ... written out:
        # f''' = -cos u/u + 3 sin u/u^2 + 6 cos u/u^3 - 6 sin u/u^4
        return 0.125 * ((-u**3 + 6.0 * u) * c + (3.0 * u**2 - 6.0) * s) / u**4
    raise ValueError(order)


def S_num(theta, order=0):
    """order-th derivative (0..3) of S(theta) = sin(theta/2)/(theta/2), exact at theta = 0."""
    th = np.asarray(theta, dtype=float)
    small = np.abs(th) < _SERIES_SWITCH
    res = np.where(small, _series(th, order), _closed(th, order))
    return res if res.ndim else float(res)


def _s0(x):
    return S_num(x, 0)


def _s1(x):
    return S_num(x, 1)


def _s2(x):
    return S_num(x, 2)


def _s3(x):
    return S_num(x, 3)


# --------------------------------------------------------------------------------------------
# sympy functions: S and its derivatives as named functions (so lambdify can map them).
# --------------------------------------------------------------------------------------------
class _S3(sp.Function):
    nargs = 1

    def fdiff(self, argindex=1):  # pragma: no cover - not needed beyond 3rd order
        raise NotImplementedError("fourth derivative of S not provided")


class _S2(sp.Function):
    nargs = 1

    def fdiff(self, argindex=1):
        return _S3(self.args[0])


class _S1(sp.Function):
    nargs = 1

    def fdiff(self, argindex=1):
        return _S2(self.args[0])


class _S0(sp.Function):
    """S(theta) = sin(theta/2)/(theta/2)."""

    nargs = 1

    def fdiff(self, argindex=1):
        return _S1(self.args[0])


_MODULES = [{"_S0": _s0, "_S1": _s1, "_S2": _s2, "_S3": _s3}, "numpy"]

# --------------------------------------------------------------------------------------------
# Symbolic derivation (cached)
# --------------------------------------------------------------------------------------------
N = 4
THETA2_NAMES = ["m1/a1", "I1/a1", "mm/a1", "m2/a1", "I2/a1", "m3/a1", "m3/a2",
                "m4/a1", "m4/a2", "mstar/a1", "mstar/a2", "d/a2", "k/a2"]


@functools.cache
def _symbols():
    q = sp.Matrix(sp.symbols("q1 q2 q3 q4", real=True))
    qd = sp.Matrix(sp.symbols("qd1 qd2 qd3 qd4", real=True))
    v = sp.Matrix(sp.symbols("v1 v2 v3 v4", real=True))
    a = sp.Matrix(sp.symbols("acc1 acc2 acc3 acc4", real=True))
    L = sp.symbols("L1 L2 L3 L4", positive=True)
    m = sp.symbols("m1 m2 m3 m4", positive=True)
    I = sp.symbols("I1 I2", positive=True)
    mm, mstar, k, d, a1, a2 = sp.symbols("mm mstar k d a1 a2", positive=True)
    gx, gy = sp.symbols("gx gy", real=True)
    th = sp.symbols("t1:14", real=True)
    params = list(L) + list(m) + list(I) + [mm, mstar, k, d, a1, a2, gx, gy]
    return dict(q=q, qd=qd, v=v, a=a, L=L, m=m, I=I, mm=mm, mstar=mstar, k=k, d=d,
                a1=a1, a2=a2, gx=gx, gy=gy, th=th, params=params)


def _dir(phi):
    return sp.Matrix([sp.sin(phi), sp.cos(phi)])


@functools.cache
def _derive():
    s = _symbols()
    q, qd, v, a = s["q"], s["qd"], s["v"], s["a"]
    L1, L2, L3, L4 = s["L"]
    m1, m2, m3, m4 = s["m"]
    I1, I2 = s["I"]
    mm, mstar, k, d, a1, a2, gx, gy = (s[n] for n in ("mm", "mstar", "k", "d", "a1", "a2", "gx", "gy"))
    q1, q2, t3, t4 = q
    gvec = sp.Matrix([gx, gy])

    # ---- kinematics ------------------------------------------------------------------
    # Every point is kept as a list of segments [(r_i, psi_i)] meaning x = sum_i r_i dir(psi_i),
    # dir(psi) = [sin psi, cos psi].  This gives a compact (but exact) kinetic energy below.
    phi1 = q1
    seg_c1 = [(L1 / 2, phi1)]                        # centroid link 1
    seg_p1 = [(L1, phi1)]                            # joint 1-2 (motor)
    phi2 = q1 + q2
    seg_c2 = seg_p1 + [(L2 / 2, phi2)]               # centroid link 2
    seg_p2 = seg_p1 + [(L2, phi2)]
    # soft link 3 (fixed joint): base orientation phi2, bending t3, chord c3 along phi2 + t3/2
    c3 = L3 * _S0(t3)
    seg_c3 = seg_p2 + [(c3 / 2, phi2 + t3 / 2)]      # chord centre
    seg_p3 = seg_p2 + [(c3, phi2 + t3 / 2)]
    phi3 = phi2 + t3
    # soft link 4 (fixed joint): base orientation phi3, bending t4
    c4 = L4 * _S0(t4)
    seg_c4 = seg_p3 + [(c4 / 2, phi3 + t4 / 2)]
    seg_p4 = seg_p3 + [(c4, phi3 + t4 / 2)]          # tip / end effector

    def cart(segs):
        return sum((r * _dir(psi) for r, psi in segs), sp.zeros(2, 1))

    points = [(m1, seg_c1), (mm, seg_p1), (m2, seg_c2), (m3, seg_c3), (m4, seg_c4),
              (mstar, seg_p4)]
    rotations = [(I1, phi1), (I2, phi2)]

    # ---- energies --------------------------------------------------------------------
    def rate(expr):
        return sum(sp.diff(expr, q[kk]) * qd[kk] for kk in range(N))

    def speed_sq(segs):
        # xdot = sum_i rdot_i dir(psi_i) + r_i psidot_i dir'(psi_i), dir' = [cos, -sin];
        # dir(a).dir(b) = dir'(a).dir'(b) = cos(a-b), dir(a).dir'(b) = sin(a-b).
        terms = []
        for ri, pi in segs:
            rdi, wi = rate(ri), rate(pi)
            for rj, pj in segs:
                rdj, wj = rate(rj), rate(pj)
                terms.append((rdi * rdj + ri * rj * wi * wj) * sp.cos(pi - pj)
                             + 2 * rdi * rj * wj * sp.sin(pi - pj))
        return sp.Add(*terms)

    T = sp.Add(*[sp.Rational(1, 2) * mass * speed_sq(segs) for mass, segs in points],
               *[sp.Rational(1, 2) * inertia * rate(phi) ** 2 for inertia, phi in rotations])
    U = sp.Add(*[-mass * (gvec.T * cart(segs))[0, 0] for mass, segs in points])
    points = [(mass, cart(segs)) for mass, segs in points]

    # ---- dynamics matrices -----------------------------------------------------------
    M = sp.hessian(T, qd).applyfunc(sp.expand)
    dM = [M.diff(q[kk]) for kk in range(N)]          # dM/dq_k
    C = sp.zeros(N, N)
    for i in range(N):
        for j in range(N):
            C[i, j] = sum(
                sp.Rational(1, 2) * (dM[kk][i, j] + dM[j][i, kk] - dM[i][j, kk]) * qd[kk]
                for kk in range(N)
            )
    G = sp.Matrix([U]).jacobian(q).T
    D = sp.diag(0, 0, d, d)
    K = sp.diag(0, 0, k, k)
    Ainv = sp.diag(1 / a1, 1 / a1, 1 / a2, 1 / a2)

    h = points[-1][1]
    Jh = h.jacobian(q)

    # ---- regressor -------------------------------------------------------------------
    tau = M * a + C * v + D * v + K * q + G          # physical torques
    th = s["th"]
    # group-1 rows (motors): every parameter divided by a1
    sub1 = {m1: a1 * th[0], I1: a1 * th[1], mm: a1 * th[2], m2: a1 * th[3], I2: a1 * th[4],
            m3: a1 * th[5], m4: a1 * th[7], mstar: a1 * th[9], d: a1 * sp.Symbol("d_over_a1"),
            k: a1 * sp.Symbol("k_over_a1")}
    # group-2 rows (bending): every parameter divided by a2
    sub2 = {m1: a2 * sp.Symbol("m1_over_a2"), I1: a2 * sp.Symbol("I1_over_a2"),
            mm: a2 * sp.Symbol("mm_over_a2"), m2: a2 * sp.Symbol("m2_over_a2"),
            I2: a2 * sp.Symbol("I2_over_a2"),
            m3: a2 * th[6], m4: a2 * th[8], mstar: a2 * th[10], d: a2 * th[11], k: a2 * th[12]}
    th_index = {t: i for i, t in enumerate(th)}
    others = {sp.Symbol(n) for n in ("d_over_a1", "k_over_a1", "m1_over_a2", "I1_over_a2",
                                     "mm_over_a2", "m2_over_a2", "I2_over_a2")}
    Y2 = sp.zeros(N, len(th))
    for j in range(N):
        expr = sp.expand((tau[j] * Ainv[j, j]).xreplace(sub1 if j < 2 else sub2))
        fs = expr.free_symbols
        # row j must involve only the Theta2 parameters of its group (structural zeros) ...
        assert not (fs & others), (j, fs & others)
        # ... and the gains must cancel completely
        assert not (fs & {a1, a2}), (j, "gain did not cancel")
        # Jacobian of the (linear) row with respect to Theta2: since the expanded row is a sum of
        # terms each linear in exactly one Theta2 entry, d/d(theta_i) is the sum of the
        # coefficients of theta_i (one pass; sympy's generic diff on ~10^3 terms is much slower).
        coeffs = [[] for _ in th]
        for term in sp.Add.make_args(expr):
            coef, dep = term.as_independent(*th, as_Add=False)
            assert dep in th_index, (j, term)             # linear, no products of parameters
            coeffs[th_index[dep]].append(coef)
        for i, cs in enumerate(coeffs):
            Y2[j, i] = sp.Add(*cs)
    assert not (Y2.free_symbols & set(th)), "regressor not linear in Theta2"

    theta2_expr = sp.Matrix([m1 / a1, I1 / a1, mm / a1, m2 / a1, I2 / a1, m3 / a1, m3 / a2,
                             m4 / a1, m4 / a2, mstar / a1, mstar / a2, d / a2, k / a2])

    P = s["params"]
    qs, qds, vs, as_ = list(q), list(qd), list(v), list(a)

    def lam(args, expr):
        return sp.lambdify(args, expr, modules=_MODULES, cse=True)

    funcs = dict(
        tip=lam(qs + P, h),
        tip_jacobian=lam(qs + P, Jh),
        mass_matrix=lam(qs + P, M),
        coriolis=lam(qs + qds + P, C),
        gravity_vector=lam(qs + P, G),
        kinetic_energy=lam(qs + qds + P, T),
        potential_energy=lam(qs + P, U),
        regressor=lam(qs + qds + vs + as_ + P, Y2),
        theta2=lam(P, theta2_expr),
    )
    exprs = dict(h=h, J=Jh, M=M, C=C, G=G, T=T, U=U, D=D, K=K, Y2=Y2, theta2=theta2_expr,
                 tau=tau, points=points, rotations=rotations)
    return funcs, exprs


def symbolic():
    """The sympy expressions (dict: h, J, M, C, G, T, U, D, K, Y2, theta2, tau, points, rotations)
    in terms of the symbols of ``_symbols()``; S appears as ``_S0`` with derivatives ``_S1``, ``_S2``."""
    return _derive()[1]


# --------------------------------------------------------------------------------------------
# numpy wrappers
# --------------------------------------------------------------------------------------------
def _param_list(L=PAPER_PARAMS["L"], m=PAPER_PARAMS["m"], I=PAPER_PARAMS["I"],
                mm=PAPER_PARAMS["mm"], mstar=PAPER_PARAMS["mstar"], k=PAPER_PARAMS["k"],
                d=PAPER_PARAMS["d"], a1=PAPER_PARAMS["a1"], a2=PAPER_PARAMS["a2"],
                g=PAPER_PARAMS["g"]):
    L = [float(x) for x in L]
    m = [float(x) for x in m]
    I = [float(x) for x in I]
    g = [float(x) for x in g]
    assert len(L) == 4 and len(m) == 4 and len(I) == 2 and len(g) == 2
    return L + m + I + [float(mm), float(mstar), float(k), float(d), float(a1), float(a2)] + g


def _vec(x):
    x = np.asarray(x, dtype=float).reshape(-1)
    assert x.shape == (N,), x.shape
    return [float(xi) for xi in x]


def _arr(x, shape):
    return np.asarray(x, dtype=float).reshape(shape)


def tip(q, **params):
    """Tip position h(q), shape (2,)."""
    f = _derive()[0]["tip"]
    return _arr(f(*_vec(q), *_param_list(**params)), (2,))


def tip_jacobian(q, **params):
    """J(q) = dh/dq, shape (2, 4)."""
    f = _derive()[0]["tip_jacobian"]
    return _arr(f(*_vec(q), *_param_list(**params)), (2, N))


def mass_matrix(q, **params):
    """M(q), shape (4, 4)."""
    f = _derive()[0]["mass_matrix"]
    return _arr(f(*_vec(q), *_param_list(**params)), (N, N))


def coriolis(q, qd, **params):
    """Christoffel-form C(q, qd), shape (4, 4)."""
    f = _derive()[0]["coriolis"]
    return _arr(f(*_vec(q), *_vec(qd), *_param_list(**params)), (N, N))


def gravity_vector(q, **params):
    """G(q) = dU/dq, shape (4,)."""
    f = _derive()[0]["gravity_vector"]
    return _arr(f(*_vec(q), *_param_list(**params)), (N,))


def kinetic_energy(q, qd, **params):
    f = _derive()[0]["kinetic_energy"]
    return float(f(*_vec(q), *_vec(qd), *_param_list(**params)))


def potential_energy(q, **params):
    f = _derive()[0]["potential_energy"]
    return float(f(*_vec(q), *_param_list(**params)))


def regressor(q, qd, v, a, **params):
    """Y2(q, qd, v, a), shape (4, 13), columns in the Theta2 order."""
    f = _derive()[0]["regressor"]
    return _arr(f(*_vec(q), *_vec(qd), *_vec(v), *_vec(a), *_param_list(**params)), (N, 13))


def theta2(**params):
    """Theta2, shape (13,)."""
    f = _derive()[0]["theta2"]
    return _arr(f(*_param_list(**params)), (13,))


def tau0(q, qd, v, a, **params):
    """A^-1 (M a + C v + D v + K q + G) from the numeric matrices (not through the regressor)."""
    p = {**PAPER_PARAMS, **params}
    q, qd, v, a = (np.asarray(x, dtype=float) for x in (q, qd, v, a))
    gains = np.array([p["a1"], p["a1"], p["a2"], p["a2"]], dtype=float)
    tau = (mass_matrix(q, **params) @ a + coriolis(q, qd, **params) @ v
           + damping_matrix(**params) @ v + stiffness_matrix(**params) @ q
           + gravity_vector(q, **params))
    return tau / gains


def damping_matrix(**params):
    p = {**PAPER_PARAMS, **params}
    return np.diag([0.0, 0.0, float(p["d"]), float(p["d"])])


def stiffness_matrix(**params):
    p = {**PAPER_PARAMS, **params}
    return np.diag([0.0, 0.0, float(p["k"]), float(p["k"])])


# --------------------------------------------------------------------------------------------
# Self-check against shared/design/reference_values.md
# --------------------------------------------------------------------------------------------
_REF_Q = np.array([-np.pi / 16, -np.pi / 6, np.pi / 5, np.pi / 3])
_REF_QD = np.array([0.3, -0.2, 0.5, -0.4])
_REF_V = np.array([0.1, 0.2, -0.3, 0.4])
_REF_A = np.array([-0.5, 0.25, 0.75, -1.0])
_REF_H = np.array([-0.842928085, 3.5035900465])
_REF_J = np.array([[3.5035900465, 2.5228047661, 1.3395543702, 0.3980633401],
                   [0.842928085, 0.6478377629, -0.2532839871, -0.2769942123]])
_REF_M = np.array([[12.4619836979, 8.0955187062, 2.8122689859, 0.5282550713],
                   [8.0955187062, 5.4990537144, 1.9229037069, 0.3583853051],
                   [2.8122689859, 1.9229037069, 0.9158543718, 0.246576742],
                   [0.5282550713, 0.3583853051, 0.246576742, 0.0887805317]])
_REF_C = np.array([[-0.4242617015, -0.2340248336, -0.4299635963, -0.2029541522],
                   [-0.4426697571, -0.2524328893, -0.3444326688, -0.148420272],
                   [0.2081019731, 0.1387606186, 0.0170835589, -0.0360600514],
                   [0.1632660689, 0.110342551, 0.0585239539, 0.0020785773]])
_REF_Y2 = np.array([
    [-0.125, -0.5, -0.5, -0.8872595264, -0.25, -1.6087408763, 0.0, -1.8941332399, 0.0,
     -2.0347822636, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, -0.2865063509, -0.25, -0.9762781009, 0.0, -1.3340671569, 0.0,
     -1.4780692976, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.1608562264, 0.0, -0.4410886522, 0.0, -0.5963576338,
     -0.3, 0.6283185307],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.0555288978, 0.0, -0.1135603393, 0.4,
     1.0471975512]])
_REF_Y2TH = np.array([-1.3337946116, -0.8199976556, -4.5223174061, -0.0529389618])
_REF_THETA2 = np.array([0.15, 0.0125, 0.05, 0.15, 0.0125, 0.255, 5.1, 0.255, 5.1, 0.125, 2.5,
                        0.5, 0.3])


def _all_quantities(q, qd, v, a, **params):
    return dict(
        h=tip(q, **params), J=tip_jacobian(q, **params), M=mass_matrix(q, **params),
        C=coriolis(q, qd, **params), G=gravity_vector(q, **params),
        T=np.array(kinetic_energy(q, qd, **params)), U=np.array(potential_energy(q, **params)),
        Y2=regressor(q, qd, v, a, **params), tau0=tau0(q, qd, v, a, **params),
    )


def _mp_functions():
    """The symbolic expressions lambdified for mpmath, with S, S', S'' in closed form (exact
    limits at 0); used to check the float64 evaluation near theta = 0."""
    import mpmath

    def mk(order):
        def f(x):
            x = mpmath.mpf(x)
            if x == 0:
                return [mpmath.mpf(1), mpmath.mpf(0), -mpmath.mpf(1) / 12][order]
            u = x / 2
            sn, cs = mpmath.sin(u), mpmath.cos(u)
            return [sn / u, (u * cs - sn) / (2 * u**2),
                    ((2 - u**2) * sn - 2 * u * cs) / (4 * u**3)][order]
        return f

    s = _symbols()
    e = symbolic()
    mods = [{"_S0": mk(0), "_S1": mk(1), "_S2": mk(2)}, "mpmath"]
    P, q, qd, v, a = s["params"], list(s["q"]), list(s["qd"]), list(s["v"]), list(s["a"])
    lam = lambda args, ex: sp.lambdify(args, ex, modules=mods, cse=True)
    return dict(h=lam(q + P, e["h"]), J=lam(q + P, e["J"]), M=lam(q + P, e["M"]),
                C=lam(q + qd + P, e["C"]), G=lam(q + P, e["G"]), T=lam(q + qd + P, e["T"]),
                U=lam(q + P, e["U"]), Y2=lam(q + qd + v + a + P, e["Y2"]))


def _mp_quantities(fns, q, qd, v, a, **params):
    import mpmath

    mpf = lambda xs: [mpmath.mpf(float(x)) for x in xs]
    P = mpf(_param_list(**params))
    q, qd, v, a = mpf(q), mpf(qd), mpf(v), mpf(a)
    out = dict(h=fns["h"](*q, *P), J=fns["J"](*q, *P), M=fns["M"](*q, *P),
               C=fns["C"](*q, *qd, *P), G=fns["G"](*q, *P), T=fns["T"](*q, *qd, *P),
               U=fns["U"](*q, *P), Y2=fns["Y2"](*q, *qd, *v, *a, *P))
    return {k: np.array(mpmath.matrix(x).tolist() if not np.isscalar(x) and not
                        isinstance(x, mpmath.mpf) else x, dtype=float) for k, x in out.items()}


def _self_check():
    import time

    import mpmath

    tol = 1e-9
    ok = True

    def report(name, diff, limit):
        nonlocal ok
        flag = "ok" if diff <= limit else "FAIL"
        ok &= diff <= limit
        print(f"  {name:<46s} max|diff| = {diff:.3e}   (limit {limit:.0e}) {flag}")

    t0 = time.perf_counter()
    h = tip(_REF_Q)
    t_first = time.perf_counter() - t0
    print(f"first call (symbolic derivation + lambdify): {t_first:.2f} s")

    print("reference_values.md at q0 (paper parameters):")
    report("h", np.max(np.abs(h - _REF_H)), tol)
    report("J", np.max(np.abs(tip_jacobian(_REF_Q) - _REF_J)), tol)
    report("M", np.max(np.abs(mass_matrix(_REF_Q) - _REF_M)), tol)
    report("C", np.max(np.abs(coriolis(_REF_Q, _REF_QD) - _REF_C)), tol)
    Y = regressor(_REF_Q, _REF_QD, _REF_V, _REF_A)
    report("Y2", np.max(np.abs(Y - _REF_Y2)), tol)
    report("Y2 Theta2", np.max(np.abs(Y @ theta2() - _REF_Y2TH)), tol)
    report("Theta2", np.max(np.abs(theta2() - _REF_THETA2)), 1e-15)
    report("| ||0.05*1 - Theta2|| - 7.5753 |",
           abs(np.linalg.norm(0.05 - theta2()) - 7.5753), 5e-5)

    print("internal consistency (random state, random parameters, gravity on):")
    rng = np.random.default_rng(0)
    q, qd, v, a = (rng.uniform(-2, 2, N) for _ in range(4))
    prm = dict(L=rng.uniform(0.5, 1.5, 4), m=rng.uniform(0.1, 1, 4), I=rng.uniform(0.01, 0.1, 2),
               mm=0.2, mstar=0.3, k=0.07, d=0.02, a1=1.7, a2=0.3, g=(0.4, -9.81))
    Yr = regressor(q, qd, v, a, **prm)
    Minv_tau = tau0(q, qd, v, a, **prm)
    report("Y2 Theta2 - A^-1(Ma+Cv+Dv+Kq+G)", np.max(np.abs(Yr @ theta2(**prm) - Minv_tau)), 1e-12)
    # the gains must not enter the regressor (they are all in Theta2)
    Y_gain = regressor(q, qd, v, a, **{**prm, "a1": 3.3, "a2": 0.01})
    report("Y2 independent of a1, a2", np.max(np.abs(Y_gain - Yr)), 0.0)
    # Mdot - 2C skew-symmetric (Mdot by central difference along qd)
    eps = 1e-6
    Mdot = (mass_matrix(q + eps * qd, **prm) - mass_matrix(q - eps * qd, **prm)) / (2 * eps)
    W = Mdot - 2 * coriolis(q, qd, **prm)
    report("Mdot - 2C + (Mdot - 2C)^T  (FD)", np.max(np.abs(W + W.T)), 1e-7)
    # M (Hessian of the compact T) against sum m_b J_b^T J_b + I_b j_b^T j_b from the Cartesian
    # body positions (a different route to the same matrix)
    sym, ex = _symbols(), symbolic()
    Pn = _param_list(**prm)
    subs_p = dict(zip(sym["params"], Pn))
    M_cart = np.zeros((N, N))
    for mass, x in ex["points"]:
        Jb = sp.lambdify(list(sym["q"]), x.jacobian(sym["q"]).xreplace(subs_p), modules=_MODULES)
        Jb = np.asarray(Jb(*q), dtype=float).reshape(2, N)
        M_cart += float(mass.xreplace(subs_p)) * Jb.T @ Jb
    for inertia, phi in ex["rotations"]:
        jb = np.array([float(sp.diff(phi, qi)) for qi in sym["q"]])
        M_cart += float(inertia.xreplace(subs_p)) * np.outer(jb, jb)
    report("M - sum m J_b^T J_b (Cartesian bodies)", np.max(np.abs(M_cart - mass_matrix(q, **prm))),
           1e-13)
    report("T - 1/2 qd^T M qd",
           abs(kinetic_energy(q, qd, **prm) - 0.5 * qd @ mass_matrix(q, **prm) @ qd), 1e-12)
    Gfd = np.array([(potential_energy(q + eps * e, **prm) - potential_energy(q - eps * e, **prm))
                    / (2 * eps) for e in np.eye(N)])
    report("G - dU/dq (FD)", np.max(np.abs(Gfd - gravity_vector(q, **prm))), 1e-8)
    Jfd = np.stack([(tip(q + eps * e, **prm) - tip(q - eps * e, **prm)) / (2 * eps)
                    for e in np.eye(N)], axis=1)
    report("J - dh/dq (FD)", np.max(np.abs(Jfd - tip_jacobian(q, **prm))), 1e-8)

    print("S(theta) = sin(theta/2)/(theta/2) and derivatives vs mpmath (50 digits):")
    mpmath.mp.dps = 50
    f_mp = lambda x: mpmath.sin(x / 2) / (x / 2) if x != 0 else mpmath.mpf(1)
    worst = [0.0] * 4
    for x in [0.0, 1e-12, 1e-7, -1e-7, 1e-4, 1e-3, -1e-3, 0.1, 0.5, 0.999999, 1.0, 1.000001,
              -1.0, 2.0, 3.0, -5.0, 2 * np.pi, 10.0]:
        xm = mpmath.mpf(x)
        for order in range(4):
            if x == 0:
                ref = [mpmath.mpf(1), 0, -mpmath.mpf(1) / 12, 0][order]
            else:
                ref = mpmath.diff(f_mp, xm, order)
            worst[order] = max(worst[order], abs(float(ref) - S_num(x, order)))
    for order in range(4):
        report(f"S^({order}) over {{0, 1e-12, ..., 1, ..., 10}}", worst[order], 1e-14)

    print("soft links straight (theta3 = theta4 = 0 exactly) vs theta = 1e-7 (gravity on):")
    gprm = dict(g=(0.4, -9.81))
    for q12 in [(-np.pi / 16, -np.pi / 6), (0.7, -1.1)]:
        q_zero = np.array([q12[0], q12[1], 0.0, 0.0])
        q_near = np.array([q12[0], q12[1], 1e-7, -1e-7])
        Z = _all_quantities(q_zero, _REF_QD, _REF_V, _REF_A, **gprm)
        Nr = _all_quantities(q_near, _REF_QD, _REF_V, _REF_A, **gprm)
        finite = all(np.all(np.isfinite(x)) for x in list(Z.values()) + list(Nr.values()))
        ok &= finite
        print(f"  q1,q2 = {q12[0]:+.4f},{q12[1]:+.4f}: all finite = {finite}")
        for key in Z:
            report(f"  {key}(theta=0) - {key}(theta=+-1e-7)", np.max(np.abs(Z[key] - Nr[key])), 1e-5)
        # straight soft links: tip must equal the rigid-chain tip
        p = q12[0], q12[0] + q12[1]
        h_rigid = (np.array([np.sin(p[0]), np.cos(p[0])])
                   + 3.0 * np.array([np.sin(p[1]), np.cos(p[1])]))
        report("  h(theta=0) - straight-chain tip", np.max(np.abs(Z["h"] - h_rigid)), 1e-14)

    print("float64 vs 40-digit mpmath evaluation of the same expressions (gravity on):")
    mpmath.mp.dps = 40
    mp_funcs = _mp_functions()
    for th34 in [(0.0, 0.0), (1e-7, -1e-7), (1e-4, 3e-4), (-1e-3, 1e-3), (0.999999, -1.000001),
                 (np.pi / 5, np.pi / 3), (2.5, -4.0)]:
        q = np.array([0.4, -0.9, th34[0], th34[1]])
        ref = _mp_quantities(mp_funcs, q, _REF_QD, _REF_V, _REF_A, **gprm)
        got = _all_quantities(q, _REF_QD, _REF_V, _REF_A, **gprm)
        diff = max(np.max(np.abs(got[key] - ref[key].reshape(got[key].shape))) for key in ref)
        report(f"  h,J,M,C,G,T,U,Y2 at theta=({th34[0]:.3g},{th34[1]:.3g})", diff, 1e-13)

    # continuity across the series/closed-form switch at |theta| = 1
    qa = np.array([0.3, -0.4, 1.0 - 1e-12, -1.0 + 1e-12])
    qb = np.array([0.3, -0.4, 1.0 + 1e-12, -1.0 - 1e-12])
    A_, B_ = (_all_quantities(x, _REF_QD, _REF_V, _REF_A) for x in (qa, qb))
    report("all quantities across series switch |theta|=1",
           max(np.max(np.abs(A_[key] - B_[key])) for key in A_), 1e-11)

    print("ALL CHECKS PASSED" if ok else "SOME CHECKS FAILED")
    return ok


if __name__ == "__main__":
    import sys

    sys.exit(0 if _self_check() else 1)
