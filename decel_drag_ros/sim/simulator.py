"""
A sensor-realistic parachute drop simulator (``decel_drag_ros.commands.simulate`` re-exports it).

The simulator is deliberately richer than the predictor's own equations (Eqs. 17-20), so that a
predictor cannot pass by re-running them:

* two bodies in the vertical plane (x horizontal along the track, z up): the payload and the
  canopy, each with its own mass, joined by an elastic, damped riser that carries tension only;
* release horizontally at the aircraft's true airspeed, a deployment phase with the riser slack
  (near-zero load), then line stretch;
* inflation with the paper's drag area law S C = b0 + b1 tau^6 over the fill time (Eq. 18) acting
  on the canopy along its own air velocity;
* after inflation the paper's law C = C_init (V/V_i)^(beta-2) (Eq. 9, beta from Eq. 10 with
  V_T from C_D^steady) and the added air mass rho v_chute carried by the canopy (Eq. 20);
* fabric flutter (a few seeded sinusoids modulating the drag by about 1.5 %);
* load cells (1-8, any rate) on the risers with unequal, slowly varying shares; sensors with
  noise, gain and offset bias, quantisation, a first-order lag (airspeed) and stamp jitter;
* instead of or besides the cells and the airspeed (``SensorModel.topics``), a payload IMU
  (the specific force in the payload's body frame with a swing, noise, bias and saturation at
  its range) and a GNSS velocity (ENU ground velocity = air velocity + wind, stamped late by
  its latency, noise).

The dynamics are integrated with semi-implicit Euler at 0.5 ms, sub-stepped where a stiff riser
or a light canopy with a large drag area needs it (:func:`_substeps`); the series hold the state
at each 0.5 ms grid time. The truth values are the drag law's own variables, taken from the
simulated state, so integration error never appears as a truth error.
"""
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np
from scipy.signal import lfilter

from ..physics import model
from ..recording.bag import RecordingWriter
from ..recording.cdr import encode_imu, encode_stamped6
from ..contract import (AIRSPEED_TOPIC, AIRSPEED_TYPE, GNSS_VELOCITY_TOPIC, IMU_TOPIC, IMU_TYPE,
                        RISER_LOAD_PREFIX, RISER_LOAD_TYPE, tension)
from ..drop import STANDARD_GRAVITY, DropParameters
from ..events import AirspeedSample, RiserLoadSample

#: release time of every simulated drop (absolute stamp, s)
T0_NS = 1_750_000_000 * 1_000_000_000
#: integration step, s
DT = 0.0005
#: truth topics' sample period (integration steps: 100 Hz)
TRUTH_PERIOD_STEPS = 20
#: sub-stepping limits: riser natural frequency x step and (riser damping + drag slope) / canopy
#: mass x step stay below these (semi-implicit Euler is stable below 2)
SUBSTEP_OMEGA_LIMIT, SUBSTEP_RATE_LIMIT = 0.35, 1.0
#: at most this many sub-steps per 0.5 ms step
MAX_SUBSTEPS = 64
#: knots to m/s
KNOT = 1852.0 / 3600.0
#: sea-level ISA density (indicated -> true airspeed), kg/m^3
RHO_SEA_LEVEL = 1.225
#: release altitude (the paper's 1100 ft MSL), m
DROP_ALTITUDE = 335.0
#: frames written in header.frame_id
LEVEL_FRAME = 'drop_level'
TRUTH_DRAG_TOPIC = '/truth/drag'
TRUTH_AIRSPEED_TOPIC = '/truth/airspeed'
TRUTH_RISER_TOPIC = '/truth/riser_load'
#: the sensor streams a recording may carry (``SensorModel.topics``)
SENSOR_STREAMS = ('cells', 'airspeed', 'imu', 'gnss')
#: frames of the IMU (body axes: z up the riser line, x in the swing's main plane) and GNSS
IMU_FRAME = 'payload_imu'
ENU_FRAME = 'enu'


