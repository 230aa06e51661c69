"""
Benchmark: the fast Eq. 19-20 forecast against scipy's solve_ivp (rtol 1e-9).

Run from the repository root: ``.venv/bin/python bench/bench_forecast.py``. For each scenario it
prints the best-of-N wall time of ``forecast.forecast`` and of ``forecast.forecast_reference``
(solve_ivp, DOP853 and RK45, rtol 1e-9) over a 3 s forecast on the same 0.02 s grid, their
ratio, and the largest relative difference in V and F_r. It is a measurement, not a test.
"""
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from decel_drag_ros import model  # noqa: E402
from decel_drag_ros.drop import DropParameters  # noqa: E402
from decel_drag_ros.physics.forecast import forecast, forecast_reference  # noqa: E402

#: the paper's half-scale C-9 (100 lb, 15 ft, V_T = 6.7 m/s) with its Table-3 ratios
C9 = DropParameters(payload_mass=45.36, canopy_area=16.4, canopy_diameter=4.57,
                    chute_air_volume=8.6, cd_steady=1.02, air_density=1.186)
HORIZON = 3.0
OUTPUT_DT = 0.02


def scenarios():
    """(name, c_init, v_i, beta, v0, theta0) for the benchmarked forecasts."""
    v_t = model.terminal_speed(C9.payload_mass, C9.air_density, C9.canopy_area, C9.cd_steady)
    c_init, v_i = 3.12 * C9.cd_steady, 1.33 * v_t
    beta = model.beta_exponent(c_init, C9.cd_steady, v_i, v_t)
    return [
        ('end of inflation (Table 3 C-9)', c_init, v_i, beta, v_i, 0.3),
        ('fast shallow start', c_init, v_i, beta, 20.0, 1.2),
        ('constant C_D^steady baseline', C9.cd_steady, v_i, 2.0, v_i, 0.3),
    ]


def best_time(fn, repeat):
    """Best wall time of ``fn()`` over ``repeat`` calls, s."""
    best = float('inf')
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def run(repeat_fast=200, repeat_ref=20):
    """Measure every scenario; returns a list of result dicts (times in s)."""
    results = []
    for name, c_init, v_i, beta, v0, theta0 in scenarios():
        args = (C9, c_init, v_i, beta, 0.0, v0, theta0)
        kw = dict(horizon=HORIZON, output_dt=OUTPUT_DT, stop_fraction=None)
        fast = forecast(*args, **kw)
        row = {'name': name, 'fast': best_time(lambda: forecast(*args, **kw), repeat_fast)}
        for method in ('DOP853', 'RK45'):
            ref = forecast_reference(*args, **kw, method=method)
            row[method] = best_time(lambda: forecast_reference(*args, **kw, method=method),
                                    repeat_ref)
            row[f'err_v_{method}'] = float(np.max(np.abs(fast.speed / ref.speed - 1)))
            row[f'err_fr_{method}'] = float(np.max(np.abs(fast.riser_load / ref.riser_load - 1)))
        results.append(row)
    return results


def main():
    print(f'forecast over {HORIZON:g} s on a {OUTPUT_DT:g} s grid; solve_ivp at rtol 1e-9')
    print(f'{"scenario":34s} {"fast ms":>8s} {"DOP853 ms":>10s} {"ratio":>6s} '
          f'{"RK45 ms":>8s} {"ratio":>6s} {"max rel err V":>14s} {"max rel err F_r":>16s}')
    for r in run():
        print(f'{r["name"]:34s} {r["fast"] * 1e3:8.3f} {r["DOP853"] * 1e3:10.2f} '
              f'{r["DOP853"] / r["fast"]:6.1f} {r["RK45"] * 1e3:8.2f} '
              f'{r["RK45"] / r["fast"]:6.1f} {r["err_v_DOP853"]:14.2e} '
              f'{r["err_fr_DOP853"]:16.2e}')


if __name__ == '__main__':
    main()
