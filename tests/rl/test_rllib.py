"""Opt-in runs of baselines.rl.train_rllib: ``fftenv.parallel_env`` unchanged under RLlib's
PettingZoo wrapper, one shared PPO policy over the robots, on a local Ray cluster and on an
existing one (``--address``). Needs the ``rllib`` extra in its own venv (``make rllib-deps``:
ray[rllib] pins its own gymnasium) and runs with ``make test-rllib``; without Ray the module is
skipped. Ray stays on 127.0.0.1 here."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

# a Ray cluster on loopback only; read when ray is first imported
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

pytest.importorskip("ray.rllib")

from baselines.rl.train_rllib import train as train_rllib  # noqa: E402

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
ROBOTS = ["robot_1", "robot_2", "robot_3", "robot_4"]

#: one small PPO iteration: 100-step episodes, 1000 env steps per iteration, one epoch
SMALL = dict(env_kwargs={"max_cycles": 100}, train_batch_size=1000, minibatch_size=250, num_epochs=1,
             hidden=(32, 32), verbose=False)
SMALL_ARGS = ["--env-kwargs", json.dumps(SMALL["env_kwargs"]), "--train-batch-size", "1000",
              "--minibatch-size", "250", "--num-epochs", "1"]


def _check_shared_run(res, out):
    row = res["iterations"][0]
    assert row["env_steps"] >= 1000 and row["episode_return_mean"] is not None
    # every robot acts through the one policy "shared", and only that module is trained
    assert res["policies"] == ["shared"] and res["trained_modules"] == ["shared"]
    assert res["agent_to_module"] == {r: "shared" for r in ROBOTS}
    assert list(row["module_episode_returns_mean"]) == ["shared"]
    assert sorted(row["agent_episode_returns_mean"]) == ROBOTS
    assert os.path.isdir(os.path.join(res["checkpoint"], "learner_group", "learner", "rl_module", "shared"))
    assert os.path.isfile(os.path.join(out, "progress.json"))


def test_rllib_one_iteration_two_env_runners(tmp_path):
    """One PPO iteration with 2 env runners on a local Ray cluster (started and shut down here)."""
    import ray

    out = str(tmp_path / "rllib")
    res = train_rllib(num_env_runners=2, iterations=1, out=out, num_cpus=2, **SMALL)
    _check_shared_run(res, out)
    assert res["num_env_runners"] == 2 and res["cluster_resources"]["CPU"] == 2
    assert not ray.is_initialized()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_rllib_cli_joins_existing_cluster(tmp_path):
    """``--address``: a head node started with ``ray start --head --block`` (ended by its pid),
    the CLI joins it for one iteration and leaves it running."""
    port = _free_port()
    # its own short temp dir (unix socket paths), so /tmp/ray/ray_current_cluster is not left behind
    temp_dir = tempfile.mkdtemp(prefix="rayt", dir="/tmp")
    env = dict(os.environ, RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0")
    ray_cli = str(Path(sys.executable).with_name("ray"))
    head = subprocess.Popen([ray_cli, "start", "--head", "--block", "--num-cpus", "2", "--port", str(port),
                             "--node-ip-address", "127.0.0.1", "--temp-dir", temp_dir, "--include-dashboard", "false",
                             "--disable-usage-stats"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        address = f"127.0.0.1:{port}"
        deadline = time.monotonic() + 120
        while subprocess.run([ray_cli, "status", "--address", address], env=env, capture_output=True).returncode:
            assert head.poll() is None, "ray start --head exited"
            assert time.monotonic() < deadline, "the Ray head did not come up in 120 s"
            time.sleep(2)
        out = str(tmp_path / "rllib_cli")
        proc = subprocess.run([sys.executable, "-m", "baselines.train_rllib", "--address", address,
                               "--num-env-runners", "2", "--iterations", "1", "--out", out, *SMALL_ARGS],
                              cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        assert "[rllib] iter    1:" in proc.stdout
        res = json.load(open(os.path.join(out, "summary.json")))
        _check_shared_run(res, out)
        assert res["address"] == address and res["cluster_resources"]["CPU"] == 2
        assert head.poll() is None, "the CLI must leave a cluster it joined running"
    finally:
        # `ray start --block` ends the processes it started when it gets SIGTERM
        head.send_signal(signal.SIGTERM)
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait()
        shutil.rmtree(temp_dir, ignore_errors=True)


def test_rllib_export_equals_rllib_deterministic_action(tmp_path):
    """``export_algorithm``'s folder, read by the NumPy adapter (``rllib:DIR``), acts as RLlib's own
    ``explore=False`` pipeline: the MeanStdFilter of each robot (frozen), the module's
    ``forward_inference``, the deterministic ``TorchDiagGaussian`` sample and ``unsquash_action``."""
    import numpy as np
    import ray
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.utils.spaces.space_utils import unsquash_action

    import fftenv
    from baselines.bench.adapters import ExportedPolicy
    from baselines.bench.tasks import load_task
    from baselines.rl.rllib_export import export_algorithm, mean_std_filter
    from baselines.rl.train_rllib import build_config

    kw = load_task("nominal-v1").env_kwargs("train")
    scenario = kw.pop("scenario")
    kw["max_cycles"] = 100
    ray.init(address="local", num_cpus=1, include_dashboard=False)
    try:
        config = build_config(scenario, kw, num_env_runners=0, train_batch_size=500, minibatch_size=250,
                              num_epochs=1, hidden=(16, 16), seed=0)
        algo = config.build_algo()
        algo.train()
        module = algo.get_module("shared")
        with torch.no_grad():  # a steeper head, so that the action clip acts on some robots
            for m in module.pi.modules():
                if isinstance(m, torch.nn.Linear):
                    m.weight.mul_(4.0)
        out = tmp_path / "export"
        spec = export_algorithm(algo, str(out), ROBOTS, meta={"training": {"seed": 0, "env_kwargs": {
            "scenario": scenario, **kw}}})
        assert spec["obs_normalization"]["agents"] == ROBOTS and min(spec["obs_normalization"]["counts"]) >= 500
        par = fftenv.parallel_env(scenario=scenario, **kw)
        rows = []
        for s in range(3):
            o, _ = par.reset(seed=s)
            rows.append(np.stack([o[a] for a in ROBOTS]))
        obs = np.stack(rows).astype(np.float32)  # (3, 4, 29)
        obs[2] *= 30.0  # far off: the filter's clip acts
        filters = algo.env_runner._env_to_module
        from ray.rllib.connectors.env_to_module.mean_std_filter import MeanStdFilter

        flt = [c for c in filters.connectors if isinstance(c, MeanStdFilter)][0]._filters
        space = par.action_space(ROBOTS[0])
        ref = np.zeros((3, 4, 2))
        for i, agent in enumerate(ROBOTS):
            x = flt[agent](obs[:, i], update=False)
            with torch.no_grad():
                logits = module.forward_inference({Columns.OBS: torch.as_tensor(x)})[Columns.ACTION_DIST_INPUTS]
            dist = module.get_inference_action_dist_cls().from_logits(logits).to_deterministic()
            ref[:, i] = unsquash_action(dist.sample().numpy(), space)
        assert mean_std_filter(algo.env_runner)["robot_1"]["n"] >= 500
        algo.stop()
    finally:
        ray.shutdown()
    pol = ExportedPolicy(str(out), fftenv.make_config(scenario, **kw), library="rllib")
    got = pol.act_batch(obs.astype(np.float64))
    np.testing.assert_allclose(got, ref, atol=1e-5, rtol=0)
    assert (np.abs(ref) == 1.0).any() and (np.abs(ref) < 1.0).any()  # clipped and unclipped actions
