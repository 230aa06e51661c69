"""
The estimator's tests of an identified end of inflation and the drag law's delta(t_i).

Each test reads the fused history of the drop (a ``history`` with ``arrays(t0)`` returning
the load sample times in s, the fused speed in m/s, the total riser load in N and the flight-
path angle in rad from ``t0`` s on, as
:meth:`~decel_drag_ros.estimation.fusion.SpeedFusion.arrays`):

- :func:`early_level`: the load just after line stretch the opening peak must rise above;
  :func:`early_drag_area`: the measured drag area then, the one the inflation must outgrow
  where the line-stretch snatch is the largest load;
- :func:`drag_area_growing`: the measured drag area F_r / V^2 still grows at the t^6 rate
  (inflation goes on);
- :func:`drag_area_stops_growing`: it stops growing at a candidate t_f (Eq. 18 ends there);
- :class:`InflationPeak`: the load peak the identification waits for to have passed;
- :class:`TfVotes`: identifications in a row that agree on t_f.

:func:`acceleration_modulus_at_t_i` is delta(t_i) of the published drag law (Eq. 6 with
Eq. 20's a(t_i)).
"""
import math
from typing import Optional

import numpy as np

from ..physics import model
from ..drop import DropParameters

#: window after line stretch whose mean load is the level the opening peak must rise above, s
EARLY_WINDOW = (0.05, 0.15)
#: the opening peak rises this many times above the early level
PEAK_OVER_EARLY = 1.3
#: the measured drag area this many times its early value marks an inflation well under way
#: (fully inflated, C_init S is at least ~7 b0: b0 is 1-8 % of S)
GROWN_AREA = 3.0
#: share of the t^6 growth rate 6 / t_fill the drag area must show before t_f and lose at it
GROWTH_SHARE = 0.3
#: share of the fill time before t_f over which the drag area's growth rate is measured
GROWTH_WINDOW = 0.15
#: identifications in a row that must place t_f within :data:`T_F_AGREEMENT` load sample
#: periods (and at least 6 ms) of each other before the estimate is published
T_F_REPEATS, T_F_AGREEMENT = 2, 2.0


def _early_window(history, t_line_stretch: float):
    """Return (speed m/s, load N) over :data:`EARLY_WINDOW`, None until those samples are in."""
    t_ls = t_line_stretch
    t, v, f, _ = history.arrays(t_ls)
    if len(t) == 0 or t[-1] < t_ls + EARLY_WINDOW[1]:
        return None
    sel = (t >= t_ls + EARLY_WINDOW[0]) & (t <= t_ls + EARLY_WINDOW[1])
    if sel.sum() < 3:
        sel = np.arange(len(t)) < 3
    return v[sel], f[sel]


def early_level(history, *, t_line_stretch: float) -> Optional[float]:
    """
    Mean total load over :data:`EARLY_WINDOW` after line stretch at ``t_line_stretch`` s.

    (at least the first three samples), N; None until those samples are in.
    """
    window = _early_window(history, t_line_stretch)
    return None if window is None else float(np.mean(window[1]))


def early_drag_area(history, *, t_line_stretch: float) -> Optional[float]:
    """
    Mean measured drag area F_r / V^2 over the window of :func:`early_level`, N s^2/m^2.

    None until those samples are in, or where the fused speed is not positive there.
    """
    window = _early_window(history, t_line_stretch)
    if window is None or not np.all(window[0] > 0.0):
        return None
    return float(np.mean(window[1] / window[0] ** 2))


def drag_area_growing(history, *, now: float, window: float, t_line_stretch: float) -> bool:
    """
    Return True while the measured drag area F_r / V^2 still grows at half the t^6 rate or more.

    Over the last ``window`` s before ``now`` s, at 6 / tau or more (tau: the time since line
    stretch at ``t_line_stretch`` s; inflation goes on, no identification is needed).
    """
    t, v, f, _ = history.arrays(now - window)
    if len(t) < 3 or not np.all(v > 0.0) or not np.all(f > 0.0):
        return False
    tau = max(now - t_line_stretch, 1e-3)
    slope = np.polyfit(t - now, np.log(f) - 2.0 * np.log(v), 1)[0]
    return slope > 0.5 * 6.0 / tau


