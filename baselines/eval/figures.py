"""The figures of the Section 4 reproduction (``python -m baselines.evaluate``), drawn from the
first seed of each policy's trajectories (:func:`baselines.eval.paper.run_evaluation`):

* ``trajectories.png``: path, trajectories, formation snapshots at 5 s and 15 s (the paper's Fig. 5a);
* ``formation_errors.png``: ||e_i^p|| and |phi' - v_s| (Fig. 5b, 6);
* ``estimates_velocity.png`` and ``estimates_disturbance.png``: robot 1's estimates against the
  truth, all observers;
* ``estimation_errors.png``: the errors over [0, 5] s (Fig. 4);
* ``states.png`` (heading, v, omega; Fig. 6) and ``torques.png`` (Fig. 7) of the first policy.

Robots keep one colour and marker (:func:`fftenv.rendering.robot_style`), observers one colour
and dash pattern (:func:`fftenv.rendering.observer_style`) through every figure.
"""

from __future__ import annotations

import os

import numpy as np

from fftenv.rendering import PATH_STYLE, new_figure, paper_rc, robot_plot, robot_style, running_max

from baselines.eval.styles import display_name, observer_style
from baselines.safeio import save_figure

__all__ = ["FIG_WIDTH", "make_figures", "plot_trajectories", "trajectory_legend"]

FIG_WIDTH = 7.16  # inches: a two-column journal figure


def _zoom_inset(ax, zoom, place, curves, width=(0.3, 0.97)):
    """A zoomed inset of ``ax`` on the x window ``zoom`` where the curves overlap, put in the
    empty band (above or below the curves) over the x window ``place``; the main y range grows
    when the band is too thin. ``curves``: (x, y, style) triples drawn again in the inset."""
    def band(x0, x1):
        ys = [y[(x >= x0) & (x <= x1)] for x, y, _ in curves]
        ys = np.concatenate([y[np.isfinite(y)] for y in ys if y.size])
        return float(ys.min()), float(ys.max())

    Y0, Y1 = ax.get_ylim()
    lo, hi = band(*place)
    above, below = (Y1 - hi) / (Y1 - Y0), (lo - Y0) / (Y1 - Y0)
    need = 0.5
    if max(above, below) < need:  # make room on the emptier side
        if above >= below:
            Y1 = hi + (need * (hi - Y0)) / (1 - need)
        else:
            Y0 = lo - (need * (Y1 - lo)) / (1 - need)
        ax.set_ylim(Y0, Y1)
        above, below = (Y1 - hi) / (Y1 - Y0), (lo - Y0) / (Y1 - Y0)
    lab = 0.1  # room for the inset's tick labels (below it), clear of the curves or the axis' labels
    h = min(0.42, max(above, below) - 0.04 - lab)
    y_ax = 1 - h - 0.03 if above >= below else lab
    axins = ax.inset_axes((width[0], y_ax, width[1] - width[0], h))
    for x, y, st in curves:
        axins.plot(x, y, **{k: v for k, v in st.items() if k != "label"})
    zlo, zhi = band(*zoom)
    pad = 0.08 * (zhi - zlo) + 1e-12
    axins.set_xlim(*zoom)
    axins.set_ylim(zlo - pad, zhi + pad)
    axins.tick_params(labelsize=6.5)
    axins.grid(alpha=0.3, lw=0.4)
    ax.indicate_inset_zoom(axins, edgecolor="0.35", lw=0.6)
    return axins


def _snapshot_order(n):
    return [0, 1, 3, 2, 0] if n == 4 else list(range(n)) + [0]


