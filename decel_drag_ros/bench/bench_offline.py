"""
Offline part of ``decel-drag bench`` (no DDS, no rclpy): replay, MCAP and forecast timings.

- :func:`replay_seconds` against :func:`raw_mcap_seconds`: ``replay`` (read, decode, estimate,
  forecast; outputs discarded) of a recording versus a bare ``mcap`` iteration of the same file.
- :func:`looped_recording`: a drop's inputs repeated ``copies`` times, every pass shifted forward
  by the drop's length (the estimator resets on backward time only), for the replay scaling.
- :func:`scaling_exponent`: slope of the log-log least-squares fit of time against length.
- :func:`forecast_seconds`: one forecast with the project's integrator (Eqs. 19-20) and with
  scipy's ``solve_ivp`` at rtol 1e-9 from the same state, and their largest relative difference.

Times are the best of ``repeat`` runs of this process's CPU time (``time.process_time``), s:
the work timed here is single-threaded and CPU-bound (the files sit in the page cache), so this
equals the wall time on an idle machine, while the other processes of a shared one do not count.
"""
import math
import time
from typing import Callable, List, Sequence, Tuple

import numpy as np

from ..recording.bag import RecordingWriter
from .bench_publisher import InputStream
from ..recording.cdr import encode_stamped6


def best_seconds(fns: Sequence[Callable[[], object]], repeat: int) -> List[float]:
    """
    Best CPU time (s) of each of ``fns`` in this process over ``repeat`` rounds (at least one).

    Each round calls every function once, in turn, so that a measured function and its limit
    are sampled over the same stretch of time and so see the same conditions.
    """
    best = [math.inf] * len(fns)
    for _ in range(max(int(repeat), 1)):
        for i, fn in enumerate(fns):
            start = time.process_time()
            fn()
            best[i] = min(best[i], time.process_time() - start)
    return best


def raw_mcap_messages(path) -> int:
    """Iterate every message of an MCAP file with the bare ``mcap`` reader; returns the count."""
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        return sum(1 for _ in make_reader(f).iter_messages())


def replay_messages(path) -> int:
    """Replay ``path`` through the node's pipeline (outputs discarded); returns the inputs read."""
    from ..commands.replay import replay_recording
    return int(replay_recording(path).summary['messages_in'])


def looped_recording(stream: InputStream, copies: int, path, drop_metadata: dict) -> int:
    """
    Write ``copies`` passes of ``stream`` into the MCAP recording ``path``.

    Returns its message count.

    Pass ``j`` has its log times and ``header.stamp`` s shifted by ``j * stream.period_ns``, so
    time only moves forward; the ``drop`` metadata is copied so that the replay configures itself.
    """
    if copies < 1:
        raise ValueError(f'copies={copies} must be at least 1')
    with RecordingWriter(path) as writer:
        for topic, msgtype in stream.topics:
            writer.add_channel(topic, msgtype)
        names = [topic for topic, _ in stream.topics]
        for j in range(copies):
            shift = j * stream.period_ns
            for topic_index, offset_ns, stamp_ns, frame_id, values in stream.entries:
                writer.write(names[topic_index], stream.log_start_ns + offset_ns + shift,
                             encode_stamped6(stamp_ns + shift, frame_id, values))
        writer.add_metadata('drop', drop_metadata)
    return copies * len(stream.entries)


def scaling_exponent(lengths: Sequence[float], seconds: Sequence[float]) -> float:
    """
    Slope p of the least-squares fit log(seconds) = p log(length) + c (1 = linear).

    Raises
    ------
    ValueError
        Fewer than two distinct lengths, or a non-positive length or time.

    """
    x, y = np.asarray(lengths, dtype=float), np.asarray(seconds, dtype=float)
    if len(set(x.tolist())) < 2 or not (np.all(x > 0) and np.all(y > 0)):
        raise ValueError(f'scaling needs >= 2 distinct positive lengths and positive times, '
                         f'got lengths {x.tolist()} and seconds {y.tolist()}')
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def forecast_seconds(drop, c_init: float, v_i: float, beta: float, t0: float, v0: float,
                     theta0: float, horizon: float, repeat: int) -> Tuple[float, float, float]:
    """
    Time one ``horizon``-s forecast (Eqs. 19-20), fast and reference, from the same state.

    The fast one is ``forecast.forecast``, the reference ``forecast.forecast_reference`` (scipy
    solve_ivp, rtol 1e-9). Both run to the horizon (``stop_fraction=None``) on the same output
    grid; ``repeat`` rounds of :func:`best_seconds`.

    Returns
    -------
    (fast_s, reference_s, max_rel_error)
        Best times, s, and the largest relative difference of V and of F_r over the grid.

    """
    from ..physics.forecast import forecast, forecast_reference
    args = (drop, c_init, v_i, beta, t0, v0, theta0)
    options = dict(horizon=horizon, stop_fraction=None)
    fast, reference = forecast(*args, **options), forecast_reference(*args, **options)
    n = min(len(fast.t), len(reference.t))
    if n == 0:
        raise ValueError('the forecast produced no points')
    error = max(float(np.max(np.abs(fast.speed[:n] / reference.speed[:n] - 1.0))),
                float(np.max(np.abs(fast.riser_load[:n] / reference.riser_load[:n] - 1.0))))
    fast_s, reference_s = best_seconds([lambda: forecast(*args, **options),
                                        lambda: forecast_reference(*args, **options)], repeat)
    return fast_s, reference_s, error
