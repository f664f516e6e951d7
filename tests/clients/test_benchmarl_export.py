"""The BenchMARL side of the benchmark's ``benchmarl:DIR`` adapter, in ``.venv-clients`` (marker ``clients``):
the batched task env equals the parallel env, and an exported MAPPO/IPPO policy acts as BenchMARL's
own deterministic policy (``ExplorationType.DETERMINISTIC``) to float32 precision."""

from __future__ import annotations

import numpy as np
import pytest

import fftenv
from baselines.bench.tasks import load_task

pytestmark = pytest.mark.clients


def test_nominal_yaml_is_the_task_training_env():
    pytest.importorskip("benchmarl")
    import yaml

    from baselines.rl.benchmarl_task import NOMINAL_V1_YAML

    with open(NOMINAL_V1_YAML, encoding="utf-8") as f:
        assert yaml.safe_load(f) == load_task("nominal-v1").env_kwargs("train")


def test_batched_env_equals_parallel_env():
    torch = pytest.importorskip("torch")
    pytest.importorskip("benchmarl")
    from torchrl.envs.utils import check_env_specs

    from baselines.rl.benchmarl_task import FFTEnvBatched

    kw = load_task("nominal-v1").env_kwargs("train") | {"max_cycles": 30}
    check_env_specs(FFTEnvBatched(kw, 3, seed=5), seed=None)
    env = FFTEnvBatched(kw, 3, seed=5)
    td = env.reset()
    par = fftenv.parallel_env(**kw)
    obs, _ = par.reset(seed=6)  # formation k starts as reset(seed=seed + k)
    rng = np.random.default_rng(0)
    for t in range(35):  # crosses the end of the 30-step episode
        np.testing.assert_array_equal(td["robot", "observation"][1].numpy(), np.stack([obs[a] for a in par.possible_agents]))
        np.testing.assert_array_equal(td["state"][1].numpy(), par.state())
        a = rng.uniform(-0.2, 0.2, (3, 4, 2)).astype(np.float32)
        td["robot", "action"] = torch.as_tensor(a)
        out = env.step(td)
        obs, rew, term, trunc, _ = par.step({ag: a[1, j] for j, ag in enumerate(par.possible_agents)})
        np.testing.assert_allclose(out["next", "robot", "reward"][1, :, 0].numpy(),
                                   [rew[ag] for ag in par.possible_agents], rtol=1e-6, atol=1e-7)
        assert bool(out["next", "done"][1]) == (term["robot_1"] or trunc["robot_1"])
        if t == 29:
            assert bool(out["next", "truncated"].all())
            break
        td = out["next"]


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_exported_policy_equals_benchmarl(tmp_path, algo):
    torch = pytest.importorskip("torch")
    pytest.importorskip("benchmarl")
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from baselines.bench.adapters import ExportedPolicy
    from baselines.rl.benchmarl_task import main
    kw = load_task("nominal-v1").env_kwargs("train")
    out = tmp_path / "export"
    import baselines.rl.benchmarl_task as bt
    from benchmarl.experiment import Experiment

    captured = {}

    orig_run = Experiment.run

    def run(self):  # keep the experiment to compare its policy with the export
        captured["exp"] = self
        return orig_run(self)

    Experiment.run = run
    try:
        assert main(["--algo", algo, "--frames", "600", "--batched", "--n-envs", "3", "--frames-per-batch", "300",
                     "--minibatch-size", "150", "--minibatch-iters", "2", "--lr", "1e-3", "--evaluations", "0",
                     "--hidden", "16,16", "--task-yaml", str(bt.NOMINAL_V1_YAML), "--out", str(tmp_path / "run"),
                     "--export", str(out)]) == 0
    finally:
        Experiment.run = orig_run
    exp = captured["exp"]
    pol = ExportedPolicy(str(out), load_task("nominal-v1").config("train"), library="benchmarl")
    assert pol.spec["training"]["frames"] == 600 and pol.spec["training"]["robot_transitions"] == 2400
    # sample observations: the env's own, one scaled far off the training distribution
    par = fftenv.parallel_env(**kw)
    rows = []
    for s in range(4):
        o, _ = par.reset(seed=s)
        rows.append(np.stack([o[a] for a in par.possible_agents]))
    obs = np.stack(rows).astype(np.float32)
    obs[3] *= 40.0
    policy = exp.algorithm.get_policy_for_loss("robot")
    td = TensorDict({"robot": TensorDict({"observation": torch.as_tensor(obs)}, batch_size=(4, 4))}, batch_size=(4,))
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        ref = policy(td)["robot", "action"].numpy()
    got = pol.act_batch(obs.astype(np.float64))
    assert got.shape == (4, 4, 2)
    np.testing.assert_allclose(got, ref, atol=1e-5, rtol=0)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():  # and sampling differs: a real check
        assert not np.allclose(policy(td)["robot", "action"].numpy(), ref, atol=1e-3)
