"""The classical controller of Fan et al. 2022: :class:`~baselines.control.controller.PaperController`
(the distributed formation law), its observers (FFTESO, FTESO, LESO), the tracking
differentiator, the control laws, the continuous-time closed loop, and their numba kernels.

Imports only fftenv and NumPy (numba optional): no evaluation, no learning library.
"""
