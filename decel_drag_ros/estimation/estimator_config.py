"""
The estimator's knobs as data.

Each field of :class:`EstimatorConfig` carries its unit, allowed range and one-line description
(:func:`knob`), from which the range check, the class's attribute documentation and the
``decel_drag`` parameter table (``parameters.PARAMETERS``) are made.
"""
import math
import textwrap
from dataclasses import dataclass, field, fields
from typing import Optional, Tuple


def knob(default, unit: str, limits: Optional[Tuple[float, float]], description: str):
    """
    Return a dataclass field of :class:`EstimatorConfig` with its ``default`` and metadata.

    The metadata: ``unit`` ('' for a number of samples or a ratio), ``limits`` (lower bound
    exclusive, upper bound inclusive; None: not a number) and one-line ``description``.
    """
    return field(default=default, metadata={'unit': unit, 'limits': limits,
                                            'description': description})


@dataclass
class EstimatorConfig:
    """
    Every knob of the estimator (the node exposes each as a ROS parameter). SI units.

    Raises ``ValueError`` naming the first knob outside its range.
    """

    forecast_period: float = knob(0.05, 's', (0.0, 0.05),
                                  'Input time between re-forecasts, s (<= 0.05: at least 20 Hz).')
    forecast_horizon: float = knob(30.0, 's', (0.0, 600.0),
                                   'Longest forecast, s (it stops earlier, within 1 % of V_T).')
    forecast_output_dt: float = knob(0.02, 's', (0.0, 1.0), 'Spacing of the forecast points, s.')
    diagnostics_period: float = knob(0.5, 's', (0.0, 60.0),
                                     'Input time between diagnostics outputs, s.')
    stale_timeout: float = knob(0.5, 's', (0.0, 60.0),
                                'A topic silent for this long is reported stale, s.')
    riser_cells: tuple = knob((), '', None,
                              'Expected cell names (the last topic component, e.g. ``r0``); '
                              'empty = learn from the data.')
    riser_group_tolerance: float = knob(
        0.0018, 's', (0.0, 0.01),
        'Cell samples stamped within this after a group\'s first stamp belong to that group, s '
        '(just under the 2 ms cell period: cells sampled at staggered or jittered times still '
        'sum at one sample time).')
    line_stretch_threshold: float = knob(
        0.1, 'W', (0.0, 10.0),
        'Line stretch when the total load rises this many W above the pre-deployment level.')
    negative_load_limit: float = knob(
        0.1, 'W', (0.0, 10.0),
        'Cell tensions below ``-negative_load_limit * W`` are rejected (noise near zero is '
        'kept).')
    max_load: float = knob(1.0e7, 'N', (0.0, 1.0e9),
                           'Cell tensions above this are rejected as absurd, N.')
    spike_jump: float = knob(
        1.0, '', (0.0, 100.0),
        'A cell jumping by more than ``spike_jump * max(W, |last|)`` for a single sample is a '
        'spike.')
    dead_cell_samples: int = knob(
        25, '', (1, 100000),
        'Identical (or missing) samples in a row, while the load changes, that make a cell '
        'dead.')
    max_gap: float = knob(0.05, 's', (0.0, 10.0),
                          'A longer gap between riser sample times is reported, s.')
    airspeed_spike: float = knob(
        0.3, '', (0.0, 10.0),
        'An airspeed more than this fraction off the fused speed is rejected (for at most '
        '``airspeed_spike_samples`` samples in a row; then the sensor is believed again). Not '
        'checked while the deceleration is too fast for the lagged sensor to agree; the speed '
        'fits then drop outliers themselves.')
    airspeed_spike_samples: int = knob(5, '', (0, 1000), 'See ``airspeed_spike``.')
    min_airspeed: float = knob(0.5, 'm/s', (0.0, 100.0),
                               'Accepted speed range of an airspeed sample, m/s.')
    max_airspeed: float = knob(400.0, 'm/s', (0.0, 2000.0),
                               'Accepted speed range of an airspeed sample, m/s.')
    time_jump_threshold: float = knob(
        0.5, 's', (0.0, 3600.0),
        'A stamp this far behind its topic\'s clock (or at most this far ahead of the latest '
        'input time) is held: 5 samples in a row on one new clock are a clock jump (a riser '
        'clock behind resets the estimator, the airspeed\'s is re-based on the loads\'), fewer '
        'are stamp outliers (rejected, counted), s.')
    fault_hold: float = knob(
        1.0, 's', (0.0, 3600.0),
        'A fault stays in the diagnostics this long after its last occurrence, s.')
    inflation_check_period: float = knob(
        0.008, 's', (0.0, 0.05),
        'Input time between identifications of the end of inflation, s (each fits the whole '
        'inflation history so far: a few ms of CPU).')
    min_post_inflation: float = knob(0.012, 's', (0.0, 0.05),
                                     'Data after a candidate t_f needed to accept it, s.')
    max_inflation_time: float = knob(
        12.0, 's', (0.0, 60.0),
        'With no confirmed end of inflation this long after line stretch, the last '
        'identification is published with a WARN check ``inflation_end`` (none: the estimate '
        'is withheld with an ERROR), s.')
    anchor_window: float = knob(
        2.0, 's', (0.0, 60.0),
        'Before line stretch, the fused speed is fitted to this long a window of airspeed '
        'samples; after the estimate, it follows the airspeed with this time constant, s.')
    min_slope_change: float = knob(
        0.5, '1/s', (0.0, 1000.0),
        'Smallest drop of d ln F_r/dt across the identified end of inflation, 1/s (the load '
        'falls faster after t_f: the drag area stops growing and the added air mass joins).')
    refine_delay: float = knob(
        1.5, 's', (0.0, 10.0),
        'Input time after the first estimate when the drag law is refined once, s: by then the '
        'lagged airspeed has seen the whole inflation deceleration, so the sensor lag and the '
        'load scale are observable (t_f and F(t_f) stay as first published).')
    airspeed_lag: Optional[float] = knob(
        None, 's', (0.0, 5.0),
        'First-order time constant of the airspeed sensor, s, when it is known (not set: fitted '
        'to the data, at the first estimate and at the refinement). Known, it makes the first '
        'published estimate about as accurate as the refined one.')
    rearm_timeout: float = knob(
        10.0, 's', (0.0, 3600.0),
        'After line stretch, this long with the total riser load within 0.2 W of the weight or '
        'of zero (or no riser load at all) re-arms the estimator for the next drop, s (it '
        're-arms also 5 s into terminal descent, and on the node\'s ~/reset service).')

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == 'riser_cells':
                if isinstance(value, str) or not all(isinstance(c, str) and c for c in value):
                    raise ValueError(f'riser_cells={value!r} must be a sequence of non-empty '
                                     'cell names')
                self.riser_cells = tuple(value)
                continue
            if value is None and f.name == 'airspeed_lag':
                continue
            low, high = f.metadata['limits']
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and \
                math.isfinite(value) and low < value <= high
            if f.type in (int, 'int') and ok:
                ok = float(value).is_integer()
            if not ok:
                raise ValueError(f'{f.name}={value!r} is outside the allowed range '
                                 f'{low:g} < {f.name} <= {high:g}')
        if self.max_airspeed <= self.min_airspeed:
            raise ValueError(f'max_airspeed={self.max_airspeed!r} must exceed '
                             f'min_airspeed={self.min_airspeed!r}')


def _attribute_docs() -> str:
    """Return the NumPy-style ``Attributes`` section of :class:`EstimatorConfig`'s fields."""
    lines = ['', '    Attributes', '    ----------']
    for f in fields(EstimatorConfig):
        kind = 'float or None' if f.default is None else getattr(f.type, '__name__', f.type)
        lines.append(f'    {f.name} : {kind}')
        lines.append(textwrap.fill(f.metadata['description'], width=99,
                                   initial_indent=' ' * 8, subsequent_indent=' ' * 8))
    return '\n'.join(lines) + '\n'


EstimatorConfig.__doc__ += _attribute_docs()
