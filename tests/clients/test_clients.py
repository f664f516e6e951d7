"""The ``clients`` tier: fftenv unchanged under the MARL libraries researchers train with, one
short real run each. TorchRL: ``PettingZooWrapper`` over the parallel and the AEC env with
``check_env_specs`` and a MAPPO-style collection (centralised critic on ``state()``);
``GymEnv("fftenv/PathFormation-v1")`` and ``GymWrapper`` over ``gym.make_vec``. BenchMARL:
MAPPO (3000 frames), IPPO and MASAC (1000 each) on the task of :mod:`baselines.rl.benchmarl_task`. Tianshou: PPO on the Gymnasium id and a
PettingZoo collector.

Opt-in (marker ``clients``, deselected by default): ``make test-clients`` builds
``.venv-clients`` (torch CPU, torchrl, benchmarl, tianshou) and runs this file. Versions and
timings: docs/clients.md.
"""

from __future__ import annotations

import numpy as np
import pytest

import fftenv
from fftenv.infos import INFO_KEYS

pytestmark = pytest.mark.clients

KW = dict(control_dt=0.05, physics_dt=0.01)


# ----------------------------------------------------------------------------- TorchRL


@pytest.mark.parametrize("form", ["parallel", "aec"])
def test_torchrl_pettingzoo_wrapper(form):
    pytest.importorskip("torchrl")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    base = fftenv.parallel_env(**KW, max_cycles=8) if form == "parallel" else fftenv.env(**KW, max_cycles=8)
    env = PettingZooWrapper(base, return_state=True, use_mask=form == "aec")
    check_env_specs(env, seed=0)
    robots = [f"robot_{i}" for i in range(1, 5)]
    # TorchRL's default groups: by name prefix for the parallel form, one per agent for the AEC form
    groups = {"robot": robots} if form == "parallel" else {a: [a] for a in robots}
    assert env.group_map == groups
    assert env.observation_spec["state"].shape[-1] == 43  # 10 N + 3
    r = env.rollout(12, break_when_any_done=False)  # crosses the end of an episode (8 steps)
    for g, members in groups.items():
        assert set(env.observation_spec[g, "info"].keys()) == set(INFO_KEYS)
        assert r["next", g, "info", "reward_formation"].shape == (12, len(members))  # (time, robot)
    assert r["next", "state"].isfinite().all()
    if form == "parallel":
        assert bool(r["next", "truncated"][7].all()) and not bool(r["next", "truncated"][6].any())


