"""Evaluation of any policy on the parallel env: the shared evaluator and its metrics
(:mod:`~baselines.eval.metrics`), the Section 4 reproduction CLI (:mod:`~baselines.eval.evaluate`)
and the Optuna search of the controller's gains (:mod:`~baselines.eval.tune`).

Imports fftenv and :mod:`baselines.control`; no learning library.
"""
