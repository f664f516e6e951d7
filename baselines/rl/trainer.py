"""The training run as an object: :class:`Trainer` builds the env and the model of a
:class:`~baselines.rl.config.RunSpec` in its folder (new, or resumed from a checkpoint), trains
through the curriculum stages, saves the final files and closes the env::

    trainer = Trainer(spec, RunFolder(out))
    trainer.setup()      # envs, model (new or from the checkpoint), config.json, callbacks
    trainer.learn()      # the curriculum stages not yet done (Ctrl-C: trainer.interrupted())
    result = trainer.save()   # final checkpoint, model.zip, vecnormalize.*, timing.json
    trainer.close()

:meth:`Trainer.run` is that sequence. The run's progress is a typed :class:`RunState`.
"""

from __future__ import annotations

import copy
import os
import platform
import signal
import time
from dataclasses import dataclass, field

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.utils import get_schedule_fn
from stable_baselines3.common.vec_env import VecFrameStack, VecMonitor, VecNormalize

from fftenv.config import make_config

from baselines.cli import command_line, duration_text, interrupt_note, read_json
from baselines.rl.algos import ALGOS
from baselines.rl.callbacks import Checkpoint, EnvStats, Evaluate, ProgressBar, RunClock, say
from baselines.rl.config import RunSpec, curriculum_stages, stage_learning_rates
from baselines.rl.features import FeatureBuilder
from baselines.rl.policies import read_run_config
from baselines.rl.run_folder import CheckpointError, RunFolder
from baselines.rl.safe_load import fill_critic, load_norm_stats, policy_kwargs_from_spec, read_policy_state
from baselines.rl.vec_env import MixtureVecEnv, Timers, make_vec_env
from baselines.safeio import atomic_write_json

__all__ = ["Trainer", "RunState", "versions", "timing_report", "timing_text", "STAGE_SEED_STRIDE",
           "RESUME_SEED_STRIDE", "PPO_TIMESTEPS_PER_S", "MAX_ROLLOUT_TRANSITIONS"]

#: PPO (shared, 16 formations) measured 3.0 M timesteps in 447 s on 2 shared cores (README): the
#: rate behind the expected duration printed at the start
PPO_TIMESTEPS_PER_S = 6700.0
#: PPO's rollout buffer (n_steps x slots transitions) is allocated at once: 2**24 transitions of
#: 33 features are ~2.2 GB with their values and advantages
MAX_ROLLOUT_TRANSITIONS = 1 << 24
#: curriculum stage k > 0 draws its episodes from env seed ``seed + STAGE_SEED_STRIDE * (k + 1)``:
#: a stream of its own, not the first stage's episodes again. A prime (the 10 000th), so that the
#: streams of seeds 0, 1, 2, ... and of the stages do not coincide for any small seed difference
STAGE_SEED_STRIDE = 104729
#: a run resumed at timestep t draws its episodes from env seed ``seed + RESUME_SEED_STRIDE * (t + 1)``:
#: new episodes, not a replay of those the run trained on before the checkpoint. A prime (the
#: 1000th) other than the stage stride, for the same reason
RESUME_SEED_STRIDE = 7919


@dataclass
class RunState:
    """Where a run stands in this process (what the untyped ``meta`` dict once carried besides the config)."""

    stages: list  # [(until_timesteps, env_kwargs)] of the whole run
    stage_lr: list  # the learning rate of each stage (None: the algorithm's)
    start: int = 0  # timesteps at the start of this process (a resume's checkpoint)
    stage: int = 0  # the stage being trained
    learn_s: float = 0.0  # wall seconds inside the learn window of this process
    ckpt_in_learn_s: float = 0.0  # the checkpoints' share of it
    done: bool = False  # the learn window ended normally
    timing: dict = field(default_factory=dict)


def versions() -> dict:
    import gymnasium
    import pettingzoo
    import stable_baselines3
    import torch

    return {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__,
            "pettingzoo": pettingzoo.__version__}