def plot_trajectories(ax, tr, snapshots=(5.0, 15.0)):
    """Path, trajectories, start poses and formation snapshots of one run on ``ax`` (Fig. 5a)."""
    cfg, t, s = tr["config"], tr["t"], tr["state"]
    n = s.shape[1]
    for i in range(n):
        st = robot_style(i)
        robot_plot(ax, s[:, i, 0], s[:, i, 1], i, n_markers=6, n_robots=n, zorder=3)
        ax.plot(s[0, i, 0], s[0, i, 1], "*", color=st["color"], mec="k", mew=0.5, ms=10, zorder=8)
    lo, lap = min(0.0, tr["phi"][0]), cfg.path.period() or 0.0  # a closed path is drawn whole
    phis = np.linspace(lo, max(tr["phi"][-1], lo + lap, 1e-3), 600)
    pr = cfg.path.point(phis)
    centre = pr.mean(0)
    for ts in snapshots:
        if t[-1] >= ts:
            k = int(np.argmin(np.abs(t - ts)))
            order = _snapshot_order(n)
            ax.plot(s[k, order, 0], s[k, order, 1], "-", color="0.35", lw=0.7, zorder=7)
            for i in range(n):
                st = robot_style(i)
                ax.plot(s[k, i, 0], s[k, i, 1], st["marker"], color=st["color"], mec="k", mew=0.6, ms=6.5, zorder=9)
            lead = cfg.path.point(tr["phi"][k])
            ax.plot(*lead, "o", color="k", mfc="none", ms=4.5, mew=0.9, zorder=9)
            c = s[k, :, :2].mean(0)
            off = (c - centre) / (np.linalg.norm(c - centre) + 1e-9) * 4.5  # outwards, off the curves
            u = off[0] / np.linalg.norm(off)
            ha = "left" if u > 0.4 else "right" if u < -0.4 else "center"  # the text grows away from the curves
            ax.annotate(f"$t$ = {ts:g} s", c, xytext=c + off, ha=ha, va="center", fontsize=7.5,
                        arrowprops=dict(arrowstyle="-", color="0.4", lw=0.5, shrinkB=4), zorder=11)
            ax.update_datalim([c + 1.4 * off])  # keep the label inside the axes
    ax.plot(pr[:, 0], pr[:, 1], **PATH_STYLE)
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="box")  # "box": the panels share their axes
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")


def trajectory_legend(n):
    """Legend handles of :func:`plot_trajectories` for ``n`` robots."""
    from matplotlib.lines import Line2D

    h = [Line2D([], [], color=robot_style(i)["color"], marker=robot_style(i)["marker"], mfc="white", ms=4.5,
                label=robot_style(i)["label"]) for i in range(min(n, 8))]
    h += [Line2D([], [], **{k: v for k, v in PATH_STYLE.items() if k != "zorder"}),
          Line2D([], [], color="0.3", marker="*", ls="none", ms=8, label="start"),
          Line2D([], [], color="0.35", lw=0.7, marker="s", mec="k", mfc="0.7", ms=5, label="formation at $t$ = 5, 15 s"),
          Line2D([], [], color="k", marker="o", mfc="none", ls="none", ms=4.5, label=r"leader $p_r(\varphi(t))$")]
    return h


def make_figures(trajs: dict, out: str) -> list[str]:
    """The paper's figures from the first seed of each policy; returns the written paths.
    Robots keep one colour and marker (:func:`fftenv.rendering.robot_style`), observers one
    colour and dash pattern (:func:`fftenv.rendering.observer_style`) through every figure."""
    import matplotlib

    first = {n: tr[0] for n, tr in trajs.items()}
    names = list(first)
    written = []

    def save(fig, fname, rect=None):
        p = os.path.join(out, fname)
        fig.tight_layout(rect=rect)
        save_figure(fig, p, dpi=150)
        written.append(p)

    with matplotlib.rc_context(paper_rc()):
        _figures(first, names, save)
    return written


def _figures(first, names, save):
    n_r = first[names[0]]["state"].shape[1]
    _trajectories_figure(first, names, save, n_r)
    _formation_errors_figure(first, names, save, n_r)
    est_names = [n for n in names if first[n]["estimates"]]
    if est_names:
        specs = _estimates_figures(first, est_names, save)
        _estimation_errors_figure(first, est_names, save, specs)
    # states (Fig. 6) and torques (Fig. 7) of the first policy
    _states_figure(first[names[0]], names[0], save, n_r)
    _torques_figure(first[names[0]], names[0], save, n_r)


