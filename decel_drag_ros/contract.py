"""
The input contract, one source for each rule.

Topic names, message types, the input sources and how a riser-load or IMU message becomes a
tension.

Names are relative to the node's namespace (at the root: ``/drop/airspeed``,
``/drop/riser_load/<cell>``, ``/drop/imu``, ``/drop/gnss/velocity``); recordings use the root
names. This module imports nothing but the standard library.
"""
import math
from typing import Optional

#: message types of the inputs
AIRSPEED_TYPE = 'geometry_msgs/msg/TwistStamped'
RISER_LOAD_TYPE = 'geometry_msgs/msg/WrenchStamped'
IMU_TYPE = 'sensor_msgs/msg/Imu'
#: the GNSS velocity (ground velocity, local ENU frame) is a twist like the airspeed
GNSS_VELOCITY_TYPE = AIRSPEED_TYPE
#: default input names, relative to the node's namespace
AIRSPEED_NAME = 'drop/airspeed'
RISER_LOAD_NAMESPACE = 'drop/riser_load'
IMU_NAME = 'drop/imu'
GNSS_VELOCITY_NAME = 'drop/gnss/velocity'
#: the inputs at the root namespace
AIRSPEED_TOPIC = '/' + AIRSPEED_NAME
RISER_LOAD_PREFIX = f'/{RISER_LOAD_NAMESPACE}/'
IMU_TOPIC = '/' + IMU_NAME
GNSS_VELOCITY_TOPIC = '/' + GNSS_VELOCITY_NAME
#: where the riser load comes from: load cells, or payload mass x |specific force| of an IMU
LOAD_SOURCES = ('cells', 'imu')
#: where the speed comes from: an airspeed sensor, or GNSS ground velocity less the wind
SPEED_SOURCES = ('airspeed', 'gnss')
#: the riser cell name the IMU-derived load is summed under
IMU_CELL = 'imu'


def tension(x: float, y: float, z: float) -> float:
    """
    Return a load cell's tension from its ``wrench.force``, N.

    The magnitude, negative when ``force.z`` is (a cell's noise around zero keeps its sign).
    """
    magnitude = math.sqrt(x * x + y * y + z * z)
    return -magnitude if z < 0.0 else magnitude


def recording_type(topic: str) -> Optional[str]:
    """
    Return the message type the contract requires for ``topic`` in a recording.

    Types and topics are root names; None for a topic outside the contract.
    """
    if topic == AIRSPEED_TOPIC or topic == GNSS_VELOCITY_TOPIC:
        return AIRSPEED_TYPE
    if topic.startswith(RISER_LOAD_PREFIX):
        return RISER_LOAD_TYPE
    if topic == IMU_TOPIC:
        return IMU_TYPE
    return None
