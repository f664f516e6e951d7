"""Regenerate the README's pictures: ``python docs/img/make_images.py`` (about 1 min).

* ``formation.png``: the paper's Section 4 run with the FFTESO (``make reproduce``'s
  ``trajectories.png``, first panel);
* ``episode.gif``: one episode at the RL rate (20 ms, torque limits) under the paper's
  controller with the ``"rl"`` gains, as the env renders it, at 4x real time.

(``rl_learning_curve.png`` and ``rl_episode_rl_rate.png`` come from ``make compare`` on trained
runs: docs/rl.md.)
"""

import os

import matplotlib

import fftenv
from baselines import PaperController
from baselines.evaluate import trajectory_legend, env_kwargs_for, plot_trajectories, run_policy
from fftenv.rendering import new_figure, paper_rc

HERE = os.path.dirname(os.path.abspath(__file__))


def formation_png(path):
    traj = run_policy(env_kwargs_for("paper", 1e-3, None, 20.0, None),
                      lambda env: PaperController("fftESO", "paper", env=env))
    with matplotlib.rc_context(paper_rc()):
        fig = new_figure((3.6, 4.0))
        ax = fig.subplots()
        plot_trajectories(ax, traj)
        ax.set_title("FFTESO, the paper's Section 4")
        fig.legend(handles=trajectory_legend(4), loc="lower center", ncol=2, frameon=False, fontsize=7)
        fig.tight_layout(rect=(0, 0.16, 1, 1))
        fig.savefig(path, dpi=130)


def episode_gif(path):
    env = fftenv.parallel_env(scenario="paper")
    ctrl = PaperController("fftESO", gains="rl", env=env)
    ctrl.reset(seed=0)
    ep = fftenv.record_episode(env, ctrl.act, seed=0)
    ep.save(path, fps=10, speed=4.0, size=(4.5, 4.5), dpi=80)


if __name__ == "__main__":
    formation_png(os.path.join(HERE, "formation.png"))
    episode_gif(os.path.join(HERE, "episode.gif"))
    for f in ("formation.png", "episode.gif"):
        print(f"wrote {os.path.join(HERE, f)} ({os.path.getsize(os.path.join(HERE, f)) // 1024} kB)")