def _trajectories_figure(first, names, save, n_r):
    """Trajectories with the path and formation snapshots (paper Fig. 5a)."""
    ncol = len(names)
    fig = new_figure((FIG_WIDTH, 3.1 if ncol > 1 else 4.0))
    axes = np.atleast_1d(fig.subplots(1, ncol, sharex=True, sharey=True))
    for ax, n in zip(axes, names):
        plot_trajectories(ax, first[n])
        ax.set_title(display_name(n))
    for ax in axes[1:]:
        ax.set_ylabel("")
    fig.legend(handles=trajectory_legend(n_r), loc="lower center", ncol=4, frameon=False,
               handlelength=2.2, columnspacing=1.2)
    save(fig, "trajectories.png", rect=(0, 0.13, 1, 1))


def _formation_errors_figure(first, names, save, n_r):
    """Formation errors and path speed (Fig. 5b, 6)."""
    ncol = len(names)
    fig = new_figure((FIG_WIDTH, 4.0))
    axes = np.atleast_2d(fig.subplots(2, ncol, sharex=True, sharey="row", squeeze=False))
    for j, n in enumerate(names):
        tr = first[n]
        t, e = tr["t"], np.linalg.norm(tr["e_p"], axis=-1)
        e = running_max(t, e)  # the envelope: the raw norms dip towards 0 at each zero crossing
        for i in range(e.shape[1]):
            robot_plot(axes[0][j], t, np.maximum(e[:, i], 1e-6), i, n_robots=n_r)
        axes[0][j].set_yscale("log")
        axes[0][j].set_title(display_name(n))
        st = observer_style(n, j)
        axes[1][j].semilogy(t, np.maximum(running_max(t, np.abs(tr["omega_s"])), 1e-9), color=st["color"],
                            ls=st["ls"], lw=1.0)
        axes[1][j].set_xlabel("$t$ [s]")
        axes[0][j].grid(alpha=0.3, which="major")
        axes[1][j].grid(alpha=0.3, which="major")
    axes[0][0].set_ylabel(r"$\|e_i^p\|$, max over 0.5 s [m]")
    axes[1][0].set_ylabel(r"$|\dot\varphi - v_s|$, max over 0.5 s [1/s]")
    h, lab = axes[0][0].get_legend_handles_labels()
    fig.legend(h[:8], lab[:8], loc="upper center", ncol=min(8, n_r), frameon=False)
    save(fig, "formation_errors.png", rect=(0, 0, 1, 0.94))


def _estimates_figures(first, est_names, save) -> dict:
    """The velocity and disturbance estimates against the truth; returns the curves' specs."""
    t0 = first[est_names[0]]
    # zoom windows: the velocity estimates lie on the truth after the transient, the
    # disturbance estimates differ most in the transient
    zooms = {"estimates_velocity.png": lambda T: (2.0, T), "estimates_disturbance.png": lambda T: (0.0, 1.0)}
    specs = {"estimates_velocity.png": (("v_hat", "state", 3, "v_1", "m/s"), ("omega_hat", "state", 4, "\\omega_1", "rad/s")),
             "estimates_disturbance.png": (("sigma_v_hat", "sigma", 0, "\\sigma_1^v", "m/s$^2$"),
                                           ("sigma_omega_hat", "sigma", 1, "\\sigma_1^\\omega", "rad/s$^2$"))}
    truth_style = {"color": "k", "lw": 1.6, "label": "true value"}
    for fname, rows in specs.items():
        fig = new_figure((FIG_WIDTH, 4.4))
        axes = fig.subplots(len(rows), 1, sharex=True)
        for ax, (ek, src, col, sym, unit) in zip(axes, rows):
            truth = t0[src][:, 0, col]
            curves = [(t0["t"], truth, truth_style)]
            curves += [(first[n]["t"], first[n]["estimates"][ek][:, 0], {**observer_style(n, k), "lw": 1.0})
                       for k, n in enumerate(est_names)]
            for x, y, st in curves:
                ax.plot(x, y, **st)
            pad = 0.5 * (np.nanmax(truth) - np.nanmin(truth)) + 1e-3
            ax.set_ylim(np.nanmin(truth) - pad, np.nanmax(truth) + pad)
            ax.set_ylabel(f"${sym}$, $\\hat{{{sym}}}$ [{unit}]")
            T = float(t0["t"][-1])
            if T > 3.0:
                _zoom_inset(ax, zooms[fname](T), (0.3 * T, T), curves)
        axes[0].legend(ncol=len(est_names) + 1, loc="lower left", bbox_to_anchor=(0.0, 1.0), frameon=False)
        axes[-1].set_xlabel("$t$ [s]")
        save(fig, fname)
    return specs


