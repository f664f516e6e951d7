# PPO residual on the paper's controller, starting exactly at it: the recipe of ppo-residual-zero-2slot
# (python -m baselines.train --residual --config baselines/configs/ppo_residual.yaml; docs/rl.md,
# "Residual"). It is ppo.yaml with these settings; the others take baselines.rl.config.TrainConfig's defaults.
#
# With residual_scale 0.5 and SB3's initialization the correction's mean starts wherever the random
# action layer puts it, so the residual first undoes its base. Here:
#   residual_init: zero   the action-mean layer starts at zero: the deterministic action is the controller's
#   residual_scale: 0.1   a correction moves the torque by at most 0.1 of its range (0.1 and 0.2 were
#                         compared on the validation seeds; 0.1 was ahead on 8 of 9 Track-A tasks)
#   neighbour_slots: 2    Track A's training settings, so the model acts on every Track-A task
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
