"""The MPC's prediction models: the host's lag model condensed over the horizon, and the
surrounding vehicles at constant acceleration.

Host model (eq. 3-5): x = [s, v, a], a lags a_x_des through K_g / (T_g s + 1); zero-order
hold at T. Prediction over P steps is condensed once: s = Phi_s x0 + G_s U, v = Phi_v x0 + G_v U,
a = Phi_a x0 + G_a U (:class:`Horizon`). Surrounding vehicles move with constant acceleration
(eq. 7), a braking one stopping at v = 0 (:func:`predict_vehicles`). Positions are gap-based,
the host at s = 0 now: a leader at +gap, a rear vehicle at -gap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm


def discretise(K_g: float, T_g: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold (Ad, Bd) of the host model of eq. 4-5, via the augmented expm."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0 / T_g]])
    B = np.array([0.0, 0.0, K_g / T_g])
    M = np.zeros((4, 4))
    M[:3, :3] = A
    M[:3, 3] = B
    E = expm(M * T)
    return E[:3, :3].copy(), E[:3, 3].copy()


def condense(Ad: np.ndarray, Bd: np.ndarray, P: int) -> tuple[np.ndarray, np.ndarray]:
    """X = Phi x0 + Gamma U with X = [x_1; ...; x_P] (3P rows) and U = [u_0 .. u_{P-1}]."""
    n = Ad.shape[0]
    Phi = np.zeros((n * P, n))
    Gamma = np.zeros((n * P, P))
    powers = [np.eye(n)]
    for _ in range(P):
        powers.append(powers[-1] @ Ad)
    for i in range(P):  # x_{i+1} = Ad^{i+1} x0 + sum_j Ad^{i-j} Bd u_j
        Phi[n * i:n * (i + 1)] = powers[i + 1]
        for j in range(i + 1):
            Gamma[n * i:n * (i + 1), j] = powers[i - j] @ Bd
    return Phi, Gamma


@dataclass(frozen=True, eq=False)
class Horizon:
    """The host model condensed over P steps of T: per predicted step i = 1..P (rows) the
    maps of x0 = [s, v, a] (``Phi_*``, P x 3) and of U (``G_*``, P x P), and the step times.

    Built by :func:`horizon`; the arrays are shared, never written after construction."""

    T: float  # step
    T_g: float  # lag time constant: a released input lets v settle at v + T_g a
    Ad: np.ndarray
    Bd: np.ndarray
    t: np.ndarray  # (P,) times of the predicted steps, T .. P T
    Phi_s: np.ndarray
    Phi_v: np.ndarray
    Phi_a: np.ndarray
    G_s: np.ndarray
    G_v: np.ndarray
    G_a: np.ndarray

    @property
    def P(self) -> int:
        return len(self.t)


def horizon(K_g: float, T_g: float, T: float, P: int) -> Horizon:
    """The condensed host model of eq. 3-5 over P steps of T."""
    Ad, Bd = discretise(K_g, T_g, T)
    Phi, Gamma = condense(Ad, Bd, P)
    return Horizon(T=T, T_g=T_g, Ad=Ad, Bd=Bd, t=T * np.arange(1, P + 1),
                   Phi_s=Phi[0::3], Phi_v=Phi[1::3], Phi_a=Phi[2::3],
                   G_s=Gamma[0::3], G_v=Gamma[1::3], G_a=Gamma[2::3])


def predict_vehicles(
    s0: np.ndarray, v0: np.ndarray, a0: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Constant-acceleration positions and speeds (rows: vehicles, columns: times ``t``).

    A vehicle braking to a stop stays stopped (no reversing): its time is frozen at the stop.
    """
    t_stop = np.array([v / -a if a < 0.0 else math.inf for v, a in zip(v0.tolist(), a0.tolist(),
                                                                      strict=True)])
    te = np.minimum(t[None, :], t_stop[:, None])
    s = s0[:, None] + te * (v0[:, None] + 0.5 * a0[:, None] * te)
    v = v0[:, None] + a0[:, None] * te
    return s, v
