# BenchMARL task "fftenv/path_formation" (baselines.rl.benchmarl_task.FFTEnvTask.PATH_FORMATION):
# fftenv.parallel_env keyword arguments. The defaults are the RL setting of docs/rl.md: the
# paper scenario at 20 Hz (control_dt 0.05 s), 20 s episodes (400 steps), noisy starts.
scenario: paper
control_dt: 0.05
max_cycles: 400
init_pose_noise: [0.2, 0.05]
arena_radius: 8.0
