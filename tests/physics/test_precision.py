"""``precision="float32"``: the robots' RK4 substeps in float32 (VMAS's precision, for training); the
reproduction's float64 is the default."""

import numpy as np
import pytest

from baselines.control.controller import PaperController
from baselines.control.sampled import run_sampled
from fftenv.config import make_config
from fftenv.gym_env import PathFormationVectorEnv
from fftenv.simulator import FormationSim


def _closed_loop(precision, seconds=20.0):
    cfg = make_config("paper", precision=precision)
    sim = FormationSim(cfg, 4)
    sim.reset(np.random.default_rng(3))
    ctrl = PaperController("fftESO", gains="auto", config=cfg)
    ctrl.reset()
    errors = []
    for _ in range(10):
        run_sampled(sim, ctrl, int(round(seconds / cfg.control_dt / 10)))
        errors.append(np.linalg.norm(sim.formation_error(), axis=-1))
    return sim, np.array(errors)


def test_float32_closed_loop_stays_within_its_rounding_of_float64():
    """The paper's closed loop under the tuned controller, 20 s (1000 steps, 20 000 substeps). float32's
    unit roundoff is 6e-8; over n = 20 000 substeps of positions of about 20 m the rounding walks by about
    sqrt(n) 6e-8 20 = 2e-4 m (measured: 1e-4 m; float64's own RK4 error, h against h/2, is 5e-7 m). The
    closed loop contracts what the rounding adds, so the bound is 1e-3 m on the state's positions and on
    the formation error at every sample."""
    s64, e64 = _closed_loop("float64")
    s32, e32 = _closed_loop("float32")
    dpos = np.abs(s32.s[..., :2] - s64.s[..., :2]).max()
    assert 1e-9 < dpos < 1e-3  # float32 is in use (it is not float64), and close
    assert np.abs(e32 - e64).max() < 1e-3
    assert e32[-1].max() < 0.01  # the formation still converges


def test_float32_keeps_the_state_in_float64_and_is_deterministic():
    env = PathFormationVectorEnv(num_envs=3, precision="float32", disturbance="random")
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=5)
        rng = np.random.default_rng(0)
        for _ in range(30):
            obs, rew, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        assert env.sim.s.dtype == np.float64 and np.isfinite(obs).all()
        runs.append(env.sim.s.copy())
    np.testing.assert_array_equal(*runs)
    # the state holds float32 numbers: each is its own float32 rounding
    np.testing.assert_array_equal(runs[0][..., :2], runs[0][..., :2].astype(np.float32).astype(np.float64))


def test_precision_is_checked_and_kept():
    assert make_config(precision="float32").to_kwargs()["precision"] == "float32"
    assert "precision" not in make_config().to_kwargs()  # the default is not written
    with pytest.raises(ValueError, match="precision"):
        make_config(precision="float16")
