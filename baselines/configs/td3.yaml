# TD3, one policy shared by the robots (python -m baselines.train --algo td3).
timesteps: 1000000
features: body            # n_formations: TrainConfig's default (baselines.rl.config.DEFAULT_N_FORMATIONS)
desync: true
env_kwargs:
  init_pose_noise: [0.2, 0.05]
  arena_radius: 8.0       # training only (see ppo.yaml); evaluation uses the default 50 m
curriculum:               # as ppo.yaml
  - until: 300000
    env_kwargs: {leader: fixed, disturbance: {type: paper, scale: 0.25}}
  - until: 600000
    env_kwargs: {leader: fixed}
controller_kwargs: {observer: fftESO}
normalize: {obs: true, reward: true, clip_obs: 10.0, clip_reward: 10.0, stage_count: null}  # as ppo.yaml
algo_kwargs:
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 256
  train_freq: 1
  gradient_steps: 4
  learning_rate: 1.0e-3
  gamma: 0.99
  tau: 0.005
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  action_noise: {sigma: 0.1}   # independent Gaussian exploration noise per slot
  policy_kwargs:
    net_arch: [256, 256]
    activation_fn: relu
eval: {freq: 100000, episodes: 2, seed0: 10000, env_kwargs: {arena_radius: 50.0}}
checkpoint: {freq: 100000, keep: 2, replay_buffer: true}
torch_threads: 1
