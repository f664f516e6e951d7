"""The reinforcement-learning pipeline: the SB3 vector envs (:mod:`~baselines.rl.vec_env`), the
observation features and the algorithm registry (pure NumPy: :mod:`~baselines.rl.features`,
:mod:`~baselines.rl.algos`), trained-model loading (:mod:`~baselines.rl.policies`), the SB3
training CLI (:mod:`~baselines.rl.train`), RLlib (:mod:`~baselines.rl.train_rllib`) and the
BenchMARL task (:mod:`~baselines.rl.benchmarl_task`).

Imports fftenv, :mod:`baselines.control` and :mod:`baselines.eval`; SB3/torch/ray only where needed.
"""
