"""The paper's controller as the base of a residual policy (pure NumPy: no SB3, no torch).

:class:`BatchedResidualController` runs :class:`~baselines.control.controller.PaperController` over
B formations for the residual mode of the vector envs (:mod:`baselines.rl.vec_env`) and of
:class:`~baselines.rl.policies.SB3Policy`: ``act(raw_obs (B, N, D)) -> (B, N, 2)`` normalized
torques, and :meth:`BatchedResidualController.applied` tells its observers the torque actually
applied (controller + correction), so the ESOs do not mistake the correction for a disturbance.
"""

from __future__ import annotations

import numpy as np

from baselines.control.controller import PaperController

__all__ = ["BatchedResidualController", "RESIDUAL_SCALE"]

#: the residual policy's share of the torque range: ``a = clip(a_ctrl + RESIDUAL_SCALE * a_policy, -1, 1)``
#: (normalized torques), so a correction can move the controller's action by at most half the range
RESIDUAL_SCALE = 0.5


class BatchedResidualController:
    """:class:`baselines.control.controller.PaperController` over B formations (its ``act_batch``).

    Parameters
    ----------
    cfg : EnvConfig
        The env's configuration (graph, layout, ``control_dt``, ``tau_max``).
    batch_size : int
        Number of formations.
    observer : str
        ``"fftESO"`` (default), ``"ftESO"`` or ``"lESO"``.
    gains : str, dict or None
        Controller gains; None: ``"auto"``, which :class:`~baselines.control.controller.PaperController`
        resolves from ``cfg`` (``"paper"`` at the paper's 1 ms without limits, ``"tuned_20ms"`` at the RL
        rate; docs/paper-notes.md B23).
    inform : bool
        After each step, correct the observers' velocity estimates for the difference between the
        applied torque and the controller's own (the ESO's input is the applied torque).
    mailbox : callable, optional
        The controller's message routing (``mailbox(adjacency)``; default ideal links), e.g. a
        :class:`fftenv.messages.LinkMailbox` over the simulator so that its messages share the env's links.
    """

    def __init__(self, cfg, batch_size: int, observer: str = "fftESO", gains=None, inform: bool = True,
                 mailbox=None):
        self.cfg = cfg
        self.B = int(batch_size)
        self.gains = "auto" if gains is None else gains
        self.ctrl = PaperController(observer, gains=self.gains, config=cfg, mailbox=mailbox)
        self.inform = bool(inform)
        self.tau_max = None if cfg.tau_max is None else np.asarray(cfg.tau_max, dtype=float)
        self._own = None

    def reset(self, mask=None) -> None:
        """Re-initialize formations ``mask`` (all when None) from their next observation."""
        if mask is None or np.all(mask):
            self.ctrl.reset()
        else:
            self.ctrl.reset(index=np.asarray(mask, dtype=bool))

    def act(self, raw_obs: np.ndarray) -> np.ndarray:
        """The controller's actions ``(B, N, 2)`` (normalized if the env has torque limits)."""
        self._own = np.asarray(self.ctrl.act_batch(raw_obs), dtype=float)
        return self._own

    def applied(self, actions: np.ndarray) -> None:
        """Tell the observers that ``actions (B, N, 2)`` (env units) were applied instead of the
        controller's own; their one-step velocity prediction is corrected by ``dt a (tau - tau_own)``."""
        if not self.inform or self._own is None:
            return
        eso = getattr(self.ctrl, "eso", None)
        if eso is None or not eso.initialized:
            return
        d = np.asarray(actions, dtype=float) - self._own
        if self.tau_max is not None:
            d = d * self.tau_max
        dt = self.ctrl.dt
        eso.correct(v_hat=dt * self.ctrl.a1 * d[..., 0],  # (15): v-hat' has + a1 tau_v
                    omega_hat=dt * self.ctrl.a2 * d[..., 1])  # (7): omega-hat' has + a2 tau_omega