def _algo_kwargs(spec: RunSpec, venv) -> dict:
    """SB3 constructor arguments from the config: activation names resolved, ``action_noise:
    {sigma}`` (TD3/SAC) turned into independent Gaussian noise per slot."""
    kw = dict(spec.config.algo_kwargs)
    kw["policy_kwargs"] = policy_kwargs_from_spec(kw.get("policy_kwargs"))
    noise = kw.pop("action_noise", None)
    if noise and spec.algo in ("td3", "sac"):
        from stable_baselines3.common.noise import NormalActionNoise, VectorizedActionNoise

        dim = venv.action_space.shape[0]
        base = NormalActionNoise(np.zeros(dim), float(noise.get("sigma", 0.1)) * np.ones(dim))
        kw["action_noise"] = VectorizedActionNoise(base, venv.num_envs)
    return kw


def zero_action_mean(model) -> None:
    """Zero the weights and bias of the layer that outputs ``model``'s mean action (PPO:
    ``policy.action_net``; SAC: ``actor.mu``; TD3: the last linear layer of ``actor.mu``, and its target
    network): the deterministic action is then exactly 0 for every input, so a residual policy starts at
    the controller. The gradient still reaches that layer (it is the features times the advantage's
    gradient), so it learns from the first update; the hidden layers follow once it is nonzero."""
    pol = model.policy
    if hasattr(pol, "action_net"):
        layer = pol.action_net
    else:
        layer = [m for m in pol.actor.mu.modules() if isinstance(m, th.nn.Linear)][-1]
    with th.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()
    if getattr(pol, "actor_target", None) is not None:
        pol.actor_target.load_state_dict(pol.actor.state_dict())


def _normalized(venv, spec: RunSpec):
    norm = spec.config.normalize
    return VecNormalize(venv, norm_obs=norm.obs, norm_reward=norm.reward, clip_obs=norm.clip_obs,
                        clip_reward=norm.clip_reward, gamma=spec.config.algo_kwargs.get("gamma", 0.99))


class _StageEnvs:
    """Builds the monitored vector env of a curriculum stage; remembers the current one (its core
    env, env arguments and stage number). One set of timers over all stages.

    With ``frame_stack`` > 1 the monitored env is wrapped in SB3's ``VecFrameStack`` here, below the
    ``VecNormalize`` every caller adds, so every stage, a resume and a warm start get it and the
    statistics are per stacked feature. It rewrites each ``terminal_observation`` into the stack
    that ends the episode, which the time-limit bootstrap then evaluates."""

    def __init__(self, spec: RunSpec, timers):
        self.spec, self.timers = spec, timers
        self.core = self.kwargs = self.stage = None

    def __call__(self, stage_kwargs: dict, stage_no: int, seed_offset: int):
        s, c = self.spec, self.spec.config
        common = dict(features=c.features, residual=c.residual, residual_scale=c.residual_scale,
                      controller_kwargs=c.controller_kwargs, desync=c.desync)
        core = make_vec_env(s.mode, scenario=s.scenario, n_formations=c.n_formations, env_kwargs=stage_kwargs,
                            seed=s.seed + seed_offset, **common)
        if c.mixture:
            if s.mode != "shared":
                raise ValueError("mixture: needs mode 'shared' (a central policy's input depends on the team size)")
            parts = [core]
            for m in c.mixture:  # each part's stream starts at its first slot, as MixtureVecEnv.seed() sets it
                parts.append(make_vec_env("shared", scenario=m.scenario, n_formations=m.n_formations,
                                          env_kwargs={**stage_kwargs, **m.env_kwargs},
                                          seed=s.seed + seed_offset + sum(p.num_envs for p in parts), **common))
            core = MixtureVecEnv(parts, reward_scales=[1.0] + [m.reward_scale for m in c.mixture])
        core.timers = self.timers
        self.core, self.kwargs, self.stage = core, stage_kwargs, stage_no
        venv = VecMonitor(core)
        return VecFrameStack(venv, n_stack=c.frame_stack) if c.frame_stack > 1 else venv


