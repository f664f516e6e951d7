# PPO, one policy shared by the robots (python -m baselines.train --algo ppo).
# Timesteps are robot transitions in shared mode (n_formations * n_robots per env step).
# This is the configuration of the measured run in docs/rl.md (make train-ppo).
timesteps: 3000000
n_formations: 32          # formations stepped in one simulator call (x 4 robots = 128 SB3 slots;
                          # more than TrainConfig's default: PPO's rollouts are cheap per slot)
features: body            # baselines.rl.features.FeatureBuilder: body frame, finite differences, target velocity
desync: true              # spread the first episodes over the horizon
env_kwargs:               # fftenv.parallel_env arguments on top of --scenario (the task learned)
  init_pose_noise: [0.2, 0.05]   # m, rad: varied starts (the same noise is used for evaluation)
  arena_radius: 8.0       # training only: a formation that fell apart (a robot 8 m off its slot) ends
                          # the episode as a fault (the env's failure reward) instead of wandering;
                          # evaluation uses the env's default 50 m (eval.env_kwargs)
# Curriculum: the task becomes the paper's in steps; the policy's interface stays the same.
# 1) leader moving at v_s (no path-speed adaptation (27)), the paper's disturbances x 0.25;
# 2) the same leader, full disturbances; 3) then the run's own env: the adaptive leader (27).
# (From the start on the adaptive leader, PPO settles in a local optimum in which robot 1 lags,
# the leader slows down by (27) and the formation hovers; see docs/rl.md.)
curriculum:
  - until: 1000000
    env_kwargs: {leader: fixed, disturbance: {type: paper, scale: 0.25}}
  - until: 2000000
    env_kwargs: {leader: fixed}
# --residual: a = clip(a_ctrl + residual_scale * a_policy); residual_scale and every setting
# not listed here take baselines.rl.config.TrainConfig's defaults
controller_kwargs: {observer: fftESO}
# stage_count: null carries VecNormalize's statistics into the next stage with their full weight.
# Re-weighting them at a stage switch (stage_count: 100000, the earlier default) let them jump to the
# adaptive leader's distribution within a few rollouts; the critic's targets moved with them and the
# policy collapsed there (seed 0: 0.157 m at 2.0M steps, 5.7 m at 2.25M; docs/rl.md "Across seeds").
normalize: {obs: true, reward: true, clip_obs: 10.0, clip_reward: 10.0, stage_count: null}
algo_kwargs:
  n_steps: 128            # x 128 slots = 16384 transitions per rollout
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
  central:                # fftenv/PathFormation-v1: one slot per formation
    algo_kwargs: {n_steps: 512, batch_size: 2048}
