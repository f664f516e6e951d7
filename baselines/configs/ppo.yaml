# PPO, one policy shared by the robots (python -m baselines.train --algo ppo).
# Timesteps are robot transitions in shared mode (n_formations * n_robots per env step).
timesteps: 2000000
n_formations: 32          # formations stepped in one simulator call (x 4 robots = 128 SB3 slots)
features: body            # baselines.vec_env.FeatureBuilder: body frame + finite differences
desync: true              # spread the first episodes over the horizon
env_kwargs:               # fftenv.parallel_env arguments on top of --scenario
  init_pose_noise: [0.2, 0.05]   # m, rad: varied starts (the same noise is used for evaluation)
residual_scale: 0.5       # --residual: a = clip(a_ctrl + residual_scale * a_policy)
controller_kwargs: {observer: fftESO}
normalize: {obs: true, reward: true, clip_obs: 10.0, clip_reward: 10.0}
algo_kwargs:
  n_steps: 128            # x 128 slots = 16384 transitions per rollout
  batch_size: 2048
  n_epochs: 5
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: {pi: [128, 128], vf: [128, 128]}
    activation_fn: tanh
    log_std_init: -1.0
eval: {freq: 250000, episodes: 2, seed0: 10000}
checkpoint: {freq: 250000, keep: 3}
torch_threads: 1
modes:
  central:                # fftenv/PathFormation-v0: one slot per formation
    n_formations: 32
    algo_kwargs: {n_steps: 256, batch_size: 1024}