@dataclass(frozen=True)
class SensorModel:
    """
    Sensor errors (SI units). Defaults: the paper's instrumentation class.

    Attributes
    ----------
    cells : tuple of str
        Load cell names (topics ``/drop/riser_load/<name>``), 1 to 8.
    cell_shares : tuple of float
        Mean share of the total riser tension carried by each cell (normalised), one per cell.
    cell_rate : float
        Sample rate of every cell, Hz (20-2000 is the tested range). Cell j samples at
        j x 0.5 ms (modulo its period) after release, then every 1 / cell_rate s; where the
        period is not a whole number of 0.5 ms integration steps the true tension is
        interpolated linearly at the sample times.
    share_variation : float
        Relative amplitude of each share's slow (0.2-0.6 Hz) variation.
    cell_noise_fraction, cell_noise_floor : float
        Cell noise standard deviation = fraction x reading + floor (N).
    cell_gain_sigma, cell_offset_sigma : float
        Per-cell gain bias (relative) and offset bias (N), drawn once per drop.
    cell_quantum : float
        Cell reading resolution, N.
    cell_jitter : float
        Cell stamp jitter standard deviation, s.
    airspeed_rate : float
        Airspeed sample rate, Hz (5-100 is the tested range); samples from release on, the
        lagged true velocity interpolated where the period is not a whole number of steps.
    airspeed_lag : float
        First-order time constant of the airspeed sensor, s (0: no lag, no filter).
    airspeed_noise : float
        Per-component noise standard deviation, m/s.
    airspeed_gain, airspeed_offset : float
        Scale bias (relative) and offset bias (m/s, per component, signs drawn per drop).
    airspeed_quantum : float
        Airspeed resolution, m/s.
    airspeed_jitter : float
        Airspeed stamp jitter standard deviation, s (clipped at 2.5 sigma).
    topics : tuple of str
        The sensor streams the recording carries, from :data:`SENSOR_STREAMS`: ``cells``
        (``/drop/riser_load/<cell>``), ``airspeed`` (``/drop/airspeed``), ``imu``
        (``/drop/imu``) and ``gnss`` (``/drop/gnss/velocity``); at least one riser-load
        stream (cells or imu) and one speed stream (airspeed or gnss).
    imu_rate : float
        Payload IMU sample rate, Hz (20-1000 is the tested range; samples from release on).
    imu_range : float
        IMU measuring range, m/s^2: a specific-force component beyond it reads +-imu_range.
    imu_noise, imu_bias_sigma : float
        Per-component noise standard deviation and bias (drawn once per drop), m/s^2.
    imu_swing : float
        Amplitude of the payload's swing about the riser line, rad (two seeded pendulum
        motions of 0.3-0.9 Hz, the second at a third of the amplitude).
    imu_lever : float
        Distance of the IMU from the swing's pivot (the riser attachment), m: the swing adds
        its tangential and centripetal accelerations to the specific force.
    gnss_rate : float
        GNSS velocity rate, Hz (1-20 is the tested range).
    gnss_latency : float
        The GNSS velocity at time t is stamped (and logged) at t + gnss_latency, s.
    gnss_noise : float
        Per-component noise standard deviation of the GNSS velocity, m/s.
    wind : tuple of 2 float
        Wind (east, north), m/s: the air mass's ground velocity. The dynamics are air-relative,
        so the wind shows only in the GNSS ground velocity.
    track_heading : float
        Azimuth of the release track (the horizontal air velocity), degrees clockwise from
        north.

    """

    cells: tuple = ('r0', 'r1', 'r2', 'r3')
    cell_shares: tuple = (0.28, 0.22, 0.26, 0.24)
    cell_rate: float = 500.0
    share_variation: float = 0.04
    cell_noise_fraction: float = 0.006
    cell_noise_floor: float = 0.3
    cell_gain_sigma: float = 0.003
    cell_offset_sigma: float = 0.4
    cell_quantum: float = 0.05
    cell_jitter: float = 20e-6
    airspeed_rate: float = 50.0
    airspeed_lag: float = 0.15
    airspeed_noise: float = 0.15
    airspeed_gain: float = 0.005
    airspeed_offset: float = 0.05
    airspeed_quantum: float = 0.01
    airspeed_jitter: float = 1e-3
    topics: tuple = ('cells', 'airspeed')
    imu_rate: float = 200.0
    imu_range: float = 160.0
    imu_noise: float = 0.05
    imu_bias_sigma: float = 0.03
    imu_swing: float = 0.1
    imu_lever: float = 0.2
    gnss_rate: float = 5.0
    gnss_latency: float = 0.1
    gnss_noise: float = 0.05
    wind: tuple = (0.0, 0.0)
    track_heading: float = 90.0

    def __post_init__(self):
        topics = tuple(self.topics)
        if (not set(topics) <= set(SENSOR_STREAMS) or len(set(topics)) != len(topics)
                or not {'cells', 'imu'} & set(topics) or not {'airspeed', 'gnss'} & set(topics)):
            raise ValueError(f'topics={self.topics!r}: give distinct streams of '
                             f'{", ".join(SENSOR_STREAMS)}, at least one of cells and imu and '
                             f'one of airspeed and gnss')
        if len(self.wind) != 2 or not all(isinstance(w, (int, float)) and math.isfinite(w)
                                          for w in self.wind):
            raise ValueError(f'wind={self.wind!r} must be two numbers (east, north) in m/s')
        if not isinstance(self.imu_range, (int, float)) or not 0 < self.imu_range < math.inf:
            raise ValueError(f'imu_range={self.imu_range!r} must be a positive number of m/s^2')
        if not isinstance(self.track_heading, (int, float)) or not math.isfinite(
                self.track_heading):
            raise ValueError(f'track_heading={self.track_heading!r} must be a number of degrees')
        if not 1 <= len(self.cells) <= 8 or len(set(self.cells)) != len(self.cells):
            raise ValueError(f'cells={self.cells!r}: give 1 to 8 distinct cell names')
        if len(self.cell_shares) != len(self.cells) or min(self.cell_shares) <= 0:
            raise ValueError(f'cell_shares={self.cell_shares!r}: one positive share per cell '
                             f'({len(self.cells)})')
        for name in ('cell_rate', 'airspeed_rate', 'imu_rate', 'gnss_rate'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f'{name}={value!r} must be a positive rate in Hz')
            if value > 1.0 / DT:
                raise ValueError(
                    f'{name}={value!r} Hz is above the integration rate {1.0 / DT:g} Hz')
        for name in ('airspeed_lag', 'airspeed_noise', 'share_variation', 'cell_gain_sigma',
                     'imu_noise', 'imu_bias_sigma', 'imu_swing', 'imu_lever', 'gnss_latency',
                     'gnss_noise'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f'{name}={value!r} must be a non-negative number')
        if self.share_variation >= 1.0:
            raise ValueError(f'share_variation={self.share_variation!r} must be below 1')


#: sensor fields recorded in the ``simulation`` metadata of a recording with an IMU or GNSS
FIELD_SETTINGS_FIELDS = {'imu': ('imu_rate', 'imu_range', 'imu_noise', 'imu_swing'),
                         'gnss': ('gnss_rate', 'gnss_latency', 'gnss_noise', 'track_heading')}
#: scenario fields recorded in the ``simulation`` metadata
SETTINGS_FIELDS = ('c_init', 'fill_time', 'b0', 'canopy_mass', 'release_kias', 'deployment_time',
                   'riser_length', 'riser_frequency', 'riser_damping', 'flutter_amplitude',
                   'added_mass_ramp')
#: sensor fields recorded in the ``simulation`` metadata (besides the number of cells)
SENSOR_SETTINGS_FIELDS = ('cell_rate', 'cell_gain_sigma', 'share_variation', 'airspeed_rate',
                          'airspeed_lag', 'airspeed_noise')


