"""Studies that score trained models beside the classical controller: the paired comparison
(:mod:`~baselines.studies.compare`), the robustness sweep (:mod:`~baselines.studies.sweep`) and the
across-training-seed statistics (:mod:`~baselines.studies.seeds`).

The top layer: it may import :mod:`baselines.rl`, :mod:`baselines.eval` and :mod:`baselines.control`.
"""
