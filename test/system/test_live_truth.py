"""
Every bundled drop and the small campaign's judged drops through the live node against the truth.

One ``decel-drag-node`` per drop in a namespace of its own, with the drop's config (a campaign
drop: its parameters written as a params file), the drops played into them over DDS a few at a
time, and each node's ``/diagnostics`` estimate status, the first published and the final,
judged at the requirements of ``test_truth_paths`` with its measured misses as strict expected
failures (one table for the replay, the report and the live node).
"""
import os

import pytest

import ros_helpers
from conftest import BAGS, CONFIG
from decel_drag_ros.recording.bag import Recording
from decel_drag_ros.estimation.estimate_status import ESTIMATE_STATUS
from test_namespaces import NamespacedListener
from test_truth_paths import (CAMPAIGN_CASES, CASES, NAMES, inflation_truth, requirement_misses,
                              write_judged_drops)

pytestmark = pytest.mark.system

#: the recordings are played at half their rate, the drops of a wave together, a wave holding at
#: most WAVE_MESSAGES contract inputs (three riser-load drops, 3,600 msg/s in all): a node
#: starved of CPU that falls more than 2 s of stamps behind its input (StampOrder's max_lag,
#: 4 s of wall time at half rate) takes the topics out of order, and reports it
PLAY_RATE = 0.5
WAVE_MESSAGES = 37000
#: the node's input queues: 40 s at 500 Hz, so that a node lagging behind its player loses nothing
QUEUE_DEPTH = 20000
#: plays of a drop whose node was starved (see :func:`play_every_drop`)
REPLAYS = 2
#: suffix of an inputs status value: samples of that topic late for the stamp order
LATE = ' late for the order'
#: the estimate quantities of the status, as numbers
QUANTITIES = ('c_init', 'v_i', 'beta', 'delta_i', 'v_terminal', 't_line_stretch',
              't_inflation_end', 'b0', 'b1')


def input_counts(path):
    """{contract input topic: messages} of the recording at ``path``."""
    counts = Recording(path).message_counts()
    return {topic: n for topic, n in counts.items() if topic.startswith('/drop/')}


def waves(counts):
    """
    Return the drops in playing order.

    Grouped so that each group plays at most :data:`WAVE_MESSAGES` inputs (the largest first; a
    larger drop plays alone).
    """
    groups = []
    for name in sorted(counts, key=lambda n: -sum(counts[n].values())):
        size = sum(counts[name].values())
        group = next((g for g in groups if g[0] + size <= WAVE_MESSAGES), None)
        if group is None:
            groups.append([size, [name]])
        else:
            group[0] += size
            group[1].append(name)
    return [names for _, names in groups]


def estimate_values(status_values):
    """Return the numbers of an estimate status's values (None for an empty, unknown one)."""
    return {key: float(status_values[key]) if status_values[key] else None
            for key in QUANTITIES}


def statuses(listener, ns):
    """Values of every estimate status ``ns``'s node published, in arrival order."""
    with listener.lock:
        arrays = list(listener.by_namespace[ns]['diagnostics'])
    return [{kv.key: kv.value for kv in status.values}
            for array in arrays for status in array.status if status.name == ESTIMATE_STATUS]