def _estimation_errors_figure(first, est_names, save, specs):
    """Estimation errors over [0, 5] s (the paper's Fig. 4)."""
    fig = new_figure((FIG_WIDTH, 4.6))
    axes = fig.subplots(2, 2, sharex=True)
    for ax, (ek, src, col, sym, unit) in zip(axes.ravel(), specs["estimates_velocity.png"] + specs["estimates_disturbance.png"]):
        curves = []
        for k, n in enumerate(est_names):
            tr = first[n]
            m = tr["t"] <= 5.0
            curves.append((tr["t"][m], tr["estimates"][ek][m, 0] - tr[src][m, 0, col], {**observer_style(n, k), "lw": 1.0}))
        for x, y, st in curves:
            ax.plot(x, y, **st)
        ax.set_ylabel(f"$\\tilde{{{sym}}} = \\hat{{{sym}}} - {sym}$ [{unit}]")
        t_end = min(5.0, float(curves[0][0][-1]))
        if t_end > 1.5:
            _zoom_inset(ax, (1.0, t_end), (1.0, t_end), curves)
    for ax in axes[-1]:
        ax.set_xlabel("$t$ [s]")
    h, lab = axes[0][0].get_legend_handles_labels()
    fig.legend(h, lab, loc="upper center", ncol=len(est_names), frameon=False)
    save(fig, "estimation_errors.png", rect=(0, 0, 1, 0.95))


def _states_figure(tr, n0, save, n_r):
    fig = new_figure((FIG_WIDTH, 5.2))
    axes = fig.subplots(3, 1, sharex=True)
    for ax, col, lab in zip(axes, (2, 3, 4), ("$\\theta_i$ [rad]", "$v_i$ [m/s]", "$\\omega_i$ [rad/s]")):
        for i in range(n_r):
            robot_plot(ax, tr["t"], tr["state"][:, i, col], i, n_robots=n_r)
        ax.set_ylabel(lab)
        T = float(tr["t"][-1])
        if col != 2 and T > 3.0:  # the speeds overlap at the scale of the transient: zoom in after it
            curves = [(tr["t"], tr["state"][:, i, col], {"color": robot_style(i)["color"], "lw": 0.9})
                      for i in range(n_r)]
            _zoom_inset(ax, (2.0, T), (0.3 * T, T), curves)
    axes[0].set_title(f"{display_name(n0)}: states")
    axes[-1].set_xlabel("$t$ [s]")
    h, lab = axes[0].get_legend_handles_labels()
    fig.legend(h[:8], lab[:8], loc="upper center", ncol=min(8, n_r), frameon=False)
    save(fig, "states.png", rect=(0, 0, 1, 0.95))


def _torques_figure(tr, n0, save, n_r):
    fig = new_figure((FIG_WIDTH, 4.4))
    axes = fig.subplots(2, 2, sharex="col")
    t1 = tr["t"][1:]
    m = t1 >= 1.0
    for r, lab in enumerate(("$\\tau_i^v$ [N m]", "$\\tau_i^\\omega$ [N m]")):
        for i in range(n_r):
            robot_plot(axes[r][0], t1, tr["tau"][1:, i, r], i, n_robots=n_r)
            robot_plot(axes[r][1], t1[m], tr["tau"][1:, i, r][m], i, n_robots=n_r)
        axes[r][0].set_ylabel(lab)
    axes[0][0].set_title(f"{display_name(n0)}: torques, whole run")
    axes[0][1].set_title("$t \\geq 1$ s")
    for ax in axes[1]:
        ax.set_xlabel("$t$ [s]")
    h, lab = axes[0][0].get_legend_handles_labels()
    fig.legend(h[:8], lab[:8], loc="upper center", ncol=min(8, n_r), frameon=False)
    save(fig, "torques.png", rect=(0, 0, 1, 0.94))