@dataclass(frozen=True)
class FaultModel:
    """
    Telemetry faults injected into the sensor streams (none by default).

    Times are relative to the end of inflation t_f, in s.

    Attributes
    ----------
    dead_cell : str
        Cell that dies (e.g. ``'r2'``), or '' for none.
    dead_cell_at : float
        From then on the dead cell reads ``dead_cell_value``, or (None) its reading at that time.
    dead_cell_value : float or None
        Stuck reading, N.
    cell_gap : tuple
        ``(start, duration)``: every cell silent (telemetry packet loss), or () for none.
    airspeed_gap : tuple
        ``(start, duration)``: the airspeed topic silent, or ().
    cell_spikes, airspeed_spikes : int
        Single-sample spikes (+8 W on a random cell; +25 m/s on vx), at seeded times from 0.2 s
        before line stretch on, never within 50 ms of t_f.
    airspeed_clock_jump : tuple
        ``(at, jump)``: from ``at`` on the airspeed stamps are offset by ``jump`` s (a sensor
        clock reset when negative); log times stay true. () for none.

    """

    dead_cell: str = ''
    dead_cell_at: float = 1.0
    dead_cell_value: Optional[float] = None
    cell_gap: tuple = ()
    airspeed_gap: tuple = ()
    cell_spikes: int = 0
    airspeed_spikes: int = 0
    airspeed_clock_jump: tuple = ()


@dataclass(frozen=True)
class DropScenario:
    """
    Everything that defines one simulated drop (SI units unless stated).

    Attributes
    ----------
    name : str
        Preset name (the recording's file stem).
    drop : DropParameters
        What the predictor is told: total suspended mass m (payload body + canopy), S, D,
        v_chute, C_D^steady, rho.
    c_init : float
        Drag function at the end of inflation, C_init = S C(t_f) / S (Eq. 18 at tau = t_fill).
    fill_time : float
        Inflation (fill) time t_fill from line stretch to full inflation, s.
    b0 : float
        Drag area at line stretch S(0) C(0), m^2 (Eq. 18); also the payload-and-pack drag area
        while the riser deploys.
    canopy_mass : float
        Canopy (cloth and lines) mass, part of ``drop.payload_mass``, kg.
    release_kias : float
        Aircraft indicated airspeed at release, kt (true airspeed = KIAS sqrt(1.225 / rho)).
    deployment_time : float
        Release to line stretch, s (riser slack, near-zero load).
    riser_length : float
        Unstretched payload-to-canopy distance, m.
    riser_frequency : float
        Riser axial natural frequency with the bare canopy mass, Hz (sets the stiffness).
    riser_damping : float
        Riser damping ratio with the bare canopy mass (0.05-0.7 is the tested range).
    flutter_amplitude : float
        Relative drag modulation by fabric flutter.
    added_mass_ramp : float
        Time over which the added air mass rho v_chute joins the canopy after t_f, s (linear
        ramp; 0: all at once at t_f).
    settle_time : float
        The recording ends once the payload speed has stayed within 0.5 % of V_T this long, s.
    min_after_inflation : float
        ... but lasts at least this long after t_f, s.
    sensors : SensorModel
    faults : FaultModel
        Injected telemetry faults (none by default).
    paper : dict
        The Table 3 row this drop reproduces (for docs and tests), or empty.

    """

    name: str
    drop: DropParameters
    c_init: float
    fill_time: float
    b0: float
    canopy_mass: float
    release_kias: float = 100.0
    deployment_time: float = 0.45
    riser_length: float = 6.0
    riser_frequency: float = 60.0
    riser_damping: float = 0.5
    flutter_amplitude: float = 0.015
    added_mass_ramp: float = 0.0
    settle_time: float = 1.5
    min_after_inflation: float = 0.0
    sensors: SensorModel = field(default_factory=SensorModel)
    faults: FaultModel = field(default_factory=FaultModel)
    paper: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ('c_init', 'fill_time', 'b0', 'canopy_mass', 'release_kias', 'deployment_time',
                     'riser_length', 'riser_frequency', 'riser_damping'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f'{name}={value!r} must be a positive number')
        if self.canopy_mass >= 0.5 * self.drop.payload_mass:
            raise ValueError(f'canopy_mass={self.canopy_mass!r} must be below half of '
                             f'payload_mass={self.drop.payload_mass!r} (it is part of it)')
        if self.b0 >= self.c_init * self.drop.canopy_area:
            raise ValueError(f'b0={self.b0!r} m^2 must be below the final drag area '
                             f'c_init*canopy_area={self.c_init * self.drop.canopy_area!r} m^2')
        if not 0 <= self.flutter_amplitude < 0.2:
            raise ValueError(f'flutter_amplitude={self.flutter_amplitude!r} must be in [0, 0.2)')
        for name in ('added_mass_ramp', 'settle_time', 'min_after_inflation'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f'{name}={value!r} must be a non-negative number of seconds')

    @property
    def release_speed(self) -> float:
        """Return the true airspeed at release, m/s."""
        return self.release_kias * KNOT * math.sqrt(RHO_SEA_LEVEL / self.drop.air_density)

    @property
    def b1(self) -> float:
        """Eq. 18 coefficient b1 = (S C(t_f) - b0) / t_fill^6, m^2/s^6."""
        return (self.c_init * self.drop.canopy_area - self.b0) / self.fill_time ** 6


