# PPO residual on the paper's controller, trained on the benchmark's own cost: ppo_residual.yaml (the
# recipe of ppo-residual-zero-2slot) with the J-aligned reward (python -m baselines.train --residual
# --config baselines/configs/ppo_residual_j.yaml; docs/rl.md, "Residual"). The one difference:
#   reward_weights   formation 1, slot/path_speed/along_speed/effort 0: the per-robot return is then
#                    -int ||e_i^p|| dt, whose mean over the robots is -J (the formation IAE, Track A's
#                    metric). failure stays 10: rewards pass VecNormalize (clip_reward 10), so a failure
#                    weight far above the return's spread is clipped to the same normalised penalty; a
#                    larger one would only inflate the return statistics whenever a failure occurs and
#                    shrink the formation signal.
residual: true
residual_init: zero
residual_scale: 0.1
timesteps: 3000000
n_formations: 32
features: body
desync: true
env_kwargs:
  init_pose_noise: [0.2, 0.05]
  arena_radius: 8.0
  neighbour_slots: 2
  reward_weights: {formation: 1.0, slot: 0.0, path_speed: 0.0, along_speed: 0.0, effort: 0.0, failure: 10.0}
curriculum:
  - until: 1000000
    env_kwargs: {leader: fixed, disturbance: {type: paper, scale: 0.25}}
  - until: 2000000
    env_kwargs: {leader: fixed}
controller_kwargs: {observer: fftESO}
normalize: {obs: true, reward: true, clip_obs: 10.0, clip_reward: 10.0, stage_count: null}
algo_kwargs:
  n_steps: 128
  batch_size: 4096
  n_epochs: 10
  learning_rate: 1.0e-3
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch: {pi: [128, 128], vf: [128, 128]}
    activation_fn: tanh
    log_std_init: -1.5
eval: {freq: 250000, episodes: 2, seed0: 10000, env_kwargs: {arena_radius: 50.0}}
checkpoint: {freq: 250000, keep: 3}
torch_threads: 1
modes:
  central:
    algo_kwargs: {n_steps: 512, batch_size: 2048}
