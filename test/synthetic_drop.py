"""
A small drop recording in the recording contract, for the node / replay / play tests.

The motion is the paper's own model, integrated here independently of the package's physics
(explicit Euler at 1 kHz): a payload falling freely until line stretch, the t^6 inflation of
Eqs. 17-19, then the post-inflation law of Eq. 20 (C_init, beta). Riser cells at 500 Hz share
the total load F_r = W cos(theta) - m a equally (in ``force.z``); the airspeed at 50 Hz is the
exact relative velocity. No noise: the tests here check plumbing, not estimation accuracy.
"""
import math
from pathlib import Path

from decel_drag_ros.recording.bag import RecordingWriter
from decel_drag_ros.recording.cdr import encode_stamped6
from decel_drag_ros.drop import STANDARD_GRAVITY, DropParameters

DROP = DropParameters(payload_mass=45.4, canopy_area=9.6, canopy_diameter=3.5,
                      chute_air_volume=3.0, cd_steady=0.8, air_density=1.1868)
#: the truth of the synthetic motion
T0, T_LINE_STRETCH, FILL_TIME, C_INIT, BETA = 100.0, 100.3, 0.5, 2.0, 3.0
CELLS = ('r0', 'r1', 'r2', 'r3')


def motion(duration=4.0, dt=1e-3, v0=45.0, theta0=1.2):
    """(t, V, theta, riser_load) lists at ``dt`` from T0 (s, m/s, rad, N)."""
    m, w, rho, s = DROP.payload_mass, DROP.weight, DROP.air_density, DROP.canopy_area
    b0, b_end = 0.3, C_INIT * s
    t, v, theta = T0, v0, theta0
    out = []
    v_i = None
    while t < T0 + duration:
        tau = t - T_LINE_STRETCH
        if tau < 0:
            area_c = b0 * 0.2
        elif tau < FILL_TIME:
            area_c = b0 + (b_end - b0) * (tau / FILL_TIME) ** 6
        else:
            v_i = v_i or v
            area_c = s * C_INIT * (v / v_i) ** (BETA - 2.0)
        drag = 0.5 * rho * area_c * v * v
        added = rho * DROP.chute_air_volume if v_i else 0.0
        a = (w * math.cos(theta) - drag) / (m + added)
        load = w * math.cos(theta) - m * a if tau >= 0 else 0.0
        out.append((t, v, theta, load))
        v += a * dt
        theta += -STANDARD_GRAVITY * math.sin(theta) / v * dt
        t += dt
    return out


def write_recording(path, cells=CELLS, duration=4.0, drop_metadata=True, airspeed_type=None,
                    riser_type=None, extra_topics=(), chunk_size=1 << 16):
    """Write the synthetic drop to ``path``; returns {topic: message count}."""
    samples = motion(duration)
    airspeed_type = airspeed_type or 'geometry_msgs/msg/TwistStamped'
    riser_type = riser_type or 'geometry_msgs/msg/WrenchStamped'
    counts = {}
    with RecordingWriter(path, chunk_size=chunk_size) as writer:
        writer.add_channel('/drop/airspeed', airspeed_type)
        for cell in cells:
            writer.add_channel(f'/drop/riser_load/{cell}', riser_type)
        for topic, msgtype in extra_topics:
            writer.add_channel(topic, msgtype)
        if drop_metadata:
            writer.add_metadata('drop', DROP.to_metadata())
        for i, (t, v, theta, load) in enumerate(samples):
            ns = int(round(t * 1e9))
            if i % 2 == 0:
                for cell in cells:
                    topic = f'/drop/riser_load/{cell}'
                    writer.write(topic, ns, encode_stamped6(
                        ns, 'payload', (0.0, 0.0, load / len(cells), 0, 0, 0)))
                    counts[topic] = counts.get(topic, 0) + 1
            if i % 20 == 0:
                velocity = (v * math.sin(theta), 0.0, -v * math.cos(theta), 0.0, 0.0, 0.0)
                writer.write('/drop/airspeed', ns, encode_stamped6(ns, 'drop_level', velocity))
                counts['/drop/airspeed'] = counts.get('/drop/airspeed', 0) + 1
    return counts


def write_params_file(path, drop=DROP, **extra):
    """
    Return a ROS 2 parameters file for the ``decel_drag`` node holding ``drop``.

    (plus ``extra``).
    """
    import yaml
    values = {k: float(v) for k, v in drop.to_metadata().items()}
    values.update(extra)
    Path(path).write_text(yaml.safe_dump({'decel_drag': {'ros__parameters': values}}))
    return path