@dataclass
class SimulatedDrop:
    """
    One simulated drop: the recording's content, its truth and the true time series.

    Attributes
    ----------
    scenario : DropScenario
    drop : DropParameters
    seed : int
    truth : dict
        The recording's ``truth`` metadata as floats (see :func:`simulate_drop`).
    series : dict of numpy.ndarray
        True state at every 0.5 ms grid time: ``t`` (absolute s), ``vx``, ``vz`` (payload air
        velocity, m/s), ``tension`` (total riser tension, N), ``drag_x``, ``drag_z`` (canopy
        drag, N), ``altitude`` (payload, m MSL), ``canopy_speed`` (canopy airspeed, m/s).
    messages : list
        ``(log_time_ns, stamp_ns, topic, values6, frame_id)`` in log-time order: a twist's
        linear and angular parts, a wrench's force and torque, an IMU's linear acceleration
        and angular velocity.
    faults : dict
        The ``faults`` metadata (empty without faults).

    """

    scenario: DropScenario
    seed: int
    truth: Dict[str, float]
    series: Dict[str, np.ndarray]
    messages: list
    faults: Dict[str, str] = field(default_factory=dict)

    @property
    def drop(self) -> DropParameters:
        """Return the drop parameters the recording announces (``drop`` metadata)."""
        return self.scenario.drop

    def events(self) -> List[Union[AirspeedSample, RiserLoadSample]]:
        """
        Return the cells' and the airspeed's samples, in the recording's order.

        They are exactly as it holds them (the IMU and GNSS messages, which the node converts, are
        left out).
        """
        out = []
        for _, stamp_ns, topic, values, frame_id in self.messages:
            stamp = stamp_ns // 1_000_000_000 + (stamp_ns % 1_000_000_000) * 1e-9
            if topic == AIRSPEED_TOPIC:
                out.append(AirspeedSample(topic, stamp, values[0], values[1], values[2], frame_id))
            elif topic.startswith(RISER_LOAD_PREFIX):   # as bag.Recording.events
                out.append(RiserLoadSample(topic, stamp, topic[len(RISER_LOAD_PREFIX):],
                                           tension(values[0], values[1], values[2])))
        return out

    def write(self, path, compression: str = 'zstd') -> Path:
        """Write the recording (the contract; deterministic bytes) and return its path."""
        sensors = self.scenario.sensors
        with RecordingWriter(path, compression=compression) as writer:
            if 'airspeed' in sensors.topics:
                writer.add_channel(AIRSPEED_TOPIC, AIRSPEED_TYPE)
            if 'cells' in sensors.topics:
                for cell in sensors.cells:
                    writer.add_channel(RISER_LOAD_PREFIX + cell, RISER_LOAD_TYPE)
            if 'imu' in sensors.topics:
                writer.add_channel(IMU_TOPIC, IMU_TYPE)
            if 'gnss' in sensors.topics:
                writer.add_channel(GNSS_VELOCITY_TOPIC, AIRSPEED_TYPE)
            writer.add_channel(TRUTH_DRAG_TOPIC, RISER_LOAD_TYPE)
            writer.add_channel(TRUTH_RISER_TOPIC, RISER_LOAD_TYPE)
            writer.add_channel(TRUTH_AIRSPEED_TOPIC, AIRSPEED_TYPE)
            writer.add_metadata('drop', self.drop_metadata())
            writer.add_metadata('truth', {k: repr(float(v)) for k, v in self.truth.items()})
            writer.add_metadata('simulation', self.settings())
            if self.faults:
                writer.add_metadata('faults', self.faults)
            for log_ns, stamp_ns, topic, values, frame_id in self.messages:
                if topic == IMU_TOPIC:
                    data = encode_imu(stamp_ns, frame_id, values[:3], angular_velocity=values[3:])
                else:
                    data = encode_stamped6(stamp_ns, frame_id, values)
                writer.write(topic, log_ns, data)
        return Path(path)

    def _body_mass(self) -> float:
        """Mass of the payload body (the IMU's), kg: the suspended mass less the canopy's."""
        return float(self.drop.payload_mass - self.scenario.canopy_mass)

    def drop_metadata(self) -> Dict[str, str]:
        """
        Return the ``drop`` metadata.

        The drop parameters, and the input parameters a replay needs when the recording carries no
        cells (``load_source: imu``, ``imu_range``, ``payload_body_mass``) or no airspeed
        (``speed_source: gnss``, ``gnss_latency``).
        """
        values = self.drop.to_metadata()
        sensors = self.scenario.sensors
        if 'cells' not in sensors.topics:
            values.update(load_source='imu', imu_range=repr(float(sensors.imu_range)),
                          payload_body_mass=repr(self._body_mass()))
        if 'airspeed' not in sensors.topics:
            values.update(speed_source='gnss', gnss_latency=repr(float(sensors.gnss_latency)))
        return values

    def field_parameters(self, wind: bool = True) -> Dict[str, object]:
        """
        Node parameters for the IMU and GNSS inputs of this drop (empty without them).

        ``load_source: imu``, ``imu_range`` and ``payload_body_mass`` with an IMU, ``speed_source:
        gnss``, ``gnss_latency`` and (``wind``) the true ``wind_velocity`` with a GNSS.
        """
        sensors = self.scenario.sensors
        values: Dict[str, object] = {}
        if 'imu' in sensors.topics:
            values.update(load_source='imu', imu_range=float(sensors.imu_range),
                          payload_body_mass=self._body_mass())
        if 'gnss' in sensors.topics:
            values.update(speed_source='gnss', gnss_latency=float(sensors.gnss_latency))
            if wind:
                values['wind_velocity'] = [float(sensors.wind[0]), float(sensors.wind[1]), 0.0]
        return values

    def settings(self) -> Dict[str, str]:
        """
        Return the ``simulation`` metadata.

        Scenario name, seed and the simulator's own inputs.
        """
        s = self.scenario
        values = {'scenario': s.name, 'seed': str(self.seed),
                  'simulator': 'decel_drag_ros.simulate'}
        for name in SETTINGS_FIELDS:
            values[name] = repr(float(getattr(s, name)))
        values['b1'] = repr(s.b1)
        sen = s.sensors
        values['cells'] = str(len(sen.cells))
        for name in SENSOR_SETTINGS_FIELDS:
            values[name] = repr(float(getattr(sen, name)))
        if sen.topics != SensorModel.topics:
            values['topics'] = ' '.join(sen.topics)
        for stream, names in FIELD_SETTINGS_FIELDS.items():
            if stream in sen.topics:
                values.update({name: repr(float(getattr(sen, name))) for name in names})
        if 'gnss' in sen.topics:
            values['wind'] = ' '.join(repr(float(w)) for w in sen.wind)
        return values


def _flutter(rng, amplitude: float):
    """Seeded fabric flutter: relative drag modulation eps(t) from four sinusoids (2-14 Hz)."""
    freqs = rng.uniform((2.0, 4.5, 7.0, 10.0), (4.0, 6.5, 9.5, 14.0))
    phases = rng.uniform(0.0, 2.0 * math.pi, 4)
    weights = np.array([0.5, 0.3, 0.15, 0.05]) * amplitude
    return tuple(zip((2.0 * math.pi * freqs).tolist(), phases.tolist(), weights.tolist()))


