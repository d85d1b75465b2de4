"""The product's tracking weights for its long horizon, fitted to the first-input gains of the
10-step MPC it replaced.

A longer horizon with the same weights is a stiffer controller: the distance and speed errors
can be corrected within it, so the optimum's first input grows (w_dd = 6, w_dv = 4 over 3.5 s:
2.3 m/s^2 per m instead of 0.2). This finds (w_dd, w_dv) at w_a = 1 whose unconstrained first
input answers a distance error and a speed error as the paper-length horizon did with 6 and 4
(0.205 m/s^2 per m, 0.83 m/s^2 per m/s at 25 m/s, tau 1.5 s), and prints both calibrations'
gains. Run it again after changing the horizon (timing.tail_steps, tail_dt_s):

    .venv/bin/python tools/fit_horizon_gains.py
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.optimize import least_squares

from lcacc_ecu.core.mpc import Mpc, first_input_gains
from lcacc_ecu.core.params import Params


def gains(params: Params) -> tuple[float, float]:
    """The unconstrained first input's m/s^2 per m of distance error and per m/s of speed
    error of this calibration's tracking term (``mpc.first_input_gains``)."""
    return first_input_gains(Mpc(params))


def with_tracking(params: Params, **values: float) -> Params:
    return params.replace(tracking=dataclasses.replace(params.tracking, **values))


def main() -> None:
    product = Params()
    short = product.replace(timing=dataclasses.replace(product.timing, tail_steps=0))
    short = with_tracking(short, w_dd=6.0, w_dv=4.0, w_a=1.0)
    target = gains(short)

    def residual(x: np.ndarray) -> list[float]:
        g = gains(with_tracking(product, w_dd=math.exp(x[0]), w_dv=math.exp(x[1]),
                                            w_a=1.0))
        return [g[0] - target[0], g[1] - target[1]]

    fit = least_squares(residual, np.log([0.5, 1.5]))
    w_dd, w_dv = (float(v) for v in np.exp(fit.x))
    now = gains(product)
    tm = product.timing
    print(f"horizon: {tm.P} x {tm.T} s + {tm.tail_steps} x {tm.tail_dt_s} s")
    print(f"10-step MPC, w_dd 6, w_dv 4:         {target[0]:.3f} m/s^2 per m, "
          f"{target[1]:.3f} per m/s")
    print(f"product now, w_dd {product.tracking.w_dd:g}, w_dv {product.tracking.w_dv:g}: "
          f"{now[0]:.3f} m/s^2 per m, {now[1]:.3f} per m/s")
    print(f"fitted (w_a = 1): w_dd = {w_dd:.3f}, w_dv = {w_dv:.3f}")


if __name__ == "__main__":
    main()
