"""The MPC's prediction models: the host's lag model condensed over the horizon, and the
surrounding vehicles at constant acceleration.

Host model (eq. 3-5): x = [s, v, a], a lags a_x_des through K_g / (T_g s + 1); zero-order
hold per step. Prediction over P steps is condensed once: s = Phi_s x0 + G_s U, v = Phi_v x0 +
G_v U, a = Phi_a x0 + G_a U (:class:`Horizon`). The steps are the control period T (the paper's
P = 10 of 50 ms) optionally followed by a coarser tail (``timing.tail_steps`` of
``timing.tail_dt_s``, the product profile): one input per tail step (move blocking), so a
horizon of several seconds costs a few more decision variables, not 20 per second.
Surrounding vehicles move with constant acceleration (eq. 7) or, in the product profile, one
that decays (``timing.accel_tau_s``), a braking one stopping at v = 0
(:func:`predict_vehicles`). Positions are gap-based, the host at s = 0 now: a leader at +gap,
a rear vehicle at -gap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SERIES_BELOW = 1.0  # T / T_g under which the lag's integrals are summed as series


def _lag_integrals(x: float) -> tuple[float, float]:
    """phi2 = x - 1 + e^-x and phi3 = x^2/2 - x + 1 - e^-x: the first-order lag's response
    integrated once and twice over a step of x time constants. Below :data:`SERIES_BELOW`
    as their Taylor series (the closed forms lose digits to cancellation at 50 ms steps),
    above it closed (the terms no longer nearly cancel)."""
    if x >= SERIES_BELOW:
        e = math.exp(-x)
        return x - 1.0 + e, 0.5 * x * x - x + 1.0 - e
    phi2 = phi3 = 0.0
    term = x * x / 2.0  # (-1)^n x^n / n! from n = 2 on, alternating
    for n in range(3, 40):
        phi2 += term
        term *= -x / n
        phi3 -= term
        if abs(term) < 1e-18 * phi3:
            break
    return phi2, phi3


def discretise(K_g: float, T_g: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold (Ad, Bd) of the host model of eq. 4-5, x = [s, v, a], in closed form
    (the augmented matrix exponential worked out: no scipy.linalg, ~0.2 s of every ECU
    start-up). With x = T / T_g and r = e^-x: a' = r a + K_g (1 - r) u,
    v' = v + T_g (1 - r) a + K_g T_g phi2 u, s' = s + T v + T_g^2 phi2 a + K_g T_g^2 phi3 u."""
    x = T / T_g
    r, one_minus_r = math.exp(-x), -math.expm1(-x)
    phi2, phi3 = _lag_integrals(x)
    Ad = np.array([[1.0, T, T_g * T_g * phi2], [0.0, 1.0, T_g * one_minus_r], [0.0, 0.0, r]])
    Bd = np.array([K_g * T_g * T_g * phi3, K_g * T_g * phi2, K_g * one_minus_r])
    return Ad, Bd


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


