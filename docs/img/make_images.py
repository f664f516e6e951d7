"""Regenerate the pictures of the README and the notebooks: ``python docs/img/make_images.py``
(about 1-2 min).

* ``formation.png``: the paper's Section 4 run with the FFTESO (``make reproduce``'s
  ``trajectories.png``, first panel);
* ``paper_estimation_errors.png``, ``paper_formation_errors.png``: two of ``make reproduce``'s
  figures (the paper's Fig. 4 and Fig. 5b), shown in notebook 02;
* ``episode.gif``: one episode at the RL rate (20 ms, torque limits) under the paper's
  controller with the ``"rl"`` gains, as the env renders it, at 4x real time;
* ``frame.png`` and ``quickstart_timeseries.png``: a rendered frame and the time series of
  that episode, shown in notebook 01.

(``rl_learning_curve.png`` and ``rl_episode_rl_rate.png`` come from ``make compare`` on trained
runs: docs/rl.md.)
"""

import os
import shutil
import tempfile

import matplotlib
import matplotlib.image

import fftenv
from baselines import PaperController
from baselines.control.controller import make_gains
from baselines.eval.evaluate import env_kwargs_for, make_figures, plot_trajectories, run_evaluation, trajectory_legend
from fftenv.rendering import new_figure, paper_rc, plot_timeseries

HERE = os.path.dirname(os.path.abspath(__file__))


def paper_images():
    gains = make_gains("paper")
    pols = {o: (lambda env, o=o: PaperController(o, gains, env=env)) for o in ("fftESO", "ftESO", "lESO")}
    _, trajs = run_evaluation(pols, env_kwargs_for("paper", 1e-3, None, 20.0, None), progress=False)
    with matplotlib.rc_context(paper_rc()):
        fig = new_figure((3.6, 4.0))
        ax = fig.subplots()
        plot_trajectories(ax, trajs["fftESO"][0])
        ax.set_title("FFTESO, the paper's Section 4")
        fig.legend(handles=trajectory_legend(4), loc="lower center", ncol=2, frameon=False, fontsize=7)
        fig.tight_layout(rect=(0, 0.16, 1, 1))
        fig.savefig(os.path.join(HERE, "formation.png"), dpi=130)
    with tempfile.TemporaryDirectory() as tmp:
        make_figures(trajs, tmp)
        for name in ("estimation_errors", "formation_errors"):
            shutil.copy(os.path.join(tmp, f"{name}.png"), os.path.join(HERE, f"paper_{name}.png"))


def episode_images():
    env = fftenv.parallel_env(scenario="paper", render_mode="rgb_array")
    ctrl = PaperController("fftESO", gains="rl", env=env)
    ctrl.reset(seed=0)
    ep = fftenv.record_episode(env, ctrl.act, seed=0)
    ep.save(os.path.join(HERE, "episode.gif"), fps=10, speed=4.0, size=(4.5, 4.5), dpi=80)
    matplotlib.image.imsave(os.path.join(HERE, "frame.png"), ep.frames(every=len(ep["t"]))[-1])
    plot_timeseries(ep, os.path.join(HERE, "quickstart_timeseries.png"))


if __name__ == "__main__":
    paper_images()
    episode_images()
    for f in sorted(os.listdir(HERE)):
        if f.endswith((".png", ".gif")):
            print(f"{os.path.join(HERE, f)}: {os.path.getsize(os.path.join(HERE, f)) // 1024} kB")
