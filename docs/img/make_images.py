"""Regenerate every picture of the README, docs/ and the notebooks from the current code and the
shipped models: ``python docs/img/make_images.py [paper] [episode] [rl] [seeds]`` (default: all;
about 5-8 min on 2 shared cores).

* ``paper``: ``formation.png``, the paper's Section 4 run with the FFTESO (``make reproduce``'s
  ``trajectories.png``, first panel); ``paper_estimation_errors.png``, ``paper_formation_errors.png``:
  two of ``make reproduce``'s figures (the paper's Fig. 4 and Fig. 5b), shown in notebook 02;
* ``episode``: ``episode.gif``, one episode at the RL rate (20 ms, torque limits) under the
  baseline (the paper's controller with its default ``gains="auto"``), as the env renders it, at 4x
  real time; ``frame.png`` and ``quickstart_timeseries.png``, its last frame and its time series
  (notebook 01);
* ``rl``: ``rl_learning_curve.png`` and ``rl_episode_rl_rate.png``, ``make compare``'s figures at the
  RL rate (10 episodes) for the shipped median training seed ``baselines/pretrained/ppo_shared_s2``
  against the baseline (notebook 03);
* ``seeds``: ``rl_seeds_learning_curves.png``, ``make seeds``' figure for the five shipped seeds
  (README, docs/rl.md, notebook 03).
"""

import os
import shutil
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, ROOT)  # the code beside this file, not whichever checkout the venv installed

import matplotlib  # noqa: E402
import matplotlib.image  # noqa: E402

import fftenv  # noqa: E402
from baselines import PaperController  # noqa: E402
from baselines.control.controller import make_gains  # noqa: E402
from baselines.eval.figures import make_figures, plot_trajectories, trajectory_legend  # noqa: E402
from baselines.eval.paper import env_kwargs_for, run_evaluation  # noqa: E402
from fftenv.rendering import new_figure, paper_rc, plot_timeseries  # noqa: E402

PRETRAINED = os.path.join(ROOT, "baselines", "pretrained")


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
    ctrl = PaperController("fftESO", env=env)
    ep = fftenv.record_episode(env, ctrl, seed=0)
    ep.save(os.path.join(HERE, "episode.gif"), fps=10, speed=4.0, size=(4.5, 4.5), dpi=80)
    matplotlib.image.imsave(os.path.join(HERE, "frame.png"), ep.frames(every=len(ep["t"]))[-1])
    plot_timeseries(ep, os.path.join(HERE, "quickstart_timeseries.png"))


def rl_images():
    import torch

    from baselines.studies import compare

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        compare.compare(models=[os.path.join(PRETRAINED, "ppo_shared_s2")], settings=["rl_rate"], episodes=10,
                        observers=("fftESO",), out=tmp, progress=False, verbose=False)
        shutil.copy(os.path.join(tmp, "learning_curves.png"), os.path.join(HERE, "rl_learning_curve.png"))
        shutil.copy(os.path.join(tmp, "episode_rl_rate.png"), os.path.join(HERE, "rl_episode_rl_rate.png"))


def seeds_images():
    import torch

    from baselines.studies import seeds

    torch.set_num_threads(1)
    runs = sorted(os.path.join(PRETRAINED, d) for d in os.listdir(PRETRAINED) if d.startswith("ppo_shared_s"))
    res = seeds.summarize_runs(runs, episodes=10, progress=False)
    seeds.plot_curves(res, os.path.join(HERE, "rl_seeds_learning_curves.png"))


PARTS = {"paper": paper_images, "episode": episode_images, "rl": rl_images, "seeds": seeds_images}

if __name__ == "__main__":
    wanted = sys.argv[1:] or list(PARTS)
    unknown = [w for w in wanted if w not in PARTS]
    if unknown:
        sys.exit(f"make_images.py: unknown part(s) {unknown}; choose from {list(PARTS)}")
    for w in wanted:
        PARTS[w]()
    for f in sorted(os.listdir(HERE)):
        if f.endswith((".png", ".gif")):
            print(f"{os.path.join(HERE, f)}: {os.path.getsize(os.path.join(HERE, f)) // 1024} kB")
