"""
``decel-drag-node --lifecycle``.

A managed node over real DDS, driven through its ``change_state`` service as a lifecycle manager
drives it.
"""
import time

import pytest

import ros_helpers
from conftest import CONFIG

pytestmark = pytest.mark.system

NAME = 'half_scale_c9'


class Manager(ros_helpers.Listener):
    """The test's listener with the lifecycle services of ``/decel_drag``."""

    def __init__(self, domain):
        super().__init__(domain)
        from lifecycle_msgs.srv import ChangeState, GetState
        self.change = self.node.create_client(ChangeState, '/decel_drag/change_state')
        self.get = self.node.create_client(GetState, '/decel_drag/get_state')

    def _call(self, client, request, timeout=10.0, tries=1):
        """
        Return the response to ``request``.

        An idempotent request is sent up to ``tries`` times (a response can be lost while the
        service's writer has not yet discovered a client that has just discovered the service).
        """
        assert client.wait_for_service(timeout_sec=20.0), client.srv_name
        for _ in range(tries):
            future = client.call_async(request)
            deadline = time.monotonic() + timeout
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.02)
            if future.done():
                return future.result()
            client.remove_pending_request(future)
        raise AssertionError(f'{client.srv_name}: no response')

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState
        return self._call(self.get, GetState.Request(), timeout=5.0, tries=4).current_state.label

    def transition(self, label: str) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        ids = {'configure': Transition.TRANSITION_CONFIGURE,
               'activate': Transition.TRANSITION_ACTIVATE,
               'deactivate': Transition.TRANSITION_DEACTIVATE,
               'cleanup': Transition.TRANSITION_CLEANUP}
        request = ChangeState.Request()
        request.transition.id = ids[label]
        goal = {'configure': 'inactive', 'activate': 'active', 'deactivate': 'inactive',
                'cleanup': 'unconfigured'}[label]
        assert self.change.wait_for_service(timeout_sec=20.0)
        for _ in range(3):
            before = self.state()
            future = self.change.call_async(request)
            deadline = time.monotonic() + 5.0
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.02)
            if future.done():
                return future.result().success
            self.change.remove_pending_request(future)
            # the response was lost (see _call): the state says whether the transition ran
            now = self.state()
            if now != before:
                return now == goal
        raise AssertionError(f'{self.change.srv_name}: no response')

    def subscribers(self) -> int:
        return self.node.count_subscribers('/drop/airspeed')


@pytest.fixture
def domain():
    return ros_helpers.quiet_domain()


def test_managed_node_runs_only_when_active(domain):
    manager = Manager(domain)
    node = ros_helpers.start('decel-drag-node', '--lifecycle', '--ros-args', '--params-file',
                             CONFIG / f'{NAME}.yaml', domain=domain)
    try:
        assert manager.state() == 'unconfigured'
        time.sleep(1.0)
        assert manager.subscribers() == 0 and not manager.messages['diagnostics']
        assert manager.transition('configure') and manager.state() == 'inactive'
        assert manager.subscribers() == 0
        assert manager.transition('activate') and manager.state() == 'active'
        assert manager.wait_for(lambda: manager.subscribers() == 1, 10.0)
        assert manager.wait_for(lambda: manager.status('decel_drag: inputs'), 10.0)
        assert manager.transition('deactivate') and manager.state() == 'inactive'
        assert manager.wait_for(lambda: manager.subscribers() == 0, 10.0)
        with manager.lock:
            manager.messages['diagnostics'].clear()
        time.sleep(1.5)   # (the diagnostics timer's period is 1 s)
        assert not manager.messages['diagnostics']
        assert manager.transition('cleanup') and manager.state() == 'unconfigured'
    finally:
        returncode, _, err = ros_helpers.stop(node)
        manager.close()
    assert returncode == 0, err
    assert 'Traceback' not in err


def test_a_bad_configuration_fails_the_transition_with_its_reason(domain):
    manager = Manager(domain)
    node = ros_helpers.start('decel-drag-node', '--lifecycle', domain=domain)
    try:
        assert manager.state() == 'unconfigured'
        assert not manager.transition('configure')
        assert manager.state() == 'unconfigured'
    finally:
        returncode, _, err = ros_helpers.stop(node)
        manager.close()
    assert returncode == 0, err
    assert 'configure failed: missing parameter payload_mass' in err and 'Traceback' not in err
