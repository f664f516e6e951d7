"""Evaluation of any policy on the parallel env: the shared evaluator and its metrics
(:mod:`~baselines.eval.metrics`); the Section 4 reproduction, one more caller of it: the paper's
tables (:mod:`~baselines.eval.paper`), figures (:mod:`~baselines.eval.figures`), the control-period
sweep (:mod:`~baselines.eval.dt_sweep`) and their CLI (:mod:`~baselines.eval.evaluate`); and the
Optuna search of the controller's gains (:mod:`~baselines.eval.tune`).

Imports fftenv and :mod:`baselines.control`; no learning library.
"""