def condense_steps(K_g: float, T_g: float, dts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`condense` over steps of different lengths ``dts`` (u_k held for dts[k])."""
    P = len(dts)
    Phi = np.zeros((3 * P, 3))
    Gamma = np.zeros((3 * P, P))
    x_phi, x_gam = np.eye(3), np.zeros((3, P))
    models: dict[float, tuple[np.ndarray, np.ndarray]] = {}  # one expm per distinct length
    for i, dt in enumerate(dts.tolist()):  # x_{i+1} = Ad_i x_i + Bd_i u_i
        if dt not in models:
            models[dt] = discretise(K_g, T_g, dt)
        Ad, Bd = models[dt]
        x_phi, x_gam = Ad @ x_phi, Ad @ x_gam
        x_gam[:, i] += Bd
        Phi[3 * i:3 * (i + 1)], Gamma[3 * i:3 * (i + 1)] = x_phi, x_gam
    return Phi, Gamma


@dataclass(frozen=True, eq=False)
class Horizon:
    """The host model condensed over P steps: per predicted step i = 1..P (rows) the maps of
    x0 = [s, v, a] (``Phi_*``, P x 3) and of U (``G_*``, P x P), the step times and lengths.

    Built by :func:`horizon`; the arrays are shared, never written after construction."""

    T: float  # the control period: the first step (and every step without a tail)
    T_g: float  # lag time constant: a released input lets v settle at v + T_g a
    Ad: np.ndarray  # the one-period model (first step)
    Bd: np.ndarray
    t: np.ndarray  # (P,) times of the predicted steps, T .. t_P
    dt: np.ndarray  # (P,) each step's length (input u_k held over dt[k])
    Phi_s: np.ndarray
    Phi_v: np.ndarray
    Phi_a: np.ndarray
    G_s: np.ndarray
    G_v: np.ndarray
    G_a: np.ndarray

    @property
    def P(self) -> int:
        return len(self.t)

    @property
    def jerk_steps(self) -> np.ndarray:
        """Periods between u_{k-1} and u_k (u_{-1} the input applied now): the jerk limit of
        input k is j T x this (1 on a uniform grid)."""
        return np.concatenate(([1.0], self.dt[:-1] / self.T))


def horizon(K_g: float, T_g: float, T: float, P: int, tail_steps: int = 0,
            tail_dt: float = 0.0) -> Horizon:
    """The condensed host model of eq. 3-5 over P steps of T, then ``tail_steps`` of
    ``tail_dt``."""
    Ad, Bd = discretise(K_g, T_g, T)
    if tail_steps:
        dt = np.concatenate((np.full(P, T), np.full(tail_steps, tail_dt)))
        Phi, Gamma = condense_steps(K_g, T_g, dt)
        tail = T * P + tail_dt * np.arange(1, tail_steps + 1)
        t = np.concatenate((T * np.arange(1, P + 1), tail))
    else:  # the paper's uniform grid, computed as it always was
        dt = np.full(P, T)
        Phi, Gamma = condense(Ad, Bd, P)
        t = T * np.arange(1, P + 1)
    return Horizon(T=T, T_g=T_g, Ad=Ad, Bd=Bd, t=t, dt=dt,
                   Phi_s=Phi[0::3], Phi_v=Phi[1::3], Phi_a=Phi[2::3],
                   G_s=Gamma[0::3], G_v=Gamma[1::3], G_a=Gamma[2::3])


def accel_response(t: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """What an initial acceleration a0 adds by the times ``t``: a0 g(t) to the position, a0 h(t)
    to the speed. tau = 0: constant acceleration (eq. 7), g = t^2/2, h = t; tau > 0: the
    acceleration decays as exp(-t/tau), h = tau (1 - e^(-t/tau)), g = tau (t - h)."""
    if tau <= 0.0:
        return 0.5 * t * t, t
    h = tau * -np.expm1(-t / tau)
    return tau * (t - h), h


def stop_time(v0: float, a0: float, tau: float) -> float:
    """When a vehicle at v0 >= 0 braking at a0 (decaying with tau, 0: constant) stops."""
    if a0 >= 0.0:
        return math.inf
    if tau <= 0.0:
        return v0 / -a0
    reach = v0 / -a0  # the speed it sheds is -a0 h(t), h < tau
    return -tau * math.log1p(-reach / tau) if reach < tau else math.inf


def predict_vehicles(
    s0: np.ndarray, v0: np.ndarray, a0: np.ndarray, t: np.ndarray, tau: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and speeds (rows: vehicles, columns: times ``t``) under the initial
    acceleration, constant (``tau`` = 0, eq. 7) or decaying (:func:`accel_response`).

    A vehicle braking to a stop stays stopped (no reversing): its time is frozen at the stop.
    """
    t_stop = np.array([stop_time(v, a, tau) for v, a in zip(v0.tolist(), a0.tolist(),
                                                            strict=True)])
    te = np.minimum(t[None, :], t_stop[:, None])
    if tau <= 0.0:  # eq. 7, computed as it always was
        s = s0[:, None] + te * (v0[:, None] + 0.5 * a0[:, None] * te)
        v = v0[:, None] + a0[:, None] * te
        return s, v
    g, h = accel_response(te, tau)
    return s0[:, None] + te * v0[:, None] + a0[:, None] * g, v0[:, None] + a0[:, None] * h
