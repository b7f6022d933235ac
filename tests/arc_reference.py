"""Independent numeric reference for serial chains with arc-mass soft links (plain numpy).

This module does NOT import ``hyriso_jax``.  It re-derives the model from the conventions
(docs/conventions.md) in a different form from the library's: no chord factor, no series and no
closed forms.  The point at arc fraction σ of a link with base p, base orientation φ and bending θ
(θ = 0 for a rigid link) is

    x(σ) = p + L ∫₀^σ d(φ + tθ) dt,   d(ψ) = [sin ψ, cos ψ],

so with φ = a·q and θ = b·q (static coefficient rows) its derivatives are integrals of smooth
integrands, whatever θ (no 0/0 at θ = 0):

    ∂x/∂q   = Σ_links L ∫ d'(φ + tθ) (a + t b)ᵀ dt,       d'(ψ) = [cos ψ, −sin ψ],
    ∂²x/∂q² = −Σ_links L ∫ d(φ + tθ) (a + t b)(a + t b)ᵀ dt.

A soft link with arc mass contributes ``m ∫₀¹ J(σ)ᵀ J(σ) dσ`` to M (the Hessian in q̇ of its
exact kinetic energy ½ (m/L) ∫ |ẋ(s)|² ds), ``−m ∫ J(σ)ᵀ g dσ`` to G; every integral is a
Gauss-Legendre sum (``n_t`` nodes over t, ``n_sigma`` over σ; the tests show the sums converged).
C comes from the Christoffel symbols of M, with ∂M/∂q from the second derivatives above.

A chain is given as the tables of a robot TOML file (``links``, ``groups``, ``shared``,
``end_effector_mass``, ``gravity``), read here without the library.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class Chain:
    """The chain in the reference's own terms (one entry per link; q as in the conventions:
    link by link, the joint angle of a revolute joint before the bending angle of a soft link)."""

    L: np.ndarray
    a: np.ndarray  # (n_links, n): φ_i = a_i · q (base orientation after the joint)
    b: np.ndarray  # (n_links, n): θ_i = b_i · q (0 for rigid links)
    bodies: list  # (mass, link, sigma, distributed): a point at sigma, or a uniform arc if distributed
    rotations: list  # (inertia, link)
    damping: np.ndarray  # (n,)
    stiffness: np.ndarray  # (n,)
    gains: np.ndarray  # (n,)
    gravity: np.ndarray  # (2,)


def chain_from_tables(data: dict, gravity=None) -> Chain:
    """A :class:`Chain` from the tables of a robot TOML file (shared names resolved here)."""
    shared = data.get("shared", {})
    val = lambda x: float(shared[x] if isinstance(x, str) else x)  # noqa: E731
    links = data["links"]
    n = sum(ln["joint"] == "revolute" for ln in links) + sum(ln["kind"] == "soft" for ln in links)
    a, b = np.zeros((len(links), n)), np.zeros((len(links), n))
    damping, stiffness, gains = np.zeros(n), np.zeros(n), np.zeros(n)
    bodies, rotations = [], []
    orient = np.zeros(n)  # the absolute orientation at the current link's base, before its joint
    j = 0
    for i, ln in enumerate(links):
        if ln["joint"] == "revolute":
            orient = orient.copy()
            orient[j] = 1.0
            gains[j] = data["groups"][ln["joint_group"]]
            j += 1
            if i > 0 and "motor_mass" in ln:
                bodies.append((val(ln["motor_mass"]), i - 1, 1.0, False))
        a[i] = orient
        if ln["kind"] == "soft":
            b[i, j] = 1.0
            damping[j], stiffness[j] = val(ln["damping"]), val(ln["stiffness"])
            gains[j] = data["groups"][ln["bending_group"]]
            j += 1
            orient = orient + b[i]
            arc = ln.get("mass_model", "chord_point") == "arc"
            # chord centre: half way to the tip (σ = 1), marked by sigma = None
            bodies.append((val(ln["mass"]), i, 1.0 if arc else None, arc))
        else:
            bodies.append((val(ln["mass"]), i, 0.5, False))
            rotations.append((val(ln["inertia"]), i))
    if data.get("end_effector_mass") is not None:
        bodies.append((val(data["end_effector_mass"]), len(links) - 1, 1.0, False))
    g = data.get("gravity", (0.0, 0.0)) if gravity is None else gravity
    return Chain(np.array([float(ln["length"]) for ln in links]), a, b, bodies, rotations, damping, stiffness,
                 gains, np.asarray(g, dtype=float))


def _gauss(n):
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


def _link_integrals(ch: Chain, q, i, sigma, n_t):
    """Displacement ``(2,)``, Jacobian ``(2, n)`` and second derivatives ``(2, n, n)`` of
    ``L_i ∫₀^σ d(φ_i + tθ_i) dt`` (the link's point at σ relative to its base)."""
    t, w = _gauss(n_t)
    t, w = sigma * t, sigma * w
    phi, th = ch.a[i] @ q, ch.b[i] @ q
    psi = phi + t * th
    d = np.stack([np.sin(psi), np.cos(psi)])  # (2, n_t)
    dp = np.stack([np.cos(psi), -np.sin(psi)])
    rows = ch.a[i][None, :] + t[:, None] * ch.b[i][None, :]  # (n_t, n)
    L = ch.L[i]
    x = L * d @ w
    J = L * np.einsum("ct,t,tj->cj", dp, w, rows)
    H = -L * np.einsum("ct,t,tj,tk->cjk", d, w, rows, rows)
    return x, J, H


def _point(ch: Chain, q, i, sigma, n_t):
    """Position, Jacobian and second derivatives of the point at ``sigma`` of link ``i``
    (``sigma = None``: the chord centre of link i)."""
    n = len(q)
    x, J, H = np.zeros(2), np.zeros((2, n)), np.zeros((2, n, n))
    for k in range(i):
        xk, Jk, Hk = _link_integrals(ch, q, k, 1.0, n_t)
        x, J, H = x + xk, J + Jk, H + Hk
    xi, Ji, Hi = _link_integrals(ch, q, i, 1.0 if sigma is None else sigma, n_t)
    f = 0.5 if sigma is None else 1.0
    return x + f * xi, J + f * Ji, H + f * Hi


def _mass_points(ch: Chain, q, n_t, n_sigma):
    """Every (mass, J, H) point of the chain, the arcs as ``n_sigma`` Gauss points each."""
    out = []
    s, ws = _gauss(n_sigma)
    for m, i, sigma, distributed in ch.bodies:
        if distributed:
            for sk, wk in zip(s, ws):
                _, J, H = _point(ch, q, i, sk, n_t)
                out.append((m * wk, J, H))
        else:
            _, J, H = _point(ch, q, i, sigma, n_t)
            out.append((m, J, H))
    return out


def dynamics(ch: Chain, q, qd, n_t: int = 24, n_sigma: int = 24) -> dict:
    """``M, C, G, D, K, gains, T`` at (q, q̇): M = Σ m JᵀJ + Σ I a aᵀ, C its Christoffel form,
    G = −Σ m Jᵀ g, T = ½ q̇ᵀ M q̇ (= ½ Σ m |J q̇|² + ½ Σ I (a·q̇)²)."""
    q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    n = len(q)
    M, dM, G = np.zeros((n, n)), np.zeros((n, n, n)), np.zeros(n)
    T = 0.0
    for m, J, H in _mass_points(ch, q, n_t, n_sigma):
        M += m * J.T @ J
        dM += m * (np.einsum("cjl,ck->jkl", H, J) + np.einsum("cj,ckl->jkl", J, H))  # ∂M_jk/∂q_l
        G -= m * J.T @ ch.gravity
        T += 0.5 * m * np.sum((J @ qd) ** 2)
    for inertia, i in ch.rotations:
        M += inertia * np.outer(ch.a[i], ch.a[i])
        T += 0.5 * inertia * (ch.a[i] @ qd) ** 2
    gamma = 0.5 * (dM + np.einsum("ikj->ijk", dM) - np.einsum("jki->ijk", dM))
    C = np.einsum("ijk,k->ij", gamma, qd)
    return dict(M=M, C=C, G=G, D=np.diag(ch.damping), K=np.diag(ch.stiffness), gains=ch.gains, T=T)


def scaled_dynamics(ch: Chain, q, qd, v, a, **quadrature) -> np.ndarray:
    """``A⁻¹(M a + C v + D v + K q + G)`` (eq. 2, what Y₂ Θ₂ must equal)."""
    d = dynamics(ch, q, qd, **quadrature)
    tau = d["M"] @ a + d["C"] @ v + d["D"] @ v + d["K"] @ q + d["G"]
    return tau / d["gains"]