def bundled_or_synthetic(tmp_path, name='half_scale_cross'):
    """
    (bag, params file).

    The bundled ``bags/<name>.mcap`` and ``config/<name>.yaml`` when they exist, else the synthetic
    drop written into ``tmp_path``.
    """
    from conftest import BAGS, CONFIG
    bag, params = BAGS / f'{name}.mcap', CONFIG / f'{name}.yaml'
    if bag.exists() and params.exists():
        return bag, params
    bag = tmp_path / 'synthetic.mcap'
    write_recording(bag)
    return bag, write_params_file(tmp_path / 'synthetic.yaml')


def chunk_spans(path):
    """(start, end) byte offsets of the MCAP chunk records of ``path``, in file order."""
    import struct
    data = Path(path).read_bytes()
    spans, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, pos)
        if opcode == 0x0F:   # data end
            break
        if opcode == 0x06:
            spans.append((pos, pos + 9 + length))
        pos += 9 + length
    return spans


#: the faults of :func:`write_faulty_recording`: (topic, what the diagnostics must name)
FAULTS = (('/drop/airspeed', 'non-finite / zero / upward airspeed, zero stamp, 1 s gap'),
          ('/drop/riser_load/r0', 'absurd and strongly negative loads'),
          ('/drop/riser_load/r1', 'single-sample spike'),
          ('/drop/riser_load/r2', 'duplicate and out-of-order stamps'),
          ('/drop/riser_load/r3', 'dead cell stuck at a constant'),
          ('/drop/riser_load/r9', 'a riser topic that never publishes'))


def write_faulty_recording(path, duration=4.0):
    """
    Write the synthetic drop with every injected fault, then the clean drop again.

    The clean drop comes again with the stamps jumping back to the start (log times keep
    increasing, as in a looped replay).

    Returns {topic: message count}.
    """
    samples = motion(duration)
    weight = DROP.weight
    counts = {}
    with RecordingWriter(path, chunk_size=1 << 16) as writer:
        writer.add_channel('/drop/airspeed', 'geometry_msgs/msg/TwistStamped')
        for cell in CELLS + ('r9',):
            writer.add_channel(f'/drop/riser_load/{cell}', 'geometry_msgs/msg/WrenchStamped')
        writer.add_metadata('drop', DROP.to_metadata())

        def put(topic, log_ns, stamp_ns, values, frame):
            writer.write(topic, log_ns, encode_stamped6(stamp_ns, frame, values))
            counts[topic] = counts.get(topic, 0) + 1

        for lap in (0, 1):
            offset = lap * int(round((duration + 0.5) * 1e9))
            for i, (t, v, theta, load) in enumerate(samples):
                ns = int(round(t * 1e9))
                log = ns + offset
                if lap == 0 and 101.5 <= t < 101.6:      # a 100 ms gap on every topic
                    continue
                if i % 2 == 0:
                    for cell in CELLS:
                        share = load / len(CELLS)
                        if lap == 0 and t < T_LINE_STRETCH:
                            # small negative cell noise: kept
                            share = -0.5 if i % 4 == 0 else share
                        if lap == 0:
                            if cell == 'r0' and i in (1200, 1210):
                                share = 1e8 if i == 1200 else -2.0 * weight
                            if cell == 'r1' and i == 1600:
                                share *= 6.0
                            if cell == 'r3' and t > 102.5:
                                share = 123.0
                        stamp = ns
                        if lap == 0 and cell == 'r2' and i == 1400:
                            stamp = ns - 4_000_000                  # out of order
                        put(f'/drop/riser_load/{cell}', log, stamp,
                            (0.0, 0.0, share, 0, 0, 0), 'payload')
                        if lap == 0 and cell == 'r2' and i == 1300:
                            put(f'/drop/riser_load/{cell}', log, stamp,
                                (0.0, 0.0, share, 0, 0, 0), 'payload')
                if i % 20 == 0:
                    if lap == 0 and 102.0 <= t < 103.0:     # airspeed silent for 1 s
                        continue
                    vx, vz = v * math.sin(theta), -v * math.cos(theta)
                    stamp = ns
                    if lap == 0:
                        vx = {1100: math.nan, 1140: math.inf, 1180: 0.0}.get(i, vx)
                        vz = {1180: 0.0, 1220: abs(vz)}.get(i, vz)
                        stamp = 0 if i == 1260 else ns
                    put('/drop/airspeed', log, stamp, (vx, 0.0, vz, 0.0, 0.0, 0.0), 'drop_level')
    return counts
