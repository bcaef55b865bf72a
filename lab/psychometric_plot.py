"""Figures of the experiment: Fig. 6 (psychometric curves), Fig. 5 (force direction against
position angle early in an exploration) and Fig. 4 (estimator convergence, via
:func:`mmt.lab.report.plot_run`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mmt.common.geometry import Arc

from .psychometric_data import ConditionFit

__all__ = ["plot_psychometric", "plot_exploration"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_psychometric(fits: dict[str, ConditionFit], path: Path) -> Path:
    """P(comparison more convex) against ΔR: eq. (17)'s points sized by trials, the fitted
    curves, and the interval of each PSE (bootstrap, or posterior with psignifit) as a
    horizontal bar at 0.5."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 5))
    lo = min(float(f.counts.delta_r_mm.min()) for f in fits.values())
    hi = max(float(f.counts.delta_r_mm.max()) for f in fits.values())
    xs = np.linspace(lo - 5, hi + 5, 400)
    methods: set[str] = set()
    for i, (name, f) in enumerate(fits.items()):
        color = f"C{i}"
        c = f.counts
        p = c.more_convex / c.trials
        ax.scatter(c.delta_r_mm, p, s=8 * c.trials / max(1.0, c.trials.max() / 10), color=color,
                   alpha=0.7, edgecolor="k", linewidth=0.5)
        # the fit models "reference more convex"; eq. (17)'s points are its complement
        label = f"{name}: PSE {f.fit.pse:.2f} mm, JND {f.fit.jnd:.2f} mm"
        ax.plot(xs, 1.0 - f.fit.predict(xs), color=color, label=label)
        ci = f.intervals()  # bootstrap (ml) or posterior (psignifit): the same shape
        if ci is not None:
            methods.add("bootstrap CI" if ci["method"] == "bootstrap" else "credible interval")
            (p_lo, p_hi), (j_lo, j_hi) = ci["pse_mm"], ci["jnd_mm"]
            # a percentile interval need not contain the estimate (small or degenerate
            # data): clip the bars at it
            ax.errorbar([f.fit.pse], [0.5], xerr=[[max(0.0, f.fit.pse - p_lo)],
                                                  [max(0.0, p_hi - f.fit.pse)]],
                        fmt="o", color=color, capsize=4, ms=4)
            for q, sign in ((0.25, 1), (0.75, -1)):
                x_q = f.fit.pse + sign * f.fit.jnd
                ax.errorbar([x_q], [q], xerr=[[max(0.0, f.fit.jnd - j_lo)],
                                              [max(0.0, j_hi - f.fit.jnd)]],
                            fmt="|", color=color, capsize=3, alpha=0.6)
    ax.axhline(0.5, color="0.7", lw=0.8, ls=":")
    ax.axvline(0.0, color="0.7", lw=0.8, ls=":")
    ax.set_xlabel("ΔR = R_comparison − R_reference (mm)")
    ax.set_ylabel("P(comparison more convex)")
    ax.set_xlim(lo - 10, hi + 10)  # a flat curve's huge intervals must not squash the rest
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    bars = f"; bars: 95 % {' / '.join(sorted(methods))}" if methods else ""
    ax.set_title(f"Psychometric curves (cf. the paper's Fig. 6){bars}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_exploration(out: Path, radius: float = 0.09, seed: int = 1) -> list[Path]:
    """Simulate one mmt exploration with 100 ms round trip (lock-step) and draw Fig. 4 and
    Fig. 5 from its master recording."""
    from .lockstep import LockstepConfig, simulate
    from .report import plot_run

    arc = Arc.with_top_offset(radius, 0.0)
    res = simulate(LockstepConfig(arc=arc, duration=4.0, seed=seed, wire=False))
    rec = {name: res.column(name) for name in ("t", "x", "y", "fx", "fy", "a", "b", "r",
                                              "samples")}
    fig4 = out / "fig4.png"
    plot_run(rec, arc, fig4, "mmt, 100 ms round trip, R = 90 mm (lock-step)")
    fig5 = out / "fig5.png"
    plot_force_direction(rec, arc, fig5)
    return [fig4, fig5]


def plot_force_direction(rec: dict[str, np.ndarray], arc: Arc, path: Path,
                         window: float = 0.2) -> Path:
    """The displayed force's direction against the handle's position angle about the true
    cylinder axis during the first ``window`` s of contact (the paper's Fig. 5)."""
    plt = _plt()
    t, fx, fy = rec["t"], rec["fx"], rec["fy"]
    touching = np.flatnonzero(np.hypot(fx, fy) > 0.05)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    if touching.size:
        t0 = t[touching[0]]
        sel = touching[(t[touching] - t0) <= window]
        pos = np.degrees(np.arctan2(rec["x"][sel] - arc.cx, rec["y"][sel] - arc.cy))
        force = np.degrees(np.arctan2(fx[sel], fy[sel]))
        ms = (t[sel] - t0) * 1e3
        ax.plot(ms, force, label="displayed force direction")
        ax.plot(ms, pos, "k--", label="handle position angle (ideal force direction)")
        ax.set_xlabel("time from first contact (ms)")
    ax.set_ylabel("angle from vertical (deg)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title("Force direction vs position angle, first 200 ms (cf. the paper's Fig. 5)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