def _integrate(s: DropScenario, flutter, until: Optional[float] = None):
    """
    Integrate the two-body drop from release (time in s from release).

    Both bodies fly along one flight path of angle theta from the vertical (the canopy trails
    the payload on the riser, so drag, tension and the along-path weight components act
    tangentially and only gravity's normal component turns the path, Eq. 19). Along the path:

    * payload: m_p dV_p/dt = m_p g cos(theta) - T;
    * canopy: (m_c + m_add(t)) dV_c/dt = m_c g cos(theta) + T - D(V_c) (1 + eps(t)), with
      m_add = rho v_chute after inflation (Eq. 20's added mass; ramped in linearly over
      ``added_mass_ramp`` s from t_f, at once when 0), eps the flutter;
    * riser: T = max(0, k s + c ds/dt), s its stretch (tension only), k and c from the riser's
      natural frequency and damping ratio with the bare canopy mass;
    * D = 1/2 rho (b0 + b1 tau^6) V_c^2 during inflation (Eq. 18) and
      1/2 rho S C_init (V_c/V_ic)^(beta-2) V_c^2 after it (Eq. 9), V_ic the canopy speed at the
      first (sub-)step at or after t_f, where the law takes over.

    Before line stretch payload and packed canopy fall as one body of drag area b0 with the
    riser slack. Each 0.5 ms step after line stretch is split into :func:`_substeps` equal
    sub-steps (one for a preset). Runs until the payload speed has stayed within 0.5 % of V_T
    for ``settle_time`` s and ``min_after_inflation`` s have passed since t_f (or until
    ``until``).

    Returns
    -------
    (dict, dict)
        The true series (state at each grid time t, before that step's update) and the drag
        law's variables ``v_i`` (V_ic, m/s), ``beta`` and ``t_switch`` (s from release), or an
        empty dict when the integration stopped before t_f.

    """
    d = s.drop
    g, rho = STANDARD_GRAVITY, d.air_density
    m_total, m_c = d.payload_mass, s.canopy_mass
    m_p = m_total - m_c
    mu = m_p * m_c / m_total
    omega = 2.0 * math.pi * s.riser_frequency
    k = mu * omega ** 2
    c = 2.0 * s.riser_damping * math.sqrt(k * mu)
    b0, b1 = s.b0, s.b1
    n_ls = int(round(_line_stretch_time(s) / DT))
    t_ls, t_fill = n_ls * DT, s.fill_time
    t_f = t_ls + t_fill
    t_law = t_f - 1e-9   # a t_f on the grid is taken at its grid step despite rounding
    area, cd = d.canopy_area, d.cd_steady
    v_t = model.terminal_speed(m_total, rho, area, cd)
    added = rho * d.chute_air_volume
    ramp = s.added_mass_ramp
    half_rho = 0.5 * rho
    riser_substeps = max(1, math.ceil(DT * omega / SUBSTEP_OMEGA_LIMIT))
    settle, min_end = s.settle_time, t_f + s.min_after_inflation

    x, z, theta = 0.0, DROP_ALTITUDE, 0.5 * math.pi
    v_p = v_c = s.release_speed
    stretch = 0.0
    ts, vxs, vzs, tens, dxs, dzs, alts, vcs = [], [], [], [], [], [], [], []
    law = {}
    v_ic = beta_exp = settled_at = None

    def forces(t, v_p, v_c, stretch):
        """(tension, drag, canopy mass) at time t (after line stretch)."""
        tension = k * stretch + c * (v_p - v_c)
        if stretch <= 0.0 or tension < 0.0:
            tension = 0.0
        eps = 0.0
        for w, phase, amp in flutter:
            eps += amp * math.sin(w * t + phase)
        if t < t_law:
            tau = t - t_ls
            drag_area = b0 + b1 * tau ** 6
            eps *= tau / t_fill
            m_canopy = m_c
        else:
            drag_area = area * s.c_init * (v_c / v_ic) ** (beta_exp - 2.0)
            if ramp > 0.0 and t - t_f < ramp:
                m_canopy = m_c + added * max(t - t_f, 0.0) / ramp
            else:
                m_canopy = m_c + added
        return tension, half_rho * drag_area * v_c * v_c * (1.0 + eps), m_canopy

    def law_from(t, v_ic):
        """Return the variables of the drag law that takes over at t, the canopy at speed v_ic."""
        if v_ic <= v_t:
            raise ValueError(f'the canopy reached terminal speed ({v_t:.2f} m/s) during '
                             f'inflation; shorten fill_time={t_fill!r} s')
        return {'v_i': v_ic, 'beta': model.beta_exponent(s.c_init, cd, v_ic, v_t), 't_switch': t}

    def stopped(t, body):
        return ValueError(f'{s.name}: the {body} stopped in the air at t={t:.4f} s (a riser of '
                          f'{s.riser_frequency:g} Hz is too soft for this drop)')

    for n in range(int(60.0 / DT)):
        t = n * DT
        sin_t, cos_t = math.sin(theta), math.cos(theta)
        if n < n_ls:   # deployment: payload and pack as one body, drag area b0, riser slack
            tension = drag = 0.0
            v_c = v_p
        else:
            if v_ic is None and t >= t_law:
                law = law_from(t, v_c)
                v_ic, beta_exp = law['v_i'], law['beta']
            tension, drag, m_canopy = forces(t, v_p, v_c, stretch)
        ts.append(t)
        vxs.append(v_p * sin_t)
        vzs.append(-v_p * cos_t)
        tens.append(tension)
        dxs.append(-drag * sin_t)
        dzs.append(drag * cos_t)
        alts.append(z)
        vcs.append(v_c)
        if until is not None and t >= until:
            break
        if n < n_ls:
            drag_pack = half_rho * b0 * v_p * v_p
            v_p += (g * cos_t - drag_pack / m_total) * DT
            v_c = v_p
            dt, steps = DT, 1
        else:
            steps = _substeps(riser_substeps, c, drag, v_c, m_canopy)
            dt = DT / steps
        for j in range(steps):
            if j:
                tj = t + j * dt
                sin_t, cos_t = math.sin(theta), math.cos(theta)
                if v_ic is None and tj >= t_law:
                    law = law_from(tj, v_c)
                    v_ic, beta_exp = law['v_i'], law['beta']
                tension, drag, m_canopy = forces(tj, v_p, v_c, stretch)
            if n >= n_ls:
                v_p += (g * cos_t - tension / m_p) * dt
                v_c += ((m_c * g * cos_t + tension - drag) / m_canopy) * dt
                stretch += (v_p - v_c) * dt
            theta -= g * sin_t / v_p * dt
            x += v_p * sin_t * dt
            z -= v_p * cos_t * dt
            if v_c <= 0.0:
                raise stopped(t, 'canopy')
            if v_p <= 0.1:   # the flight path would turn back: outside this model
                raise stopped(t, 'payload')
        if not math.isfinite(v_p + v_c):
            raise ValueError(f'{s.name}: the integration diverged at t={t:.4f} s')
        if until is None and v_ic is not None:
            if abs(v_p - v_t) > 0.005 * v_t:
                settled_at = None
            elif settled_at is None:
                settled_at = t
            elif t > settled_at + settle and t >= min_end:
                break
    else:
        raise ValueError(f'{s.name}: no steady descent within 60 s')
    series = {'t': np.array(ts), 'vx': np.array(vxs), 'vz': np.array(vzs),
              'tension': np.array(tens), 'drag_x': np.array(dxs), 'drag_z': np.array(dzs),
              'altitude': np.array(alts), 'canopy_speed': np.array(vcs)}
    return series, law


