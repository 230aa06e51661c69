"""
No absurd output.

Drag and forecast values beyond a physical bound are withheld, counted and named in the inputs
diagnostics (``ros_messages.TelemetryPipeline``, shared by node and replay).
"""
import math

import numpy as np
import pytest

from conftest import BAGS
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.bench.bench_offline import looped_recording
from decel_drag_ros.bench.bench_publisher import load_input_stream
from decel_drag_ros.recording.cdr import decode_stamped6
from decel_drag_ros.events import ERROR, FORECAST_COLUMNS, DragOutput, ForecastOutput
from decel_drag_ros.ros.parameters import resolve
from decel_drag_ros.commands.replay import replay_recording
from decel_drag_ros.ros.ros_messages import (BOUND_COUNT_KEY, BOUND_KEY, DIAGNOSTICS_TOPIC,
                                             DRAG_TOPIC, INPUTS_STATUS, OUTPUT_LOAD_FACTOR,
                                             TelemetryPipeline)
from synthetic_drop import DROP, write_recording

pytestmark = pytest.mark.unit


def _bag(tmp_path):
    bag = BAGS / 'half_scale_c9.mcap'
    if not bag.exists():
        bag = tmp_path / 'synthetic.mcap'
        write_recording(bag)
    return bag


def test_a_second_drop_in_one_recording_never_publishes_a_drag_above_the_bound(tmp_path):
    """
    Two passes of a drop, the second's stamps continuing the first's.

    A drag law carried over from the first drop, applied at the second's release speed, gives drag
    70 times the opening-shock load; no published drag may exceed 3 x the largest measured riser
    load.
    """
    bag = _bag(tmp_path)
    looped = tmp_path / 'two_drops.mcap'
    looped_recording(load_input_stream(bag), 2, looped, Recording(bag).metadata['drop'])
    out = tmp_path / 'outputs.mcap'
    result = replay_recording(looped, output=out)
    weight = result.drop.weight
    measured = result.measured_load[np.isfinite(result.measured_load)]
    bound = OUTPUT_LOAD_FACTOR * max(float(measured.max()), weight)
    drags, withheld_named = [], []
    from rclpy.serialization import deserialize_message
    from diagnostic_msgs.msg import DiagnosticArray
    for message in Recording(out).messages([DRAG_TOPIC, DIAGNOSTICS_TOPIC]):
        if message.topic == DRAG_TOPIC:
            _, _, fx, fy, fz, _, _, _ = decode_stamped6(message.data)
            drags.append(math.sqrt(fx * fx + fy * fy + fz * fz))
        else:
            for status in deserialize_message(bytes(message.data), DiagnosticArray).status:
                if status.name == INPUTS_STATUS and 'above the physical bound' in status.message:
                    withheld_named.append(status.level[0])
    assert len(drags) > 100
    assert max(drags) <= bound * (1 + 1e-9), (max(drags), bound)
    inputs = next(s for s in result.diagnostics.statuses if s.name == INPUTS_STATUS).values
    assert BOUND_KEY in inputs and BOUND_COUNT_KEY in inputs
    if int(inputs[BOUND_COUNT_KEY]):   # something was withheld: an ERROR said so when it was
        assert withheld_named and set(withheld_named) == {ERROR}


@pytest.fixture
def pipeline():
    settings = resolve({k: float(v) for k, v in DROP.to_metadata().items()})
    return TelemetryPipeline(settings, build_messages=False)


def test_absurd_drag_and_forecast_are_withheld_counted_and_named(pipeline):
    weight = DROP.weight
    pipeline._observe(1.0, 1000.0, 40.0)   # a measured total riser load of 1 kN
    bound, basis = pipeline.output_bound()
    assert bound == pytest.approx(OUTPUT_LOAD_FACTOR * max(1000.0, weight))
    assert 'largest measured riser load' in basis
    good = DragOutput(2.0, -0.9 * bound, 0.0, 0.0)
    absurd = DragOutput(2.02, 0.0, 0.0, 1.7e12)
    points = np.zeros((3, len(FORECAST_COLUMNS)))
    points[:, 0] = [2.0, 2.02, 2.04]
    points[:, 1] = 30.0
    points[:, 2] = [500.0, 400.0, 300.0]
    points[:, 3] = [600.0, 5 * bound, 400.0]   # one absurd drag in the forecast
    forecast = ForecastOutput(2.0, points, np.zeros(3))
    out = pipeline._convert([good, absurd, forecast])
    assert [topic for topic, _ in out] == [DRAG_TOPIC]
    assert out[0][1] is good
    diagnostics = pipeline.diagnostics(2.1)
    status = next(s for s in diagnostics[0][1].statuses if s.name == INPUTS_STATUS)
    assert status.level == ERROR
    assert '2 output(s) above the physical bound withheld' in status.message
    assert '1.7e+12 N' in status.message and 'drag' in status.message
    assert status.values[BOUND_COUNT_KEY] == '2'
    # named once: the next diagnostics keep the count but no longer the ERROR
    status = next(s for s in pipeline.diagnostics(2.7)[0][1].statuses if s.name == INPUTS_STATUS)
    assert status.values[BOUND_COUNT_KEY] == '2' and 'physical bound' not in status.message


def test_the_bound_is_at_most_the_drag_at_max_airspeed_with_ten_canopy_areas(pipeline):
    pipeline._observe(1.0, 1e9, 40.0)   # an absurd measured load does not lift the bound
    bound, basis = pipeline.output_bound()
    max_airspeed = pipeline.settings.config.max_airspeed
    assert bound == pytest.approx(0.5 * DROP.air_density * 10 * DROP.canopy_area
                                  * max_airspeed ** 2)
    assert 'max_airspeed' in basis
    # before any load is measured, the bound is a few times the weight
    fresh = TelemetryPipeline(pipeline.settings, build_messages=False)
    assert fresh.output_bound()[0] == pytest.approx(OUTPUT_LOAD_FACTOR * DROP.weight)