def drag_area_stops_growing(history, *, t_f: float, t_line_stretch: float, peak_load: float,
                            min_slope_change: float) -> bool:
    """
    Return True if the measured drag area stops growing at ``t_f`` s (Eq. 18 ends there).

    d ln(F_r / V^2)/dt over :data:`GROWTH_WINDOW` of the fill time (at least 30 ms) before
    ``t_f`` and over the data after it: before it, at least :data:`GROWTH_SHARE` of the t^6
    growth rate 6 / t_fill; across it, a drop of at least that much and of
    ``min_slope_change`` (1/s; after the load peak, ``peak_load`` N, but before t_f the load
    falls while the drag area still grows: that is no end of inflation).
    """
    fill = max(t_f - t_line_stretch, 1e-3)
    t, v, f, _ = history.arrays(t_f - max(0.03, GROWTH_WINDOW * fill))
    if len(t) < 4 or not np.all(v > 0.0):
        return False
    log_area = np.log(np.maximum(f, 1e-3 * max(peak_load, 1.0))) - 2.0 * np.log(v)
    before, after = t <= t_f, t >= t_f
    if before.sum() < 2 or after.sum() < 2:
        return False
    slope_before = np.polyfit(t[before], log_area[before], 1)[0]
    slope_after = np.polyfit(t[after], log_area[after], 1)[0]
    growth = GROWTH_SHARE * 6.0 / fill
    return slope_before > growth and slope_before - slope_after > max(min_slope_change, growth)


class InflationPeak:
    """
    The load peak an identification of t_f waits for to have passed.

    The opening-force maximum comes before full inflation, so t_f is looked for once the load
    has passed its peak. That is the largest total load since line stretch, when it rose
    :data:`PEAK_OVER_EARLY` times above the early level; or, where the line-stretch snatch
    stays the largest load of the drop (a heavy payload on a soft riser, whose speed falls by
    several times during a long fill), the largest load since the measured drag area grew
    :data:`GROWN_AREA` times its early value.

    Attributes
    ----------
    load, t : float
        The largest total load since line stretch (N) and its time (s).

    """

    def __init__(self):
        self.load, self.t = 0.0, -math.inf
        self._grown_load, self._t_grown = 0.0, -math.inf
        self._grown = False

    def note(self, t: float, load: float, *, drag_area: Optional[float],
             early_area: Optional[float]) -> None:
        """
        Take one total load ``load`` N at ``t`` s.

        ``drag_area``: the measured F_r / V^2 then, N s^2/m^2; ``early_area``:
        :func:`early_drag_area` (either None while unknown).
        """
        if load > self.load:
            self.load, self.t = load, t
        if not self._grown and None not in (drag_area, early_area) and early_area > 0.0:
            self._grown = drag_area > GROWN_AREA * early_area
        if self._grown and load > self._grown_load:
            self._grown_load, self._t_grown = load, t

    def passed(self, *, now: float, load: float, early_load: float, wait: float) -> bool:
        """
        Return True once the load ``load`` N at ``now`` s is past the peak.

        Below 98 % of it for ``wait`` s or more; the peak since line stretch only when above
        :data:`PEAK_OVER_EARLY` times ``early_load`` N (:func:`early_level`).
        """
        opening = self.load > PEAK_OVER_EARLY * early_load and load < 0.98 * self.load \
            and now - self.t >= wait
        grown = self._grown and load < 0.98 * self._grown_load and now - self._t_grown >= wait
        return opening or grown


class TfVotes:
    """
    Identifications in a row that agree on t_f.

    Each within :data:`T_F_AGREEMENT` load sample periods (at least 6 ms) of the one before.

    Attributes
    ----------
    count : int
        Agreeing identifications in a row so far (0 after :meth:`clear`).

    """

    def __init__(self):
        self.count = 0
        self._last = math.nan           # t_f of the last identification counted, s

    def clear(self) -> None:
        """No identification, or one that does not count: the row is broken."""
        self.count = 0

    def vote(self, t_f: float, *, load_period: float) -> int:
        """
        Count an identification placing t_f at ``t_f`` s.

        (``load_period``: the riser loads' sample period, s); returns :attr:`count`.
        """
        agree = max(0.006, T_F_AGREEMENT * load_period)
        if self.count and abs(self._last - t_f) <= agree:
            self.count += 1
        else:
            self.count = 1
        self._last = t_f
        return self.count


def acceleration_modulus_at_t_i(drop: DropParameters, *, c_init: float, v_i: float,
                                theta_f: float) -> float:
    """
    Return delta(t_i) by Eq. 6 with Eq. 20's a(t_i).

    Eq. 20 there: (m + rho v_chute) a = W cos(theta) - 1/2 rho S C_init V_i^2, for ``c_init``,
    ``v_i`` (m/s) and the flight-path angle ``theta_f`` (rad from the vertical) at the end of
    inflation.
    """
    load_f = 0.5 * drop.air_density * drop.canopy_area * c_init * v_i * v_i
    a_i = (drop.weight * math.cos(theta_f) - load_f) / \
        (drop.payload_mass + drop.air_density * drop.chute_air_volume)
    return model.acceleration_modulus(drop.canopy_diameter, a_i, v_i)
