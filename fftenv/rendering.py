"""Matplotlib rendering (imported lazily): frames of a formation run, time-series plots, the
episode animation, and the figure style every plot of the project shares (robots, path, fonts;
the policies' and observers' names and styles are the caller's: ``baselines.eval.styles``)."""

from __future__ import annotations


import numpy as np

__all__ = ["Renderer", "plot_timeseries", "save_animation", "robot_style", "robot_plot", "running_max", "paper_rc", "new_figure", "PATH_STYLE", "ROBOT_COLORS", "ROBOT_MARKERS"]

# ------------------------------------------------------------------ shared figure style
#: Okabe-Ito colour-blind-safe colours (robot i has colour i and marker i in every figure)
ROBOT_COLORS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#882255", "#555555")
ROBOT_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "h")
#: the reference path: black dashes drawn above the robots, so robot 1 tracking it cannot hide it
PATH_STYLE = {"color": "k", "ls": (0, (5, 3)), "lw": 1.2, "zorder": 10, "label": r"path $p_r(\varphi)$"}


def robot_style(i: int) -> dict:
    """Colour, marker and label of robot ``i`` (0-based); (colour, marker) pairs stay distinct
    up to 64 robots (the marker shifts by one every full colour cycle)."""
    nc = len(ROBOT_COLORS)
    return {"color": ROBOT_COLORS[i % nc], "marker": ROBOT_MARKERS[(i + i // nc) % len(ROBOT_MARKERS)],
            "label": f"robot {i + 1}"}


def robot_plot(ax, x, y, i: int, n_markers: int = 8, n_robots: int = 4, **kw):
    """``ax.plot`` of robot ``i``'s curve in its style, with ``n_markers`` markers staggered
    between robots so overlapping curves stay tellable apart."""
    st = robot_style(i)
    x = np.asarray(x)
    every = max(1, len(x) // max(1, n_markers))
    offset = int(every * (i % max(1, n_robots)) / max(1, n_robots))
    opts = {"color": st["color"], "marker": st["marker"], "ms": 4, "mfc": "white", "mew": 1.0,
            "markevery": (offset, every), "lw": 1.0, "label": st["label"], **kw}
    return ax.plot(x, y, **opts)


def running_max(t, y, window: float = 0.5):
    """The envelope ``max y`` over a centred window of ``window`` seconds (``y``: ``(T,)`` or
    ``(T, N)``), for log-scale plots: an oscillating norm dips towards 0 at every zero crossing
    and, drawn raw, becomes a tangle of spikes."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    if len(t) < 3:
        return y
    w = max(1, int(round(window / max(float(t[1] - t[0]), 1e-12))))
    if w <= 1:
        return y
    pad = [(w // 2, w - 1 - w // 2)] + [(0, 0)] * (y.ndim - 1)
    win = np.lib.stride_tricks.sliding_window_view(np.pad(y, pad, mode="edge"), w, axis=0)
    return win.max(axis=-1)


def paper_rc() -> dict:
    """rcParams of the project's figures (``matplotlib.rc_context(paper_rc())``): serif STIX text
    and mathtext as in a journal, small fonts, light grid."""
    return {"font.family": "serif", "font.serif": ["STIXGeneral", "DejaVu Serif"], "mathtext.fontset": "stix",
            "font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 8,
            "xtick.labelsize": 8, "ytick.labelsize": 8, "axes.grid": True, "grid.alpha": 0.3,
            "grid.linewidth": 0.5, "legend.framealpha": 0.9, "savefig.dpi": 150, "lines.linewidth": 1.0}


def _plt():
    try:
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover
        raise ImportError("rendering needs matplotlib: pip install matplotlib") from exc
    return plt


def new_figure(figsize, dpi=100):
    """A figure outside pyplot (no window, no global state; draws on Agg whatever the backend)."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover
        raise ImportError("rendering needs matplotlib: pip install matplotlib") from exc
    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


# ------------------------------------------------------------------ frames
class Renderer:
    """Draws the path, the leader's point, each robot as an oriented body with its heading, its
    target slot as a ghost, the graph's edges, trails and (optionally) disturbance arrows, with a
    legend. ``render(sim)`` draws a simulator's state; ``draw_frame(...)`` draws recorded arrays."""

    def __init__(self, cfg, mode="rgb_array", size=(6.0, 6.0), dpi=80, show_disturbance=True):
        self.cfg, self.mode, self.size, self.dpi = cfg, mode, size, dpi
        self.show_disturbance = show_disturbance
        self.trail: list[np.ndarray] = []
        self.fig = None
        self._path_to = -np.inf
        lap = cfg.path.period() if hasattr(cfg.path, "period") else None  # a closed path: all of it
        self._path_range(max(cfg.init_phi + 1.2 * cfg.leader.v_s * cfg.horizon, cfg.init_phi + (lap or 0.0)) + 1e-6)

    def __getstate__(self):
        # a pickled Figure comes back without its Agg canvas: copies draw on a new one
        state = self.__dict__.copy()
        state["fig"] = None
        state.pop("ax", None)
        return state

    def _path_range(self, phi_to):
        # extended when the leader runs past the drawn part (a cut path looks like a gap ahead of it)
        if phi_to > self._path_to:
            self._path_to = phi_to
            phi = np.linspace(self.cfg.init_phi, phi_to, max(400, int(40 * (phi_to - self.cfg.init_phi))))
            self.path_xy = self.cfg.path.point(phi)

    def clear(self):
        self.trail = []

    def _axes(self):
        if self.fig is None:
            if self.mode == "human":
                plt = _plt()
                plt.ion()
                self.fig = plt.figure(figsize=self.size, dpi=self.dpi)
            else:
                self.fig = new_figure(self.size, self.dpi)
            w, h = self.size  # fixed margins in inches: legend and x label below, title above
            left, bottom, top = 0.6 / w, 1.3 / h, 0.35 / h
            self.ax = self.fig.add_axes((left, bottom, 1 - left - 0.25 / w, 1 - bottom - top))
        return self.ax

    def draw_frame(self, state, phi, t, disturbance=None, trail=None, obstacles=None):
        """Draw one frame from arrays: ``state (N, 5)``, the path parameter ``phi``, the time ``t``,
        the disturbance ``(N, 2)`` (arrows; None: none), the trail ``(K, N, 2)`` (None: the
        positions of the frames drawn so far) and the obstacles ``(M, 3)`` discs ``[x, y, r]`` (None:
        none). With ``contact`` on, each robot's footprint (radius ``R_b``) is drawn too."""
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle, Polygon

        ax = self._axes()
        ax.clear()
        cfg = self.cfg
        s = np.asarray(state)
        p = s[:, :2]
        self.trail.append(p.copy())
        self.trail = self.trail[-cfg.render_trail:]
        self._path_range(float(phi) + 2.0)
        # the path above the trails (robot 1's runs along it), the bodies above both
        ax.plot(self.path_xy[:, 0], self.path_xy[:, 1], **{**PATH_STYLE, "lw": 1.0, "zorder": 2.5})
        p_r = cfg.path.point(phi)
        ax.plot(*p_r, marker="*", color="k", ms=10, ls="none", zorder=4.5)
        slots = p_r + cfg.formation
        trail = np.array(self.trail) if trail is None else np.asarray(trail)
        A = cfg.graph.adjacency
        for i, j in zip(*np.nonzero(A)):  # edge j -> i: i hears j
            ax.annotate("", xy=p[i], xytext=p[j],
                        arrowprops=dict(arrowstyle="-|>", color="0.45", lw=0.8, shrinkA=6, shrinkB=6), zorder=3)
        for i in np.flatnonzero(cfg.graph.pinning):
            ax.plot([p_r[0], p[i, 0]], [p_r[1], p[i, 1]], ls=":", color="k", lw=0.9, zorder=3)
        lo = np.minimum(self.path_xy.min(0), p.min(0)) - 1.5
        hi = np.maximum(self.path_xy.max(0), p.max(0)) + 1.5
        scale = max(0.6, 0.04 * float((hi - lo).max()))  # bodies stay visible in a wide view
        body = np.array([[1.0, 0.0], [-0.6, 0.5], [-0.6, -0.5]]) * scale
        obst = np.zeros((0, 3)) if obstacles is None else np.asarray(obstacles, dtype=float).reshape(-1, 3)
        for x, y, r in obst:
            ax.add_patch(Circle((x, y), r, fc="0.55", ec="0.2", lw=0.6, alpha=0.85, zorder=3.5))
        contact = getattr(cfg, "contact", None)
        for i in range(cfg.n_robots):
            st = robot_style(i)
            c = st["color"]
            ax.plot(trail[:, i, 0], trail[:, i, 1], color=c, lw=1.0, alpha=0.8, zorder=2)
            th = s[i, 2]
            rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
            ax.add_patch(Polygon(p[i] + body @ rot.T, closed=True, fc=c, ec="k", lw=0.5, zorder=5))
            ax.plot(*p[i], marker=st["marker"], ms=3.0, color="white", mec="white", ls="none", zorder=6)
            ax.add_patch(Circle(slots[i], 0.5 * scale, fill=False, ls="--", lw=0.9, ec=c, zorder=4))
            if contact is not None:  # the footprint of the contact test
                ax.add_patch(Circle(p[i], contact.radius[i], fill=False, lw=0.8, ec=c, alpha=0.9, zorder=5))
            if disturbance is not None:
                dv = disturbance[i][0] / 5.0
                ax.arrow(p[i, 0], p[i, 1], dv * np.cos(th), dv * np.sin(th), color="#C1272D", width=0.02,
                         head_width=0.15, length_includes_head=True, alpha=0.7, zorder=7)
        mid, half = (lo + hi) / 2, (hi - lo).max() / 2  # a square view: equal aspect with fixed limits
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"$t$ = {float(t):.2f} s,  $\\varphi$ = {float(phi):.2f}")
        ax.set_xlabel("$x$ [m]")
        ax.set_ylabel("$y$ [m]")
        ax.grid(alpha=0.3, lw=0.5)
        robots = [Line2D([], [], color=robot_style(i)["color"], marker=robot_style(i)["marker"], mfc="white",
                         ls="-", lw=1.0, ms=5, label=robot_style(i)["label"]) for i in range(min(cfg.n_robots, 8))]
        extra = [Line2D([], [], **{k: v for k, v in PATH_STYLE.items() if k != "zorder"}),
                 Line2D([], [], color="k", marker="*", ls="none", ms=9, label="leader $p_r(\\varphi)$"),
                 Line2D([], [], color="0.3", marker="o", mfc="none", ls="none", ms=8, label="slot $p_r + p_{id}$"),
                 Line2D([], [], color="0.45", lw=0.8, marker=">", ms=4, label="link $j \\to i$"),
                 Line2D([], [], color="k", ls=":", lw=0.9, label="leader link")]
        if disturbance is not None:
            extra.append(Line2D([], [], color="#C1272D", lw=1.5, label="disturbance $d_i^v$"))
        if len(obst):
            extra.append(Line2D([], [], color="0.55", marker="o", mec="0.2", ls="none", ms=8, label="obstacle"))
        # 9 pt: legible where the frame is shown at its own size (the README's animation, 360 px)
        self.fig.legend(handles=robots + extra, loc="lower center", ncol=3, fontsize=9, frameon=False,
                        bbox_to_anchor=(0.5, 0.0), handlelength=1.6, columnspacing=0.8, labelspacing=0.25)

    def render(self, sim, index=0):
        d = sim.disturbance(sim.t)[index] if self.show_disturbance else None
        obst = sim.obstacles[index] if getattr(sim, "obstacles", np.zeros((1, 0, 3))).shape[1] else None
        self.draw_frame(sim.s[index], sim.lead[index, 0], sim.t[index], d, obstacles=obst)
        self._clear_legends()
        return self._output()

    def _clear_legends(self):
        # fig.legend adds a new legend each frame: keep only the newest
        for leg in self.fig.legends[:-1]:
            leg.remove()

    def _output(self):
        self.fig.canvas.draw()
        if self.mode == "human":
            _plt().pause(1e-3)
            return None
        buf = np.asarray(self.fig.canvas.buffer_rgba())
        return buf[..., :3].copy()

    def frame_rgb(self, state, phi, t, disturbance=None, trail=None, obstacles=None) -> np.ndarray:
        """``draw_frame`` and return the picture as an ``(H, W, 3)`` uint8 array."""
        self.draw_frame(state, phi, t, disturbance, trail, obstacles)
        self._clear_legends()
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self):
        if self.fig is not None:
            if self.mode == "human":
                _plt().close(self.fig)
            self.fig = None


def save_animation(frames, path: str, fps: int = 10) -> str:
    """Write ``frames`` (a sequence of ``(H, W, 3)`` uint8 arrays) to ``path``: ``.gif`` with
    pillow (ships with matplotlib), ``.mp4`` with ffmpeg (must be on PATH). Returns ``path``."""
    import os

    frames = list(frames)
    if not frames:
        raise ValueError("save_animation: no frames to write")
    ext = os.path.splitext(path)[1].lower()
    if ext == ".gif":
        from PIL import Image

        imgs = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
        # one adaptive palette shared by all frames (keeps the file small and the colours steady),
        # taken from the first, middle and last frames so colours drawn later are in it too
        picks = [imgs[0], imgs[len(imgs) // 2], imgs[-1]]
        sample = Image.new("RGB", (picks[0].width, picks[0].height * len(picks)))
        for k, im in enumerate(picks):
            sample.paste(im, (0, k * im.height))
        pal = sample.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
        q = [im.quantize(palette=pal, dither=Image.Dither.NONE) for im in imgs]
        q[0].save(path, save_all=True, append_images=q[1:], duration=int(round(1000 / fps)), loop=0,
                  optimize=True)
        return path
    if ext == ".mp4":
        import shutil

        if shutil.which("ffmpeg") is None:
            raise RuntimeError("saving .mp4 needs ffmpeg on PATH (e.g. apt-get install ffmpeg); "
                               "save a .gif instead (pillow, no extra tool)")
        from matplotlib import animation

        h, w = np.asarray(frames[0]).shape[:2]
        fig = new_figure((w / 100, h / 100), 100)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.axis("off")
        im = ax.imshow(frames[0])
        writer = animation.FFMpegWriter(fps=fps)
        with writer.saving(fig, path, dpi=100):
            for f in frames:
                im.set_data(f)
                writer.grab_frame()
        return path
    raise ValueError(f"save_animation: unknown format {ext!r}; use .gif or .mp4")


# ------------------------------------------------------------------ time series
def plot_timeseries(history: dict, path=None):
    """Plot ``||e_i^p||``, heading, speeds and torques of a recorded episode.

    ``history`` maps ``"t" -> (T,)``, ``"e_p" -> (T, N, 2)``, ``"state" -> (T, N, 5)``,
    ``"tau" -> (T, N, 2)`` (e.g. from :func:`fftenv.record_episode`).
    Returns the figure (a pyplot figure, so notebooks show it); saves it to ``path`` if given.
    """
    import matplotlib

    plt = _plt()
    t = np.asarray(history["t"])
    with matplotlib.rc_context(paper_rc()):
        fig, axes = plt.subplots(3, 2, figsize=(7.5, 6.5), sharex=True)
        e = np.linalg.norm(np.asarray(history["e_p"]), axis=-1)
        s, tau = np.asarray(history["state"]), np.asarray(history["tau"])
        n = e.shape[1]
        series = [running_max(t, e), s[:, :, 2], s[:, :, 3], s[:, :, 4], tau[:, :, 0], tau[:, :, 1]]
        labels = [r"$\|e_i^p\|$, max over 0.5 s [m]", r"$\theta_i$ [rad]", r"$v_i$ [m/s]", r"$\omega_i$ [rad/s]",
                  r"$\tau_i^v$ [N m]", r"$\tau_i^\omega$ [N m]"]
        for ax, y, lab in zip(axes.flat, series, labels):
            for i in range(n):
                robot_plot(ax, t, y[:, i], i, n_robots=n)
            ax.set_ylabel(lab)
        axes[0, 0].set_yscale("log")
        handles, labs = axes[0, 0].get_legend_handles_labels()
        fig.legend(handles[:8], labs[:8], loc="upper center", ncol=min(n, 8), frameon=False)
        for ax in axes[-1]:
            ax.set_xlabel("$t$ [s]")
        fig.tight_layout(rect=(0, 0, 1, 0.95))
        if path is not None:
            fig.savefig(path, dpi=110)
    return fig
