"""Classical baseline for fftenv: the paper's FFTESO-based distributed formation controller
(Fan et al. 2022), its comparison observers, and the common evaluator.

>>> import fftenv
>>> from baselines import PaperController
>>> env = fftenv.parallel_env(scenario="paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None)
>>> policy = PaperController("fftESO", gains="paper", env=env)

``python -m baselines.evaluate --scenario paper --out results/paper`` reproduces Section 4.
"""

from baselines.control.controller import GAIN_SETS, BaselineGains, Mailbox, PaperController, make_gains
from baselines.control.differentiator import TDParams, TrackingDifferentiator
from baselines.control.laws import ControlGains
from baselines.eval.metrics import episode_metrics, evaluate_policy, rollout
from baselines.control.observers import OBSERVERS, ExtendedStateObserver, ObserverGains

__all__ = ["PaperController", "Mailbox", "BaselineGains", "GAIN_SETS", "make_gains", "ObserverGains",
           "ControlGains", "TDParams", "TrackingDifferentiator", "ExtendedStateObserver", "OBSERVERS",
           "evaluate_policy", "episode_metrics", "rollout"]