def _resumed_model(Algo, venv, latest: dict, tb_dir: str):
    """The checkpoint's normalization and model (and replay buffer) on ``venv``."""
    try:
        if "vecnormalize_json" in latest["paths"]:
            stats = load_norm_stats(latest["paths"]["vecnormalize_json"], venv.observation_space.shape[0])
            venv = VecNormalize(venv, norm_obs=stats.norm_obs, norm_reward=stats.norm_reward, clip_obs=stats.clip_obs,
                                clip_reward=stats.clip_reward, gamma=stats.gamma, epsilon=stats.epsilon)
            stats.apply_to(venv)
        else:  # a checkpoint written before the JSON statistics: SB3's pickle of the run's own folder
            venv = VecNormalize.load(latest["paths"]["vecnormalize"], venv)
    except Exception as exc:  # noqa: BLE001
        bad = latest["paths"].get("vecnormalize_json", latest["paths"]["vecnormalize"])
        raise CheckpointError(f"cannot resume: {bad} is corrupt ({exc})") from exc
    venv.training = True
    try:
        model = Algo.load(latest["paths"]["model"], env=venv, device="cpu", tensorboard_log=tb_dir)
    except Exception as exc:  # noqa: BLE001
        raise CheckpointError(f"cannot resume: {latest['paths']['model']} is corrupt ({exc})") from exc
    if "replay_buffer" in latest["paths"]:
        try:
            model.load_replay_buffer(latest["paths"]["replay_buffer"])
        except Exception as exc:  # noqa: BLE001
            raise CheckpointError(f"cannot resume: {latest['paths']['replay_buffer']} is corrupt ({exc})") from exc
    if model.num_timesteps != latest["timesteps"]:
        model.num_timesteps = int(latest["timesteps"])
    return model


#: what a warm start's folder must share with the run it starts: the policy's inputs, outputs and shape
#: (``frame_stack`` may grow: the folder's frames are the newest of this run's)
WARM_START_KEYS = ("algo", "mode", "features", "residual", "residual_scale", "controller_kwargs")


def _warm_start(model, venv, spec: RunSpec) -> dict:
    """Start ``model`` from ``spec.config.init_from``'s policy weights (tensors only) and observation
    statistics (numbers only; the return statistics start afresh, the task's reward scale may differ).
    The folder must have been trained with the same :data:`WARM_START_KEYS` and network: a
    ``ValueError`` names ``init_from`` and the difference. A folder shipped without its critic
    (``tools/ship_model.py --actor-only``) starts the critic afresh. Returns ``warm_start.json``: the folder and
    its whole budget (its own timesteps and wall time plus those of its own warm start, if any)."""
    src = spec.config.init_from
    try:
        theirs = RunSpec.from_meta(read_run_config(src)).to_meta()
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"init_from {src!r}: not a training folder with a readable config.json ({exc})") from exc
    ours = spec.to_meta()
    k_old, k_new = _frames(theirs), _frames(ours)
    if k_new < k_old:
        raise ValueError(f"init_from {src!r}: its frame_stack is {k_old}, this run's {k_new} (a warm start may "
                         "only add older frames)")
    for key in WARM_START_KEYS:
        if theirs.get(key) != ours.get(key):
            raise ValueError(f"init_from {src!r}: its {key} is {theirs.get(key)!r}, this run's {ours.get(key)!r} "
                             "(a warm start needs the same policy inputs and outputs)")
    net = ("policy_kwargs",)
    if {k: theirs["algo_kwargs"].get(k) for k in net} != {k: ours["algo_kwargs"].get(k) for k in net}:
        raise ValueError(f"init_from {src!r}: its algo_kwargs.policy_kwargs differ from this run's")
    fresh = model.policy.state_dict()
    state = _extended_inputs(fill_critic(read_policy_state(os.path.join(src, "model.zip")), fresh), fresh, theirs,
                             ours, src)
    try:
        model.policy.load_state_dict(state, strict=True)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"init_from {src!r}: its weights do not fit this run's policy "
                         f"({' '.join(str(exc).split())[:300]})") from exc
    stats = load_norm_stats(os.path.join(src, "vecnormalize.json"))
    if k_new > k_old:  # the added older frames are the same features: their statistics are the oldest frame's
        d = stats.mean.shape[0] // k_old
        stats.mean = np.concatenate([stats.mean[:d]] * (k_new - k_old) + [stats.mean])
        stats.var = np.concatenate([stats.var[:d]] * (k_new - k_old) + [stats.var])
    n_new = venv.observation_space.shape[0] - stats.mean.shape[0]
    if n_new:  # the new inputs start at SB3's initial statistics (mean 0, variance 1)
        stats.mean = np.concatenate((stats.mean, np.zeros(n_new)))
        stats.var = np.concatenate((stats.var, np.ones(n_new)))
    stats.ret = None
    stats.apply_to(venv)
    folder = RunFolder(src)
    wall = (folder.read_timing() or {}).get("wall_total_s")
    record = {"from": src, "timesteps": int(theirs["timesteps"]), "wall_s": wall}
    if os.path.exists(folder.warm_start_path):
        prior = read_json(folder.warm_start_path, "warm start")
        record["timesteps"] += int(prior.get("timesteps") or 0)
        record["wall_s"] = None if wall is None or prior.get("wall_s") is None else wall + float(prior["wall_s"])
        record["via"] = prior.get("from")
    return record