def _substeps(riser_substeps: int, damping: float, drag: float, v_c: float,
              m_canopy: float) -> int:
    """
    Sub-steps for the next 0.5 ms step after line stretch.

    Semi-implicit Euler is stable while the riser's natural frequency times the step and the
    rate (c + dD/dV_c) / m_canopy times the step (the canopy's velocity relaxation: riser damping
    c plus the drag's slope 2 D / V_c) stay below 2; the step is split so that they stay below
    :data:`SUBSTEP_OMEGA_LIMIT` and :data:`SUBSTEP_RATE_LIMIT` (at most :data:`MAX_SUBSTEPS`).
    """
    rate = (damping + 2.0 * drag / v_c) / m_canopy if v_c > 0.0 else damping / m_canopy
    steps = max(riser_substeps, math.ceil(DT * rate / SUBSTEP_RATE_LIMIT))
    return min(steps, MAX_SUBSTEPS)


def _line_stretch_time(s: DropScenario) -> float:
    """Line stretch, s from release (on the integration grid)."""
    return round(s.deployment_time / DT) * DT


def _at_inflation_end(s: DropScenario, series) -> Tuple[float, float]:
    """(payload speed in m/s, cos theta) at t_f from the true series."""
    t_f = _line_stretch_time(s) + s.fill_time
    vx = float(np.interp(t_f, series['t'], series['vx']))
    vz = float(np.interp(t_f, series['t'], series['vz']))
    v_i = math.hypot(vx, vz)
    return v_i, -vz / v_i


def inflation_end_state(scenario: DropScenario, seed: int = 0) -> Tuple[float, float]:
    """
    Simulate only up to the end of inflation: (payload V_i in m/s, cos theta(t_f)).

    V_i is the payload's airspeed at t_f (the truth ``v_i_payload``: what the paper's
    instrumentation measured, so the presets are calibrated on it). The fast path for
    calibrating presets (``presets.calibrate``); the flutter is the one of
    ``simulate_drop(scenario, seed)``, so V_i is the same.

    Raises
    ------
    ValueError
        When the canopy reaches terminal speed before the end of inflation.

    """
    flutter = _flutter(np.random.default_rng([int(seed), 0x5eed]), scenario.flutter_amplitude)
    until = _line_stretch_time(scenario) + scenario.fill_time + 0.005
    series, _ = _integrate(scenario, flutter, until=until)
    return _at_inflation_end(scenario, series)


def line_stretch_speed(scenario: DropScenario) -> float:
    """
    Return True airspeed at line stretch, m/s (for a fill time n D / V given the fill constant n).

    Only the deployment phase is integrated (flutter plays no part in it).
    """
    t_ls = _line_stretch_time(scenario)
    series, _ = _integrate(scenario, (), until=t_ls)
    return float(math.hypot(series['vx'][-1], series['vz'][-1]))


def _truth(s: DropScenario, series, law) -> Dict[str, float]:
    """Return the truth record from the simulated series (definitions in :func:`simulate_drop`)."""
    d = s.drop
    t0 = T0_NS * 1e-9
    t_ls = _line_stretch_time(s)
    t_f = t_ls + s.fill_time
    v_i_payload, cos_theta = _at_inflation_end(s, series)
    v_i = law['v_i']
    v_t = model.terminal_speed(d.payload_mass, d.air_density, d.canopy_area, d.cd_steady)
    drag_i = 0.5 * d.air_density * d.canopy_area * s.c_init * v_i ** 2
    a_i = (d.weight * cos_theta - drag_i) / (d.payload_mass + d.air_density * d.chute_air_volume)
    return {
        'c_init': s.c_init,
        'beta': law['beta'],
        'v_i': v_i,
        'v_i_payload': v_i_payload,
        'v_terminal': v_t,
        'cd_steady': d.cd_steady,
        'delta_i': model.acceleration_modulus(d.canopy_diameter, a_i, v_i),
        't_line_stretch': t0 + t_ls,
        't_inflation_end': t0 + t_f,
        'peak_riser_load': float(series['tension'].max()),
        'b0': s.b0,
        'b1': s.b1,
    }


def _quantise(x, quantum):
    return np.round(x / quantum) * quantum


def _sample_times(t, rate: float, offset: float):
    """
    Sample times (s, relative) of a sensor at ``rate`` Hz starting ``offset`` s after t[0].

    Returns (times, indices): the grid indices where the period is a whole number of
    integration steps (the samples are then exact), else None (interpolate).
    """
    steps = 1.0 / (rate * DT)
    whole = int(round(steps))
    if whole >= 1 and abs(steps - whole) < 1e-6:
        idx = np.arange(int(round(offset / DT)) % whole, len(t), whole)
        return t[idx], idx
    period = 1.0 / rate
    count = int(math.floor((t[-1] - t[0] - offset % period) / period)) + 1
    times = t[0] + offset % period + period * np.arange(max(count, 0))
    return times[times <= t[-1]], None


def _sample(values, t, times, idx):
    """``values`` (on the grid ``t``) at the sample times: exact on the grid, else linear."""
    return values[idx] if idx is not None else np.interp(times, t, values)


