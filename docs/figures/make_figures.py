"""Draw the figures of the modelling-conventions page (run from the repository root):

    python docs/figures/make_figures.py

writes docs/figures/soft_link.png.  Plain NumPy + matplotlib with the formulas of
docs/conventions.md, so the figure shows the conventions, not the library's output.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

OUT = Path(__file__).resolve().parent


def direction(phi):
    """The unit vector of an absolute orientation: [sin φ, cos φ] (zero points up, +y)."""
    return np.array([np.sin(phi), np.cos(phi)])


def chord_length(L, theta):
    """c(θ) = L sin(θ/2)/(θ/2), → L as θ → 0."""
    return L * np.sinc(theta / (2 * np.pi))  # np.sinc(x) = sin(πx)/(πx)


def arc_point(p, phi, L, theta, sigma):
    """The point at arc fraction σ: the tip formula with L → σL, θ → σθ."""
    return p + chord_length(sigma * L, sigma * theta) * direction(phi + sigma * theta / 2)


def soft_link_figure(path: Path) -> None:
    p = np.array([0.0, 0.0])
    phi, theta, L = np.deg2rad(15.0), np.deg2rad(100.0), 1.0
    arc = np.stack([arc_point(p, phi, L, theta, s) for s in np.linspace(0, 1, 200)])
    tip = arc_point(p, phi, L, theta, 1.0)
    c = chord_length(L, theta)
    centre = p + 0.5 * c * direction(phi + theta / 2)

    fig, ax = plt.subplots(figsize=(7.5, 5.4))
    ax.plot(arc[:, 0], arc[:, 1], color="tab:red", lw=4, solid_capstyle="round", label="soft link (arc of length L)")
    ax.plot([p[0], tip[0]], [p[1], tip[1]], "--", color="0.3", lw=1.5, label=r"chord, length $c(\theta)$")
    ax.plot(*centre, "o", color="saddlebrown", ms=12, label=r"link mass $m_i$ at the chord centre")
    ax.plot(*p, "ko", ms=6)
    ax.plot(*tip, "o", color="tab:green", ms=9, label="tip (next link's base)")

    def arrow(at, ang, length, color, text, offset=(0.02, 0.02)):
        d = direction(ang) * length
        ax.annotate("", xy=at + d, xytext=at, arrowprops=dict(arrowstyle="->", color=color, lw=1.8))
        ax.text(*(at + d + np.array(offset)), text, color=color, fontsize=11)

    ax.annotate("", xy=p + [0, 0.55], xytext=p, arrowprops=dict(arrowstyle="->", color="0.6", lw=1.2))
    ax.text(-0.16, 0.5, r"$\varphi = 0$ ($+y$)", color="0.45", fontsize=10)
    arrow(p, phi, 0.45, "tab:blue", r"base orientation $\varphi$")
    arrow(p, phi + theta / 2, 0.3, "0.3", r"chord direction $\varphi + \theta/2$", offset=(0.04, -0.07))
    arrow(tip, phi + theta, 0.35, "tab:green", r"tip orientation $\varphi + \theta$")
    ax.text(p[0] - 0.1, p[1] - 0.09, r"base $p$", fontsize=11)
    ax.text(*(centre + [0.0, -0.33]), r"mass: " + r"$p + \frac{c(\theta)}{2}[\sin(\varphi+\frac{\theta}{2}), \cos(\varphi+\frac{\theta}{2})]$",
            fontsize=9, color="saddlebrown")
    ax.set_title(r"Soft link: bending $\theta$ = 100°, base orientation $\varphi$ = 15°;"
                 "\n" r"$c(\theta) = L\,\sin(\theta/2)/(\theta/2)$, direction $[\sin\varphi, \cos\varphi]$", fontsize=11)
    ax.set_aspect("equal")
    ax.set_xlim(-0.3, 1.45)
    ax.set_ylim(-0.25, 0.72)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, fontsize=9, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    soft_link_figure(OUT / "soft_link.png")
    print(f"wrote {OUT / 'soft_link.png'}")