def _frames(meta: dict) -> int:
    """The ``frame_stack`` of a run's ``config.json`` (1 where it predates the key)."""
    return int(meta.get("frame_stack", 1))


def _feature_layout(meta: dict) -> list[tuple]:
    """``[(name, start, stop)]`` of the policy features of a run's ``config.json``."""
    fb = FeatureBuilder(make_config(meta["scenario"], **meta["env_kwargs"]), 1, meta["features"])
    return [(n, sl.start, sl.stop) for n, sl in fb.layout.items()]


def _extended_inputs(theirs: dict, ours: dict, their_meta: dict, our_meta: dict, src: str) -> dict:
    """``theirs`` (a state dict) fitted to ``ours``: when this run's features extend the folder's at
    the end (object slots), or this run stacks more frames (SB3 puts the newest last), the first
    layers' new input columns are zeros, so that the run starts as the folder's policy, which did
    not see those inputs. Other shapes are left to ``load_state_dict`` to refuse."""
    shapes = {k: tuple(v.shape) for k, v in theirs.items() if k in ours and tuple(v.shape) != tuple(ours[k].shape)}
    if not shapes:
        return theirs
    k_old, k_new = _frames(their_meta), _frames(our_meta)
    if k_new != k_old:
        if _feature_layout(their_meta) != _feature_layout(our_meta):
            raise ValueError(f"init_from {src!r}: a warm start may add frames or object slots, not both")
        out = dict(theirs)
        for k in shapes:
            t, o = theirs[k], ours[k]
            if t.dim() == 2 and t.shape[0] == o.shape[0] and o.shape[1] * k_old == t.shape[1] * k_new:
                w = th.zeros_like(o)
                w[:, o.shape[1] - t.shape[1]:] = t
                out[k] = w
        return out
    old, new = _feature_layout(their_meta), _feature_layout(our_meta)
    if new[:len(old)] != old:
        raise ValueError(f"init_from {src!r}: its features are not the first of this run's (a warm start may only "
                         "add inputs at the end: object slots)")
    f_old, f_new = old[-1][2], new[-1][2]
    out = dict(theirs)
    for k in shapes:
        t, o = theirs[k], ours[k]
        if t.dim() == 2 and t.shape[0] == o.shape[0] and t.shape[1] == f_old and o.shape[1] == f_new:
            w = th.zeros_like(o)
            w[:, :f_old] = t
            out[k] = w
    return out