def _sensors(s: DropScenario, series, rng) -> Dict[str, list]:
    """
    Sample the sensors and truth topics.

    Topic -> [log_ns, stamp_ns, values (N, 6), frame_id].
    """
    sen = s.sensors
    t, tension = series['t'], series['tension']
    n = len(t)
    streams = {}

    def stream(topic, times, stamps, columns, frame):
        values = np.zeros((len(times), 6))
        for k, column in columns.items():
            values[:, k] = column
        log = T0_NS + np.round(times * 1e9).astype(np.int64) if stamps is None else stamps
        streams[topic] = [log, log.copy(), values, frame]

    shares = np.array(sen.cell_shares, float)
    shares = shares / shares.sum()
    share_freq = rng.uniform(0.2, 0.6, len(shares))
    share_phase = rng.uniform(0.0, 2.0 * math.pi, len(shares))

    def share_at(j, times):
        """Cell j's normalised share of the total tension at ``times``."""
        phase = 2.0 * math.pi * share_freq[:, None] * times + share_phase[:, None]
        share = shares[:, None] * (1.0 + sen.share_variation * np.sin(phase))
        return share[j] / share.sum(axis=0)

    gains = 1.0 + rng.normal(0.0, sen.cell_gain_sigma, len(shares))
    offsets = rng.normal(0.0, sen.cell_offset_sigma, len(shares))
    for j, cell in enumerate(sen.cells):
        times, idx = _sample_times(t, sen.cell_rate, j * DT)
        true = share_at(j, times) * _sample(tension, t, times, idx)
        sigma = sen.cell_noise_fraction * true + sen.cell_noise_floor
        noise = sigma * rng.standard_normal(len(times))
        reading = _quantise(gains[j] * true + offsets[j] + noise, sen.cell_quantum)
        limit = 2.5 * sen.cell_jitter
        jitter = np.clip(rng.normal(0.0, sen.cell_jitter, len(times)), -limit, limit)
        stamps = T0_NS + np.round((times + jitter) * 1e9).astype(np.int64)
        stream(RISER_LOAD_PREFIX + cell, times, stamps, {2: reading}, f'riser_{cell}')
    # airspeed: first-order lag (exact discretisation; none when 0), scale and offset bias,
    # noise, quantum
    if sen.airspeed_lag > 0.0:
        alpha = 1.0 - math.exp(-DT / sen.airspeed_lag)
        lagged = [lfilter([alpha], [1.0, alpha - 1.0], series[key],
                          zi=[(1.0 - alpha) * series[key][0]])[0] for key in ('vx', 'vz')]
    else:
        lagged = [series['vx'], series['vz']]
    times, idx = _sample_times(t, sen.airspeed_rate, 0.0)
    signs = rng.choice((-1.0, 1.0), 2)
    gain = 1.0 + sen.airspeed_gain
    meas = [_quantise(gain * _sample(lagged[i], t, times, idx) + signs[i] * sen.airspeed_offset
                      + sen.airspeed_noise * rng.standard_normal(len(times)), sen.airspeed_quantum)
            for i in range(2)]
    jitter = np.clip(rng.normal(0.0, sen.airspeed_jitter, len(times)), -2.5 * sen.airspeed_jitter,
                     2.5 * sen.airspeed_jitter)
    stamps = T0_NS + np.round((times + jitter) * 1e9).astype(np.int64)
    stream(AIRSPEED_TOPIC, times, stamps, {0: meas[0], 2: meas[1]}, LEVEL_FRAME)
    # truth topics, exact stamps
    idx = np.arange(0, n, TRUTH_PERIOD_STEPS)
    stream(TRUTH_DRAG_TOPIC, t[idx], None, {0: series['drag_x'][idx], 2: series['drag_z'][idx]},
           LEVEL_FRAME)
    stream(TRUTH_RISER_TOPIC, t[idx], None, {2: tension[idx]}, LEVEL_FRAME)
    stream(TRUTH_AIRSPEED_TOPIC, t[idx], None, {0: series['vx'][idx], 2: series['vz'][idx]},
           LEVEL_FRAME)
    return streams


def _specific_force(s: DropScenario, series):
    """
    Return the payload's specific force magnitude on the grid, m/s^2.

    The riser tension over the payload body's mass (the tension acts along the flight path, so
    gravity's normal component turns the path and leaves no normal specific force). The payload
    body has no drag of its own in this model and the pack's drag during deployment is not passed
    on by the slack riser, so the IMU reads free fall until line stretch, as the cells read zero.
    """
    return series['tension'] / (s.drop.payload_mass - s.canopy_mass)


def _swing(rng, amplitude: float, times):
    """
    Seeded payload swing at ``times``.

    (angle, angular rate, angular acceleration) of the main (x) and the lateral (y) swing, rad,
    rad/s, rad/s^2.
    """
    omega = 2.0 * math.pi * rng.uniform(0.3, 0.9, 2)
    phase = rng.uniform(0.0, 2.0 * math.pi, 2)
    amp = amplitude * np.array([1.0, 1.0 / 3.0])
    arg = omega[:, None] * times + phase[:, None]
    return (amp[:, None] * np.sin(arg), (amp * omega)[:, None] * np.cos(arg),
            -(amp * omega ** 2)[:, None] * np.sin(arg))