def live_runs(drops, waves, tag):
    """
    Play ``drops`` into a node each; return what each node said, per drop name.

    ``drops``: name -> (recording path, the node's params file). Returns name -> {'first',
    'final': estimate values, 'counts', 'received', 'late', 'exit'}; each drop plays into a node
    of its own (namespace ``/truth_<pid>_<tag>_<i>``), the drops of each of ``waves`` (lists of
    names) at once.
    """
    counts = {name: input_counts(path) for name, (path, _) in drops.items()}
    spaces = {name: f'/truth_{os.getpid()}_{tag}_{i}' for i, name in enumerate(drops)}
    listener = NamespacedListener(list(spaces.values()))
    nodes = {name: ros_helpers.start('decel-drag-node', '--ros-args', '-r', f'__ns:={ns}',
                                     '--params-file', drops[name][1],
                                     '-p', f'input_queue_depth:={QUEUE_DEPTH}',
                                     '-p', f'input_order_window:={ros_helpers.ORDER_WINDOW}')
             for name, ns in spaces.items()}

    def inputs(name):
        return listener.ns_status(spaces[name], 'decel_drag: inputs') or {}

    def all_received(name):
        values = inputs(name)
        return all(values.get(f'{spaces[name]}{t} received') == str(n)
                   for t, n in counts[name].items())
    found = {}
    try:
        for name, ns in spaces.items():
            assert listener.wait_for(lambda: inputs(name), 60.0), \
                f'the node of {name} published no {ns}/diagnostics'
        for wave in waves:
            players = {name: ros_helpers.start('decel-drag', 'play', drops[name][0],
                                               '--namespace', spaces[name], '--rate', PLAY_RATE,
                                               '--topics', *counts[name])
                       for name in wave}
            for name, player in players.items():
                _, err = player.communicate(timeout=90)
                assert player.returncode == 0, f'{name}: {err}'
            for name in wave:
                listener.wait_for(lambda: all_received(name), 30.0)
        for name, ns in spaces.items():
            estimates = [estimate_values(values) for values in statuses(listener, ns)
                         if values['estimate_stamp']]
            values = inputs(name)
            found[name] = {
                'first': estimates[0] if estimates else None,
                'final': estimates[-1] if estimates else None,
                'counts': counts[name],
                'received': {t: int(values.get(f'{ns}{t} received', -1)) for t in counts[name]},
                'late': {key: int(value) for key, value in values.items()
                         if key.endswith(LATE)}}
    finally:
        stopped = {name: ros_helpers.stop(node) for name, node in nodes.items()}
        listener.close()
    for name, (returncode, _, err) in stopped.items():
        found[name]['exit'] = returncode, err
    return found


def play_every_drop(drops, tag):
    """
    :func:`live_runs` of every one of ``drops`` in :func:`waves`.

    A drop whose node reports samples late for the order (starved of CPU, it then says its estimate
    may differ from a replay of the same data) is played again, alone, up to :data:`REPLAYS` times.
    """
    counts = {name: input_counts(path) for name, (path, _) in drops.items()}
    found = live_runs(drops, waves(counts), tag)
    for attempt in range(REPLAYS):
        starved = [name for name in drops if found[name]['late']]
        if not starved:
            break
        print(f'played again, alone (samples late for the order): {", ".join(starved)}')
        found.update(live_runs({name: drops[name] for name in starved},
                               [[name] for name in starved], f'{tag}{attempt}'))
    return found


@pytest.fixture(scope='module')
def live_estimates():
    """:func:`play_every_drop` of every bundled drop, each with its config."""
    return play_every_drop({name: (BAGS / f'{name}.mcap', CONFIG / f'{name}.yaml')
                            for name in NAMES}, 'bags')


@pytest.fixture(scope='module')
def campaign_live_estimates(tmp_path_factory):
    """:func:`play_every_drop` of the small campaign's judged drops: (recordings, estimates)."""
    drops = write_judged_drops(tmp_path_factory.mktemp('judged'))
    return ({drop: path for drop, (path, _) in drops.items()},
            play_every_drop(drops, 'campaign'))


def assert_live_truth(live, recording, which):
    """
    Assert the node's ``which`` estimate meets the recording's truth at the requirements.

    Every input received, in the recording's order (else the node was starved).
    """
    assert live['received'] == live['counts']
    assert not live['late'], 'the node was starved of CPU: samples late for the order'
    returncode, err = live['exit']
    assert returncode == 0 and 'Traceback' not in err, err
    values = live[which]
    assert values is not None, 'no estimate published'
    assert not requirement_misses(values, Recording(recording).truth(), values['v_terminal'],
                                  inflation_truth(recording))


@pytest.mark.parametrize('name, which', CASES)
def test_live_estimate_meets_the_stored_truth(live_estimates, name, which):
    """The node's first published and final ``/diagnostics`` estimate of each bundled drop."""
    assert_live_truth(live_estimates[name], BAGS / f'{name}.mcap', which)


@pytest.mark.parametrize('drop, which', CAMPAIGN_CASES)
def test_live_estimate_of_campaign_drops_meets_the_stored_truth(campaign_live_estimates,
                                                                drop, which):
    """The same for the small campaign's judged drops, each with its own parameters."""
    paths, found = campaign_live_estimates
    assert_live_truth(found[drop], paths[drop], which)