def _rounded_total(algo: str, model, stages, *, num_envs: int, start: int) -> tuple[int, int]:
    """The timesteps SB3 will actually reach (it trains whole rollouts / whole env steps) and
    the granularity: PPO ``n_steps * num_envs``, SAC/TD3 ``train_freq * num_envs``."""
    if algo == "ppo":
        chunk = int(model.n_steps) * num_envs
    else:
        tf = getattr(model, "train_freq", None)
        freq = getattr(tf, "frequency", 1) if getattr(getattr(tf, "unit", None), "value", "step") == "step" else 1
        chunk = int(freq) * num_envs
    t = start
    for until, _ in stages:
        if t < until:
            t += -(-(until - t) // chunk) * chunk
    return t, chunk


def timing_report(model, timers, *, start: int, learn_s: float, wall_total: float, env_s: float, threads: int,
                  ckpt_in_learn_s: float | None = None) -> dict:
    """``timing.json``. ``ckpt_in_learn_s``: the checkpoint time inside the learn window (the
    final checkpoint is written after it, so the timers' total overcounts); the training time is
    the learn window less its evaluations and checkpoints, and the shares and rates are ``None``
    when nothing of it is left to measure."""
    eval_s = timers.total.get("evaluation", 0.0)
    ckpt_s = timers.total.get("checkpoint", 0.0)
    ckpt_learn = ckpt_s if ckpt_in_learn_s is None else ckpt_in_learn_s
    train_s = learn_s - eval_s - ckpt_learn
    measurable = train_s > 1e-3 and train_s > 1e-3 * learn_s
    return {
        "timesteps": int(model.num_timesteps), "timesteps_this_run": int(model.num_timesteps - start),
        "wall_total_s": wall_total, "wall_learn_s": learn_s, "env_s": env_s,
        "evaluation_s": eval_s, "checkpoint_s": ckpt_s, "training_s": max(train_s, 0.0),
        "env_share": env_s / learn_s if learn_s > 0 else None,
        "env_share_excluding_eval": min(1.0, env_s / train_s) if measurable else None,
        "timesteps_per_s": (model.num_timesteps - start) / train_s if measurable else None,
        "torch_threads": threads, "cpu_count": os.cpu_count(), "timers": timers.as_dict(),
    }


def timing_text(timing: dict) -> str:
    share, rate = timing["env_share_excluding_eval"], timing["timesteps_per_s"]
    if share is None or rate is None:
        return (f"training itself too short to time ({timing['training_s']:.2f} s besides evaluations and "
                f"checkpoints)")
    return (f"time inside the env: {timing['env_s']:.1f} s = {100 * share:.1f} % of training (excluding "
            f"evaluation), {rate:.0f} timesteps/s")


class Trainer:
    """One training process of the run ``spec`` in ``folder``: new (``latest`` None) or resumed
    from the checkpoint ``latest`` (:meth:`~baselines.rl.run_folder.RunFolder.latest`) with the
    wall time ``prior_wall`` of the earlier processes. Call :meth:`run`, or its steps in order."""

    def __init__(self, spec: RunSpec, folder: RunFolder, *, latest: dict | None = None, prior_wall: float = 0.0,
                 progress: bool = True, verbose: int = 1):
        self.spec, self.folder, self.latest = spec, folder, latest
        self.progress, self.verbose = progress, verbose
        self.clock = RunClock(prior_wall)
        self.timers = Timers()
        self.envs = _StageEnvs(spec, self.timers)
        self.model = self.state = None
        self.warm_start = None  # warm_start.json of a run started from another's weights
        self.callbacks = []
        self._ck = self._eval = None

    @property
    def resume(self) -> bool:
        return self.latest is not None

    # ------------------------------------------------------------ lifecycle
    def setup(self) -> None:
        """The env of the current stage, the model (new, or the checkpoint's), ``config.json`` (a new
        run: written once env and model are built, so a bad setting leaves no half-made run) and the
        callbacks."""
        spec, cfg = self.spec, self.spec.config
        th.set_num_threads(max(1, cfg.torch_threads))
        stages = curriculum_stages(cfg)
        self.state = RunState(stages=stages, stage_lr=stage_learning_rates(cfg, stages))
        if self.verbose and cfg.curriculum and cfg.curriculum[-1].until >= cfg.timesteps:
            print(f"[train] note: {cfg.timesteps} timesteps end inside the curriculum (last stage until "
                  f"{cfg.curriculum[-1].until}): the run's own env is never trained on", flush=True)
        steps0 = int(self.latest["timesteps"]) if self.resume else 0
        k0 = next((k for k, (until, _) in enumerate(stages) if until > steps0), len(stages) - 1)
        venv = self.envs(stages[k0][1], k0, RESUME_SEED_STRIDE * (steps0 + 1) if self.resume else 0)
        Algo = ALGOS[spec.algo]
        if self.resume:
            self.model = _resumed_model(Algo, venv, self.latest, self.folder.tb)
        else:
            self.model = self._new_model(Algo, venv)
            atomic_write_json(self.folder.config_path, spec.to_meta())
            if self.warm_start is not None:
                atomic_write_json(self.folder.warm_start_path, self.warm_start)
        self.state.start = int(self.model.num_timesteps)
        self.state.stage = k0
        self._make_callbacks()
        if self.verbose:
            self._print_start()

    def learn(self) -> None:
        """Train through the curriculum stages not yet done; a new stage gets a new env with the
        normalization statistics carried over."""
        model, st, n = self.model, self.state, len(self.state.stages)
        cb_list = CallbackList(self.callbacks)
        t0 = time.perf_counter()
        for k, (until, stage_kwargs) in enumerate(st.stages):
            if model.num_timesteps >= until:
                continue
            if stage_kwargs != self.envs.kwargs:  # next curriculum stage: new env, same normalization statistics
                self._switch_stage(k, stage_kwargs)
            st.stage = k
            if st.stage_lr[k] is not None and st.stage_lr[k] != model.learning_rate:
                model.learning_rate = st.stage_lr[k]
                model.lr_schedule = get_schedule_fn(st.stage_lr[k])
            if self.verbose and n > 1:
                say(f"[train] stage {k + 1}/{n} until {until} timesteps: env_kwargs {stage_kwargs}, "
                    f"learning rate {model.learning_rate}")
            model.learn(total_timesteps=until - model.num_timesteps, callback=cb_list, reset_num_timesteps=False,
                        tb_log_name="run", progress_bar=False)
        st.learn_s = time.perf_counter() - t0
        st.ckpt_in_learn_s = self.timers.total.get("checkpoint", 0.0)
        st.done = True

    def save(self) -> dict:
        """The final checkpoint, ``model.zip``, ``vecnormalize.*`` and ``timing.json``; the run's summary."""
        st = self.state
        self._ck.save()
        self.folder.save_final(self.model)
        st.timing = timing_report(self.model, self.timers, start=st.start, learn_s=st.learn_s, wall_total=self.clock(),
                                  env_s=self.envs.core.env_seconds, threads=th.get_num_threads(),
                                  ckpt_in_learn_s=st.ckpt_in_learn_s)
        atomic_write_json(self.folder.timing_path, st.timing)
        if self.verbose:
            print(f"[train] done: {st.timing['timesteps']} timesteps, learn {st.learn_s:.1f} s "
                  f"(eval {st.timing['evaluation_s']:.1f} s); {timing_text(st.timing)}", flush=True)
        final = self._eval.rows[-1] if self._eval.rows else None
        return {"out": self.folder.out, "status": "trained", "timing": st.timing, "final_eval": final,
                "meta": self.spec.to_meta()}

    def close(self) -> None:
        if self.model is not None and self.model.get_env() is not None:
            self.model.get_env().close()

    def interrupted(self) -> None:
        """Ctrl-C during training: the bar ends its line, a checkpoint at the current timestep (so
        ``--resume`` continues from there, not from the last periodic one), and the note the CLI prints."""
        for cb in self.callbacks:
            if isinstance(cb, ProgressBar):
                cb.close()
        if getattr(self._ck, "model", None) is None:  # before the first step: the last checkpoint (if any) stands
            return
        try:  # a second Ctrl-C must not stop the save half-way (the files are written atomically anyway)
            old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        except ValueError:  # not the main thread
            old = None
        try:
            self._ck.save()
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)
        out = self.folder.out
        interrupt_note(f"checkpoint at {self._ck.num_timesteps} timesteps saved in {self.folder.checkpoints}; "
                       f"continue: {command_line('python -m baselines.train', ['--resume', '--out', out])}")

    def run(self) -> dict:
        """:meth:`setup`, :meth:`learn`, :meth:`save`, :meth:`close`; the run's summary."""
        self.setup()
        try:
            self.learn()
        except KeyboardInterrupt:
            self.interrupted()
            raise
        result = self.save()
        self.close()
        if self.verbose:
            print(f"[train] wrote {self.folder.model_path}, vecnormalize.pkl, evaluations.csv/json, timing.json "
                  f"and checkpoints/ in {os.path.abspath(self.folder.out)}", flush=True)
        return result

    # ------------------------------------------------------------ parts
    def _new_model(self, Algo, venv):
        spec = self.spec
        venv = _normalized(venv, spec)
        venv.seed(spec.seed)
        n_steps = int(spec.config.algo_kwargs.get("n_steps", 2048)) if spec.algo == "ppo" else 0
        if n_steps * venv.num_envs > MAX_ROLLOUT_TRANSITIONS:  # PPO allocates its rollout buffer at once
            raise ValueError(f"algo_kwargs.n_steps={n_steps} x {venv.num_envs} slots (n_formations="
                             f"{spec.config.n_formations}) is over {MAX_ROLLOUT_TRANSITIONS} transitions per rollout")
        try:
            model = Algo("MlpPolicy", venv, seed=spec.seed, device="cpu", tensorboard_log=self.folder.tb,
                         verbose=0, **_algo_kwargs(spec, venv))
        except AssertionError as exc:  # SB3 checks some settings with assert: name them in one line
            raise ValueError(f"algo_kwargs {spec.config.algo_kwargs}: rejected by SB3's {Algo.__name__} "
                             f"({' '.join(str(exc).split()) or 'assertion failed'})") from exc
        if spec.config.residual_init == "zero":
            zero_action_mean(model)
        if spec.config.init_from:
            self.warm_start = _warm_start(model, venv, spec)
        return model

    def _switch_stage(self, k: int, stage_kwargs: dict) -> None:
        old = self.model.get_vec_normalize_env()
        venv = _normalized(self.envs(stage_kwargs, k, STAGE_SEED_STRIDE * (k + 1)), self.spec)
        venv.obs_rms, venv.ret_rms = copy.deepcopy(old.obs_rms), copy.deepcopy(old.ret_rms)
        cap = self.spec.config.normalize.stage_count
        if cap:  # let the statistics follow the new stage's distribution within a few rollouts
            venv.obs_rms.count = min(venv.obs_rms.count, float(cap))
            venv.ret_rms.count = min(venv.ret_rms.count, float(cap))
        self.model.set_env(venv)

    def _make_callbacks(self) -> None:
        spec, cfg = self.spec, self.spec.config
        ev, ck = cfg.eval, cfg.checkpoint
        seeds = [ev.seed0 + k for k in range(ev.episodes)]
        self._eval = Evaluate(self.folder.out, ev.freq, seeds, {"scenario": spec.scenario, **cfg.eval_env_kwargs},
                              wall=self.clock, timers=self.timers)
        self._eval.verbose = self.verbose
        self._ck = Checkpoint(self.folder.checkpoints, ck.freq, keep=ck.keep, replay_buffer=bool(ck.replay_buffer),
                              timers=self.timers, wall=self.clock)
        self.callbacks = [self._eval, self._ck, EnvStats(lambda: self.envs.core)]
        if self.progress:
            self.callbacks.insert(0, ProgressBar(cfg.timesteps, self.state.start))

    def _print_start(self) -> None:
        spec, cfg, core, model, start = self.spec, self.spec.config, self.envs.core, self.model, self.state.start
        algo = spec.algo
        # shared: one slot per robot; central: one per formation (its policy acts for all its robots)
        if isinstance(core, MixtureVecEnv):
            team = " + ".join(f"{p.B} x {p.N} robots ({p.scenario})" for p in core.parts) + f" = {core.num_envs} slots"
        elif core.num_envs == core.B * core.N:
            team = f"{core.B} formations x {core.N} robots = {core.num_envs} slots"
        else:
            team = f"{core.B} formations of {core.N} robots, one centralized policy each = {core.num_envs} slots"
        stack = f" x {cfg.frame_stack} frames" if cfg.frame_stack > 1 else ""
        print(f"[train] {algo} {spec.mode}{' residual' if cfg.residual else ''}: {team}, obs "
              f"{core.observation_space.shape}{stack}, {max(0, cfg.timesteps - start)} timesteps from {start} -> "
              f"{self.folder.out}", flush=True)
        reach, chunk = _rounded_total(algo, model, self.state.stages, num_envs=core.num_envs, start=start)
        if reach != cfg.timesteps:
            unit = "rollouts" if algo == "ppo" else "env steps"
            per = f" x n_steps {model.n_steps}" if algo == "ppo" else ""
            print(f"[train] note: --timesteps {cfg.timesteps} rounds up to {reach}: SB3 trains whole {unit} "
                  f"of {chunk} timesteps ({core.num_envs} slots{per})", flush=True)
        eta = max(0, reach - start) / PPO_TIMESTEPS_PER_S
        slower = "" if algo == "ppo" else " (SAC/TD3 take several times longer)"
        print(f"[train] expected duration: about {duration_text(eta)} at PPO's ~{PPO_TIMESTEPS_PER_S:.0f} "
              f"timesteps/s measured on 2 cores{slower}, plus evaluations", flush=True)
