# BenchMARL task config for the benchmark's nominal-v1 training settings: the env of
# baselines/bench/tasks/nominal-v1.json (paper scenario, 20 ms control step, torque limits
# [200, 100], 4 robots, 20 s = 1000 steps, noisy starts) with its training-only overrides
# (arena_radius 8, neighbour_slots 2: Track A's common observation layout).
# tests/bench/test_adapters.py checks that it equals load_task("nominal-v1").env_kwargs("train").
scenario: paper
init_pose_noise: [0.2, 0.05]
control_dt: 0.02
tau_max: [200.0, 100.0]
n_robots: 4
max_cycles: 1000
arena_radius: 8.0
neighbour_slots: 2
