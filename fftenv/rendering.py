"""Matplotlib rendering (imported lazily): frames of a formation run and time-series plots."""

from __future__ import annotations

import numpy as np

__all__ = ["Renderer", "plot_timeseries"]


def _plt():
    try:
        import matplotlib

        if matplotlib.get_backend().lower() not in ("agg",) and not _has_display():
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover
        raise ImportError("rendering needs matplotlib: pip install matplotlib") from exc
    return plt


def _has_display() -> bool:
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class Renderer:
    """Draws the path, the leader's point, each robot as an oriented body with its heading, its
    target slot as a ghost, the graph's edges, trails and (optionally) disturbance arrows."""

    def __init__(self, cfg, mode="rgb_array", size=(6.0, 6.0), dpi=80, show_disturbance=True):
        self.cfg, self.mode, self.size, self.dpi = cfg, mode, size, dpi
        self.show_disturbance = show_disturbance
        self.trail: list[np.ndarray] = []
        self.fig = None
        phi = np.linspace(cfg.init_phi, cfg.init_phi + 1.2 * cfg.leader.v_s * cfg.horizon + 1e-6, 400)
        self.path_xy = cfg.path.point(phi)

    def clear(self):
        self.trail = []

    def _draw(self, sim, index):
        plt = _plt()
        if self.fig is None:
            if self.mode == "human":
                plt.ion()
            self.fig, self.ax = plt.subplots(figsize=self.size, dpi=self.dpi)
        ax = self.ax
        ax.clear()
        cfg = self.cfg
        s = sim.s[index]
        p = s[:, :2]
        self.trail.append(p.copy())
        self.trail = self.trail[-cfg.render_trail:]
        ax.plot(self.path_xy[:, 0], self.path_xy[:, 1], color="0.75", lw=1.0, zorder=0)
        p_r = sim.path_point()[index]
        ax.plot(*p_r, marker="*", color="k", ms=12, zorder=5)
        slots = p_r + cfg.formation
        colors = plt.cm.tab10(np.arange(cfg.n_robots) % 10)
        trail = np.array(self.trail)
        A = cfg.graph.adjacency
        for i, j in zip(*np.nonzero(A)):  # edge j -> i
            ax.annotate("", xy=p[i], xytext=p[j], arrowprops=dict(arrowstyle="->", color="0.6", lw=0.8))
        for i in np.flatnonzero(cfg.graph.pinning):
            ax.plot([p_r[0], p[i, 0]], [p_r[1], p[i, 1]], ls=":", color="k", lw=0.8)
        scale = 0.6
        d = sim.disturbance(sim.t)[index] if self.show_disturbance else None
        for i in range(cfg.n_robots):
            c = colors[i]
            ax.plot(trail[:, i, 0], trail[:, i, 1], color=c, lw=1.0, alpha=0.7)
            th = s[i, 2]
            body = np.array([[1.0, 0.0], [-0.6, 0.5], [-0.6, -0.5]]) * scale
            rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
            ax.add_patch(plt.Polygon(p[i] + body @ rot.T, color=c, zorder=4))
            ax.add_patch(plt.Circle(slots[i], 0.25 * scale * 2, fill=False, ls="--", color=c, alpha=0.6))
            if d is not None:
                dv = d[i, 0] / 5.0
                ax.arrow(p[i, 0], p[i, 1], dv * np.cos(th), dv * np.sin(th), color="r", width=0.02,
                         head_width=0.15, length_includes_head=True, alpha=0.6)
        lo = np.minimum(self.path_xy.min(0), p.min(0)) - 3
        hi = np.maximum(self.path_xy.max(0), p.max(0)) + 3
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(f"t = {sim.t[index]:.2f} s   phi = {sim.lead[index, 0]:.2f}")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")

    def render(self, sim, index=0):
        self._draw(sim, index)
        self.fig.canvas.draw()
        if self.mode == "human":
            _plt().pause(1e-3)
            return None
        buf = np.asarray(self.fig.canvas.buffer_rgba())
        return buf[..., :3].copy()

    def close(self):
        if self.fig is not None:
            _plt().close(self.fig)
            self.fig = None


def plot_timeseries(history: dict, path=None):
    """Plot ``||e_i^p||``, speeds, torques and ``|phi' - v_s|`` of a recorded episode.

    ``history`` maps ``"t" -> (T,)``, ``"e_p" -> (T, N, 2)``, ``"state" -> (T, N, 5)``,
    ``"tau" -> (T, N, 2)``, ``"omega_s" -> (T,)`` (e.g. from :func:`fftenv.record_episode`).
    Returns the figure; saves it to ``path`` if given.
    """
    plt = _plt()
    t = np.asarray(history["t"])
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    e = np.linalg.norm(np.asarray(history["e_p"]), axis=-1)
    s, tau = np.asarray(history["state"]), np.asarray(history["tau"])
    n = e.shape[1]
    for i in range(n):
        lab = f"robot {i + 1}"
        axes[0, 0].plot(t, e[:, i], label=lab)
        axes[0, 1].plot(t, s[:, i, 2], label=lab)
        axes[1, 0].plot(t, s[:, i, 3], label=lab)
        axes[1, 1].plot(t, s[:, i, 4], label=lab)
        axes[2, 0].plot(t, tau[:, i, 0], label=lab)
        axes[2, 1].plot(t, tau[:, i, 1], label=lab)
    for ax, title in zip(axes.flat, ["||e_i^p|| [m]", "theta [rad]", "v [m/s]", "omega [rad/s]",
                                     "tau_v [N m]", "tau_omega [N m]"]):
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0, 0].set_yscale("symlog", linthresh=1e-2)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
