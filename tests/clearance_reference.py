"""Distances from points to a planar HyRiSo robot's links in plain NumPy, sharing no code with
hyriso_jax (the reference of tests/test_body_clearance.py and tests/test_metric_values.py).

Every link's base, orientation and bending are rebuilt from q and the robot's structure (which q
entry is which joint / bending angle) by the conventions (docs/conventions.md: an orientation φ
points along [sin φ, cos φ]; a joint angle is relative to the previous link's tip orientation; a
soft link's point at arc fraction σ is p + σL·sin(σθ/2)/(σθ/2)·[sin(φ + σθ/2), cos(φ + σθ/2)],
its tip orientation φ + θ).  Each link is sampled at n points, spaced L/(n − 1) in arc length;
the distance to a point is 1-Lipschitz in arc length, so the sampled minimum d_n and the exact
one d satisfy 0 ≤ d_n − d ≤ L / (2(n − 1)).  ``refine=True`` then runs a ternary search on σ
between the best sample's neighbours (the distance is unimodal there at this density), which
gives d to ~1e-13.
"""

import numpy as np

N_SAMPLES = 4001


def np_links(structure, lengths, q):
    """Per link ``(base, φ, θ, L)`` by the conventions (θ = 0 for a rigid link)."""
    q = np.asarray(q, float)
    p, phi, out = np.zeros(2), 0.0, []
    for i, kind in enumerate(structure.kinds):
        if structure.joint_var[i] >= 0:
            phi += q[structure.joint_var[i]]
        L = float(lengths[i])
        th = q[structure.bend_var[i]] if kind == "soft" else 0.0
        out.append((p.copy(), phi, th, L))
        p = np_arc_point(p, phi, th, L, 1.0)
        phi += th
    return out


def np_arc_point(p, phi, th, L, sig):
    """The point at arc fraction ``sig`` (array or scalar); sin(x/2)/(x/2) = np.sinc(x/2π)."""
    sig = np.asarray(sig, float)
    st = sig * th
    c = sig * L * np.sinc(st / (2 * np.pi))
    ang = phi + st / 2
    return p + c[..., None] * np.stack([np.sin(ang), np.cos(ang)], -1)


def np_link_distance(link, o, n=N_SAMPLES, refine=True):
    """Least distance from point ``o`` to one link: dense samples, then ternary search on σ."""
    p, phi, th, L = link
    sig = np.linspace(0.0, 1.0, n)
    d = np.linalg.norm(np_arc_point(p, phi, th, L, sig) - o, axis=-1)
    if not refine:
        return d.min()
    k = int(np.argmin(d))
    lo, hi = sig[max(k - 1, 0)], sig[min(k + 1, n - 1)]
    f = lambda s: np.linalg.norm(np_arc_point(p, phi, th, L, s) - o)  # noqa: E731
    for _ in range(80):
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        if f(m1) < f(m2):
            hi = m2
        else:
            lo = m1
    return min(d.min(), f(0.5 * (lo + hi)))


def np_distances(robot, q, points, **kw):
    """``(links, points)``: :func:`np_link_distance` of every point to every link at q."""
    links = np_links(robot.structure, np.asarray(robot.lengths), q)
    return np.array([[np_link_distance(l, np.asarray(o, float), **kw) for o in points] for l in links])


def np_sampled_distances(robot, qs, points, n=1001):
    """``(T, links, points)``: the sampled minima (no refinement) for many configurations."""
    points = np.asarray(points, float)
    sig = np.linspace(0.0, 1.0, n)
    out = np.empty((len(qs), robot.structure.n_links, len(points)))
    for t, q in enumerate(qs):
        for i, link in enumerate(np_links(robot.structure, np.asarray(robot.lengths), q)):
            pts = np_arc_point(*link, sig)
            out[t, i] = np.min(np.linalg.norm(pts[:, None, :] - points[None], axis=-1), axis=0)
    return out


def np_points(robot, q, links, sigmas):
    """``(k, 2)``: the points at arc fractions ``sigmas`` of ``links`` (e.g. the avoidance points)."""
    lk = np_links(robot.structure, np.asarray(robot.lengths), q)
    return np.stack([np_arc_point(*lk[i], s) for i, s in zip(links, sigmas)])


def trial_configurations(rng, n_vars: int, bend, trials: int, big_bend: float):
    """Random q (uniform in ±1.2) for distance tests, by fours: the bending variables ``bend``
    exactly zero, nearly zero (1e-9, −3e-6, 2e-4), bent up to ±``big_bend``, and as drawn."""
    for trial in range(trials):
        q = rng.uniform(-1.2, 1.2, n_vars)
        if trial % 4 == 0:
            q[bend] = 0.0
        elif trial % 4 == 1:
            q[bend] = rng.choice([1e-9, -3e-6, 2e-4], len(bend))
        elif trial % 4 == 2:
            q[bend] = rng.uniform(-big_bend, big_bend, len(bend))
        yield trial, q