def _field_sensors(s: DropScenario, series, rng) -> Dict[str, list]:
    """
    Return the payload IMU and GNSS streams ``s.sensors.topics`` asks for.

    Topic -> [log_ns, stamp_ns, values (N, 6), frame_id].

    IMU: the specific force along the riser line, turned into the body frame by the swing
    (angles phi about y, chi about x), plus the swing's tangential and centripetal
    accelerations at ``imu_lever`` from the pivot, bias and noise per component, each
    component clipped at +-imu_range; the angular rate in columns 3-5. GNSS: the payload's air
    velocity in ENU (the track along ``track_heading``) plus the wind and noise, stamped and
    logged ``gnss_latency`` late.
    """
    sen = s.sensors
    t = series['t']
    streams = {}
    if 'imu' in sen.topics:
        times, idx = _sample_times(t, sen.imu_rate, 0.0)
        force = _sample(_specific_force(s, series), t, times, idx)
        (phi, chi), (phi_rate, chi_rate), (phi_acc, chi_acc) = _swing(rng, sen.imu_swing, times)
        lever = sen.imu_lever
        body = np.column_stack([force * np.sin(phi) - lever * phi_acc,
                                force * np.cos(phi) * np.sin(chi) - lever * chi_acc,
                                force * np.cos(phi) * np.cos(chi)
                                + lever * (phi_rate ** 2 + chi_rate ** 2)])
        body += rng.normal(0.0, sen.imu_bias_sigma, 3) \
            + sen.imu_noise * rng.standard_normal(body.shape)
        values = np.column_stack([np.clip(body, -sen.imu_range, sen.imu_range),
                                  -chi_rate, phi_rate, np.zeros(len(times))])
        log = T0_NS + np.round(times * 1e9).astype(np.int64)
        streams[IMU_TOPIC] = [log, log.copy(), values, IMU_FRAME]
    if 'gnss' in sen.topics:
        times, idx = _sample_times(t, sen.gnss_rate, 0.0)
        heading = math.radians(sen.track_heading)
        along, up = _sample(series['vx'], t, times, idx), _sample(series['vz'], t, times, idx)
        ground = np.column_stack([along * math.sin(heading) + sen.wind[0],
                                  along * math.cos(heading) + sen.wind[1], up])
        ground += sen.gnss_noise * rng.standard_normal(ground.shape)
        values = np.column_stack([ground, np.zeros((len(times), 3))])
        stamps = T0_NS + np.round((times + sen.gnss_latency) * 1e9).astype(np.int64)
        streams[GNSS_VELOCITY_TOPIC] = [stamps, stamps.copy(), values, ENU_FRAME]
    return streams


def _inject_faults(s: DropScenario, streams, truth, rng) -> Dict[str, str]:
    """Apply ``s.faults`` to the sensor streams in place; returns the ``faults`` metadata."""
    f, sen = s.faults, s.sensors
    t_f_ns = int(round(truth['t_inflation_end'] * 1e9))
    t_ls_ns = int(round(truth['t_line_stretch'] * 1e9))
    cells = [RISER_LOAD_PREFIX + c for c in sen.cells]
    done = {}

    def rel(seconds):
        return t_f_ns + int(round(seconds * 1e9))

    def drop_window(topic, start, duration):
        log, stamp, values, frame = streams[topic]
        keep = (log < rel(start)) | (log >= rel(start + duration))
        streams[topic] = [log[keep], stamp[keep], values[keep], frame]

    if f.cell_gap:
        for topic in cells:
            drop_window(topic, *f.cell_gap)
        done['cell_gap'] = (f'every cell silent for {f.cell_gap[1]:g} s '
                            f'from t_f{f.cell_gap[0]:+g} s')
    if f.airspeed_gap:
        drop_window(AIRSPEED_TOPIC, *f.airspeed_gap)
        start, duration = f.airspeed_gap
        done['airspeed_gap'] = f'{AIRSPEED_TOPIC} silent for {duration:g} s from t_f{start:+g} s'
    spikes = []
    for topic, count, column, size in ((None, f.cell_spikes, 2, 8.0 * s.drop.weight),
                                       (AIRSPEED_TOPIC, f.airspeed_spikes, 0, 25.0)):
        for _ in range(count):
            name = topic or cells[int(rng.integers(len(cells)))]
            log, _, values, _ = streams[name]
            ok = np.flatnonzero((log > t_ls_ns - 200_000_000)
                                & (np.abs(log - t_f_ns) > 50_000_000))
            k = int(ok[int(rng.integers(len(ok)))])
            values[k, column] += size
            spikes.append(f'{name}@{log[k] * 1e-9:.4f}')
    if spikes:
        done['spikes'] = ' '.join(spikes)
    if f.dead_cell:
        topic = RISER_LOAD_PREFIX + f.dead_cell
        if topic not in streams:
            raise ValueError(
                f'dead_cell={f.dead_cell!r} is not one of the cells {", ".join(sen.cells)}')
        log, _, values, _ = streams[topic]
        dead = log >= rel(f.dead_cell_at)
        if dead.any():
            stuck = values[np.argmax(dead), 2] if f.dead_cell_value is None else f.dead_cell_value
            values[dead, 2] = stuck
        stuck = float(values[dead, 2][0]) if dead.any() else 0.0
        done['dead_cell'] = f'{topic} stuck at {stuck:.2f} N from t_f{f.dead_cell_at:+g} s'
    if f.airspeed_clock_jump:
        at, jump = f.airspeed_clock_jump
        log, stamp, _, _ = streams[AIRSPEED_TOPIC]
        stamp[log >= rel(at)] += int(round(jump * 1e9))
        done['airspeed_clock_jump'] = f'{AIRSPEED_TOPIC} stamps {jump:+g} s from t_f{at:+g} s on'
    return done


def _messages(streams) -> list:
    """Flatten the streams into (log_ns, stamp_ns, topic, values6, frame_id) in log-time order."""
    out = []
    for topic, (log, stamp, values, frame) in streams.items():
        out.extend((lg, st, topic, tuple(v), frame)
                   for lg, st, v in zip(log.tolist(), stamp.tolist(), values.tolist()))
    out.sort(key=lambda m: (m[0], m[2]))
    return out


def simulate_scenario(scenario: DropScenario, seed: int = 0) -> SimulatedDrop:
    """
    Simulate the drop of ``scenario``.

    :func:`decel_drag_ros.commands.simulate.simulate_drop` once the scenario is resolved (same
    seed, same recording).
    """
    seed = int(seed)
    rng = np.random.default_rng([seed, 0x5eed])
    flutter = _flutter(rng, scenario.flutter_amplitude)
    series, law = _integrate(scenario, flutter)
    truth = _truth(scenario, series, law)
    streams = _sensors(scenario, series, rng)
    faults = _inject_faults(scenario, streams, truth, np.random.default_rng([seed, 0xfa17]))
    topics = scenario.sensors.topics
    if 'airspeed' not in topics:
        del streams[AIRSPEED_TOPIC]
    if 'cells' not in topics:
        for cell in scenario.sensors.cells:
            del streams[RISER_LOAD_PREFIX + cell]
    streams.update(_field_sensors(scenario, series, np.random.default_rng([seed, 0x1a5])))
    messages = _messages(streams)
    series['t'] = series['t'] + T0_NS * 1e-9
    return SimulatedDrop(scenario, seed, truth, series, messages, faults)