def test_torchrl_mappo_collection():
    """Two collected batches, GAE with a centralised critic on the global state, a PPO update."""
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchrl")
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torch import nn
    from torchrl.collectors import Collector  # SyncDataCollector before TorchRL 0.11, removed in 0.13
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.modules import MLP, MultiAgentMLP, ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    torch.manual_seed(0)
    env = PettingZooWrapper(fftenv.parallel_env(**KW, max_cycles=40), return_state=True)
    g, n = "robot", 4
    D, S = env.observation_spec[g, "observation"].shape[-1], env.observation_spec["state"].shape[-1]
    net = nn.Sequential(MultiAgentMLP(n_agent_inputs=D, n_agent_outputs=4, n_agents=n, centralised=False,
                                      share_params=True, depth=1, num_cells=32), NormalParamExtractor())
    policy = ProbabilisticActor(
        TensorDictModule(net, in_keys=[(g, "observation")], out_keys=[(g, "loc"), (g, "scale")]),
        in_keys=[(g, "loc"), (g, "scale")], out_keys=[(g, "action")], distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0}, return_log_prob=True, log_prob_key=(g, "sample_log_prob"))

    class StateCritic(nn.Module):  # one value per robot from the global state
        def __init__(self):
            super().__init__()
            self.mlp = MLP(in_features=S, out_features=n, num_cells=[32])

        def forward(self, s):
            return self.mlp(s).unsqueeze(-1)

    critic = TensorDictModule(StateCritic(), in_keys=["state"], out_keys=[(g, "state_value")])
    loss = ClipPPOLoss(actor_network=policy, critic_network=critic, normalize_advantage=False)
    loss.set_keys(reward=(g, "reward"), action=(g, "action"), sample_log_prob=(g, "sample_log_prob"),
                  value=(g, "state_value"), done=(g, "done"), terminated=(g, "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    opt = torch.optim.Adam(loss.parameters(), 1e-3)
    before = [p.detach().clone() for p in loss.parameters()]
    collector = Collector(env, policy, frames_per_batch=100, total_frames=200)
    n_batches = 0
    for data in collector:
        assert data["next", g, "reward"].shape == (100, n, 1)
        with torch.no_grad():
            loss.value_estimator(data, params=loss.critic_network_params, target_params=loss.target_critic_network_params)
        out = loss(data)
        total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
        assert torch.isfinite(total)
        opt.zero_grad()
        total.backward()
        opt.step()
        n_batches += 1
    collector.shutdown()
    assert n_batches == 2
    assert any(not torch.equal(a, b) for a, b in zip(before, loss.parameters()))


def test_torchrl_gym_env_and_vector_env():
    pytest.importorskip("torchrl")
    import gymnasium as gym
    from torchrl.envs.libs.gym import GymEnv, GymWrapper
    from torchrl.envs.utils import check_env_specs

    single = GymEnv("fftenv/PathFormation-v1", **KW, max_cycles=6)  # TorchRL drops frameskip on our TypeError
    check_env_specs(single, seed=0)
    vec = GymWrapper(gym.make_vec("fftenv/PathFormation-v1", num_envs=3, vectorization_mode="vector_entry_point",
                                  **KW, max_cycles=5))
    check_env_specs(vec, seed=0)
    r = vec.rollout(8, break_when_any_done=False)
    assert r.batch_size == (3, 8)
    assert r["next", "termination_code"].shape == (3, 8, 4) and r["next", "reward_formation"].shape == (3, 8, 4)
    assert bool(r["next", "truncated"][:, 4].all())
    # same-step autoreset: "next" at the last step is the final observation, the step after starts anew
    first = r["observation"][:, 0]
    assert not bool((r["next", "observation"][:, 4] == first).all())
    assert bool((r["observation"][:, 5] == first).all())


# ----------------------------------------------------------------------------- BenchMARL


def test_benchmarl_mappo(tmp_path):
    pytest.importorskip("benchmarl")
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from baselines.rl.benchmarl_task import DEFAULT_YAML, FFTEnvTask

    assert FFTEnvTask.PATH_FORMATION.get_from_yaml().config["control_dt"] == 0.05  # the shipped yaml loads
    assert DEFAULT_YAML.is_file()
    task = FFTEnvTask.PATH_FORMATION.get_task(config=dict(KW, max_cycles=100))
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = 3000
    cfg.on_policy_collected_frames_per_batch = 1000
    cfg.on_policy_n_envs_per_worker = 2
    cfg.on_policy_n_minibatch_iters = 2
    cfg.on_policy_minibatch_size = 250
    cfg.loggers, cfg.render, cfg.evaluation, cfg.create_json, cfg.checkpoint_at_end = [], False, False, False, False
    cfg.save_folder = str(tmp_path)
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg)
    exp.run()
    assert exp.total_frames == 3000 and exp.n_iters_performed == 3


# ----------------------------------------------------------------------------- Tianshou


def _tianshou_actor(obs_space, act_space):
    from torch.distributions import Independent, Normal
    from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic

    actor = ContinuousActorProbabilistic(preprocess_net=Net(state_shape=obs_space.shape, hidden_sizes=[32]),
                                         action_shape=act_space.shape, unbounded=True)
    return actor, ProbabilisticActorPolicy(actor=actor, dist_fn=lambda ls: Independent(Normal(*ls), 1),
                                           action_space=act_space, action_scaling=False, action_bound_method="clip")


def test_tianshou_ppo_on_the_gym_id():
    torch = pytest.importorskip("torch")
    pytest.importorskip("tianshou")
    import gymnasium as gym
    from tianshou.algorithm import PPO
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv
    from tianshou.trainer import OnPolicyTrainerParams
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousCritic

    torch.manual_seed(0)
    make = lambda: gym.make("fftenv/PathFormation-v1", **KW, max_cycles=50)  # noqa: E731
    env = make()
    _, policy = _tianshou_actor(env.observation_space, env.action_space)
    critic = ContinuousCritic(preprocess_net=Net(state_shape=env.observation_space.shape, hidden_sizes=[32]))
    algo = PPO(policy=policy, critic=critic, optim=AdamOptimizerFactory(lr=3e-4))
    train = Collector(algo, DummyVectorEnv([make, make]), VectorReplayBuffer(1000, 2))  # checks the buffer for NaNs
    test = Collector(algo, DummyVectorEnv([make]))
    stats = algo.run_training(OnPolicyTrainerParams(
        training_collector=train, test_collector=test, max_epochs=1, epoch_num_steps=400,
        collection_step_num_env_steps=200, update_step_num_repetitions=2, batch_size=64,
        test_step_num_episodes=1, show_progress=False, verbose=False))
    assert stats.train_step == 400 and stats.update_step == 2 and np.isfinite(stats.best_reward)
    info = train.buffer.info
    assert info["termination_code"].shape == (train.buffer.maxsize, 4) and info["termination_code"].dtype == np.int64


def test_tianshou_pettingzoo_collector():
    pytest.importorskip("tianshou")
    from tianshou.algorithm.multiagent.marl import MultiAgentPolicy
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv, PettingZooEnv

    make = lambda: PettingZooEnv(fftenv.env(**KW, max_cycles=30))  # noqa: E731  (the AEC form)
    env = make()
    _, shared = _tianshou_actor(env.observation_space, env.action_space)  # one policy for every robot
    policy = MultiAgentPolicy({a: shared for a in env.agents})
    c = Collector(policy, DummyVectorEnv([make, make]), VectorReplayBuffer(2000, 2))
    stats = c.collect(n_step=4 * 30 * 2 * 2, reset_before_collect=True)  # two episodes per env, 4 robot turns a step
    assert stats.n_collected_episodes == 4 and stats.n_collected_steps == 480
    assert stats.returns.shape == (4, 4) and np.isfinite(stats.returns).all()
    assert set(INFO_KEYS) <= set(c.buffer.info.keys())


@pytest.mark.parametrize("algo", ["IppoConfig", "MasacConfig"])
def test_benchmarl_ippo_and_masac(algo, tmp_path):
    """The other algorithms docs/clients.md shows: two short iterations each (on- and off-policy)."""
    pytest.importorskip("benchmarl")
    from benchmarl import algorithms
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from baselines.rl.benchmarl_task import FFTEnvTask

    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = 1000
    cfg.on_policy_collected_frames_per_batch = cfg.off_policy_collected_frames_per_batch = 500
    cfg.on_policy_n_envs_per_worker = cfg.off_policy_n_envs_per_worker = 1
    cfg.on_policy_n_minibatch_iters, cfg.on_policy_minibatch_size = 1, 250
    cfg.off_policy_n_optimizer_steps, cfg.off_policy_train_batch_size = 5, 64
    cfg.loggers, cfg.render, cfg.evaluation, cfg.create_json, cfg.checkpoint_at_end = [], False, False, False, False
    cfg.save_folder = str(tmp_path)
    exp = Experiment(task=FFTEnvTask.PATH_FORMATION.get_task(config=dict(KW, max_cycles=100)),
                     algorithm_config=getattr(algorithms, algo).get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg)
    exp.run()
    assert exp.total_frames == 1000 and exp.n_iters_performed == 2
