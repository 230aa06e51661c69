"""
Fixed-layout CDR codecs for the contract's message types, without a dynamic decoder.

``geometry_msgs/msg/TwistStamped`` and ``geometry_msgs/msg/WrenchStamped`` share one layout:
a 4-byte encapsulation header, ``std_msgs/Header`` (int32 sec, uint32 nanosec, string frame_id),
padding to 8 bytes, six float64. ``rosgraph_msgs/msg/Clock`` is one ``builtin_interfaces/Time``.
The node's large outputs, ``std_msgs/msg/Float64MultiArray`` and ``nav_msgs/msg/Path``, are
encoded here too (:func:`encode_float64_array`, :func:`encode_path`), with NumPy for their
arrays: building thousands of message objects per forecast would stall the input callback.
Decoding one message with :func:`decode_stamped6` costs about a microsecond, an order of
magnitude less than a generic deserializer; both node (``raw=True`` subscriptions) and replay
use it, so they see identical numbers.
"""
import struct

import numpy as np

_LE_HDR = struct.Struct('<iII')
_BE_HDR = struct.Struct('>iII')
_LE_6D = struct.Struct('<6d')
_BE_6D = struct.Struct('>6d')
_LE_CLOCK = struct.Struct('<iI')
CDR_LE_HEADER = b'\x00\x01\x00\x00'


class CdrError(ValueError):
    """A message whose bytes do not fit the expected fixed CDR layout."""


def decode_stamped6(raw):
    """
    Decode a TwistStamped / WrenchStamped CDR buffer.

    Parameters
    ----------
    raw : bytes or memoryview
        Serialized message, encapsulation header included.

    Returns
    -------
    tuple
        ``(stamp_s, frame_id, x0, x1, x2, x3, x4, x5)``: stamp in s, the header's frame_id,
        then ``linear.xyz, angular.xyz`` (Twist) or ``force.xyz, torque.xyz`` (Wrench).

    Raises
    ------
    CdrError
        When the buffer is too short or its string length is inconsistent.

    """
    try:   # (inline: the node and the replay decode every input message here)
        little = raw[1] & 1
        sec, nsec, n = (_LE_HDR if little else _BE_HDR).unpack_from(raw, 4)
        end = 16 + n
        values = (_LE_6D if little else _BE_6D).unpack_from(raw, 4 + ((end - 4 + 7) & ~7))
        frame_id = bytes(raw[16:end - 1]).decode('utf-8', 'replace') if n > 1 else ''
    except (struct.error, IndexError) as exc:
        raise CdrError(f'not a Stamped 6-vector CDR message ({len(raw)} bytes): {exc}') from None
    return (sec + nsec * 1e-9, frame_id) + values


def _decode_stamped(raw, little_struct, big_struct, offset: int, what: str, size: int = 0):
    """
    Return ``(stamp_s, frame_id, *values)`` of a CDR ``std_msgs/Header`` and float64 fields.

    ``values`` are unpacked by the struct for the buffer's byte order, ``offset`` bytes into
    the fields (8-aligned after the header), which take at least ``size`` bytes.

    Raises
    ------
    CdrError
        Naming ``what`` the buffer is not.

    """
    try:
        little = raw[1] & 1
        sec, nsec, n = (_LE_HDR if little else _BE_HDR).unpack_from(raw, 4)
        end = 16 + n
        body = 4 + ((end - 4 + 7) & ~7)
        if len(raw) < body + size:
            raise struct.error(f'needs {body + size} bytes')
        values = (little_struct if little else big_struct).unpack_from(raw, body + offset)
        frame_id = bytes(raw[16:end - 1]).decode('utf-8', 'replace') if n > 1 else ''
    except (struct.error, IndexError) as exc:
        raise CdrError(f'not {what} CDR message ({len(raw)} bytes): {exc}') from None
    return (sec + nsec * 1e-9, frame_id) + values


def encode_stamped6(stamp_ns: int, frame_id: str, values) -> bytes:
    """
    Encode a TwistStamped / WrenchStamped (little-endian CDR).

    Parameters
    ----------
    stamp_ns : int
        ``header.stamp`` in integer nanoseconds.
    frame_id : str
        ``header.frame_id``.
    values : sequence of 6 float
        ``linear.xyz, angular.xyz`` or ``force.xyz, torque.xyz``.

    """
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    name = frame_id.encode('utf-8') + b'\x00'
    head = CDR_LE_HEADER + _LE_HDR.pack(sec, nsec, len(name)) + name
    pad = b'\x00' * ((-(len(head) - 4)) % 8)
    return head + pad + _LE_6D.pack(*values)


#: ``sensor_msgs/msg/Imu`` after its header: orientation (4), its covariance (9), angular
#: velocity (3), its covariance (9), linear acceleration (3), its covariance (9): float64 each
_IMU_DOUBLES = 37
#: index of ``linear_acceleration.x`` among them
_IMU_ACCELERATION = 25
_LE_3D = struct.Struct('<3d')
_BE_3D = struct.Struct('>3d')


def decode_imu(raw):
    """
    Decode the stamp and specific force of a ``sensor_msgs/msg/Imu`` CDR buffer.

    Parameters
    ----------
    raw : bytes or memoryview
        Serialized message, encapsulation header included.

    Returns
    -------
    tuple
        ``(stamp_s, frame_id, ax, ay, az)``: stamp in s, the header's frame_id, and
        ``linear_acceleration`` (the specific force in the IMU's frame, m/s^2).

    Raises
    ------
    CdrError
        When the buffer is too short or its string length is inconsistent.

    """
    return _decode_stamped(raw, _LE_3D, _BE_3D, 8 * _IMU_ACCELERATION, 'an Imu',
                           size=8 * _IMU_DOUBLES)


def encode_imu(stamp_ns: int, frame_id: str, acceleration, orientation=(0.0, 0.0, 0.0, 1.0),
               angular_velocity=(0.0, 0.0, 0.0)) -> bytes:
    """
    Encode a ``sensor_msgs/msg/Imu`` (little-endian CDR).

    Covariances are zero except ``orientation_covariance[0] = -1`` when no orientation is given
    (REP 145: "no estimate").

    Parameters
    ----------
    stamp_ns : int
        ``header.stamp`` in integer nanoseconds.
    frame_id : str
        ``header.frame_id``.
    acceleration : sequence of 3 float
        ``linear_acceleration``, the specific force, m/s^2.
    orientation : sequence of 4 float, optional
        ``orientation`` quaternion (x, y, z, w).
    angular_velocity : sequence of 3 float, optional
        rad/s.

    """
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    name = frame_id.encode('utf-8') + b'\x00'
    head = CDR_LE_HEADER + _LE_HDR.pack(sec, nsec, len(name)) + name
    pad = b'\x00' * ((-(len(head) - 4)) % 8)
    orientation_covariance = [0.0] * 9
    if tuple(orientation) == (0.0, 0.0, 0.0, 1.0):
        orientation_covariance[0] = -1.0
    values = [*orientation, *orientation_covariance, *angular_velocity, *[0.0] * 9,
              *acceleration, *[0.0] * 9]
    return head + pad + struct.pack(f'<{_IMU_DOUBLES}d', *values)


def encode_clock(stamp_ns: int) -> bytes:
    """Encode a ``rosgraph_msgs/msg/Clock`` at ``stamp_ns`` (integer ns)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return CDR_LE_HEADER + _LE_CLOCK.pack(sec, nsec)


_LE_U32 = struct.Struct('<I')
_LE_2U32 = struct.Struct('<II')


def _string(text: str, offset: int) -> bytes:
    """Return a CDR string (uint32 length with NUL, bytes, NUL) 4-aligned at ``offset``."""
    name = text.encode('utf-8') + b'\x00'
    return b'\x00' * (-offset % 4) + _LE_U32.pack(len(name)) + name


def _stamp_parts(stamp_ns: int):
    return divmod(int(stamp_ns), 1_000_000_000)


def encode_float64_array(dims, data, data_offset: int = 0) -> bytes:
    """
    Encode a ``std_msgs/msg/Float64MultiArray`` (little-endian CDR).

    Parameters
    ----------
    dims : sequence of (str, int, int)
        ``layout.dim`` as ``(label, size, stride)``.
    data : array_like of float
        ``data``, flattened in C order.
    data_offset : int
        ``layout.data_offset``.

    """
    values = np.ascontiguousarray(data, dtype='<f8').ravel()
    out = bytearray(_LE_U32.pack(len(dims)))
    for label, size, stride in dims:
        out += _string(label, len(out))
        out += b'\x00' * (-len(out) % 4) + _LE_2U32.pack(int(size), int(stride))
    out += _LE_2U32.pack(int(data_offset), values.size)
    out += b'\x00' * (-len(out) % 8)
    return CDR_LE_HEADER + bytes(out) + values.tobytes()


def encode_path(stamp_ns: int, frame_id: str, pose_stamps_ns, poses) -> bytes:
    """
    Encode a ``nav_msgs/msg/Path`` whose poses share the path's frame (little-endian CDR).

    Parameters
    ----------
    stamp_ns : int
        The path's ``header.stamp``, integer ns.
    frame_id : str
        ``header.frame_id`` of the path and of every pose.
    pose_stamps_ns : array_like of int, shape (N,)
        Each pose's ``header.stamp``, integer ns.
    poses : array_like of float, shape (N, 7)
        Each pose's ``position.xyz`` (m) and ``orientation.xyzw``.

    """
    stamps = np.asarray(pose_stamps_ns, dtype=np.int64)
    values = np.asarray(poses, dtype='<f8').reshape(len(stamps), 7)
    sec, nsec = _stamp_parts(stamp_ns)
    out = bytearray(_LE_CLOCK.pack(sec, nsec))
    out += _string(frame_id, len(out))
    out += b'\x00' * (-len(out) % 4) + _LE_U32.pack(len(stamps))
    if not len(stamps):
        return CDR_LE_HEADER + bytes(out)
    name = frame_id.encode('utf-8') + b'\x00'
    if len(out) % 8:   # the first pose starts 4 bytes off the 8-byte grid the others are on
        first_sec, first_nsec = _stamp_parts(stamps[0])
        out += _LE_HDR.pack(first_sec, first_nsec, len(name)) + name
        out += b'\x00' * (-len(out) % 8) + values[0].tobytes()
        stamps, values = stamps[1:], values[1:]
    head = 12 + len(name)
    body = head + (-head % 8)
    layout = np.dtype({'names': ['sec', 'nsec', 'size', 'name', 'pose'],
                       'formats': ['<i4', '<u4', '<u4', f'S{len(name)}', ('<f8', 7)],
                       'offsets': [0, 4, 8, 12, body], 'itemsize': body + 56})
    items = np.zeros(len(stamps), dtype=layout)
    items['sec'], items['nsec'] = np.divmod(stamps, 1_000_000_000)
    items['size'] = len(name)
    items['name'] = name[:-1]
    items['pose'] = values
    return CDR_LE_HEADER + bytes(out) + items.tobytes()


def encode_joint_trajectory(stamp_ns: int, frame_id: str, joint_names, times_ns,
                            positions) -> bytes:
    """
    Encode a ``trajectory_msgs/msg/JointTrajectory`` whose points carry positions only.

    (little-endian CDR).

    Parameters
    ----------
    stamp_ns : int
        ``header.stamp``, integer ns: the time the points' ``time_from_start`` count from.
    frame_id : str
        ``header.frame_id``.
    joint_names : sequence of str
        ``joint_names``, one per column of ``positions``.
    times_ns : array_like of int, shape (N,)
        Each point's ``time_from_start``, integer ns (at least 0).
    positions : array_like of float, shape (N, J)
        Each point's ``positions``; ``velocities``, ``accelerations`` and ``effort`` are empty.

    """
    times = np.asarray(times_ns, dtype=np.int64)
    values = np.asarray(positions, dtype='<f8').reshape(len(times), len(joint_names))
    sec, nsec = _stamp_parts(stamp_ns)
    out = bytearray(_LE_CLOCK.pack(sec, nsec))
    out += _string(frame_id, len(out))
    out += b'\x00' * (-len(out) % 4) + _LE_U32.pack(len(joint_names))
    for name in joint_names:
        out += _string(name, len(out))
    out += b'\x00' * (-len(out) % 4) + _LE_U32.pack(len(times))
    if not len(times):
        return CDR_LE_HEADER + bytes(out)
    count = _LE_U32.pack(values.shape[1])
    tail = struct.Struct('<3IiI')   # empty velocities, accelerations, effort; time_from_start
    if len(out) % 8 == 0:   # the first point's doubles are padded onto the 8-byte grid
        first_sec, first_nsec = _stamp_parts(times[0])
        out += count + b'\x00' * 4 + values[0].tobytes()
        out += tail.pack(0, 0, 0, first_sec, first_nsec)
        times, values = times[1:], values[1:]
    return CDR_LE_HEADER + bytes(out) + _joint_trajectory_points(times, values)


def encode_joint_states(stamps_ns, frame_id: str, names, positions) -> list:
    """
    Encode one ``sensor_msgs/msg/JointState`` per row of ``positions``.

    (little-endian CDR), positions only.

    The messages share ``frame_id`` and ``names``, so they share one layout: a template row
    is copied N times and each row's stamp and positions written in place.

    Parameters
    ----------
    stamps_ns : array_like of int, shape (N,)
        Each message's ``header.stamp``, integer ns (at least 0).
    frame_id : str
        ``header.frame_id`` of every message.
    names : sequence of str
        ``name``, one per column of ``positions``.
    positions : array_like of float, shape (N, J)
        Row i is message i's ``position``; ``velocity`` and ``effort`` are empty.

    Returns
    -------
    list of bytes
        The N serialized messages, in row order.

    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    values = np.asarray(positions, dtype='<f8').reshape(len(stamps), len(names))
    head = bytearray(_LE_CLOCK.pack(0, 0))
    head += _string(frame_id, len(head))
    head += b'\x00' * (-len(head) % 4) + _LE_U32.pack(len(names))
    for name in names:
        head += _string(name, len(head))
    head += b'\x00' * (-len(head) % 4) + _LE_U32.pack(len(names))
    head += b'\x00' * (-len(head) % 8)
    start = len(CDR_LE_HEADER) + len(head)   # the positions' first byte in a message
    template = CDR_LE_HEADER + bytes(head) + bytes(8 * len(names)) + _LE_2U32.pack(0, 0)
    size = len(template)
    rows = np.empty((len(stamps), size), dtype=np.uint8)
    rows[:] = np.frombuffer(template, dtype=np.uint8)
    sec, nsec = np.divmod(stamps, 1_000_000_000)
    rows[:, 4:8] = sec.astype('<i4').view(np.uint8).reshape(-1, 4)
    rows[:, 8:12] = nsec.astype('<u4').view(np.uint8).reshape(-1, 4)
    rows[:, start:start + 8 * len(names)] = values.view(np.uint8).reshape(len(stamps), -1)
    data = rows.tobytes()
    return [data[i:i + size] for i in range(0, len(data), size)]


def _joint_trajectory_points(times, values) -> bytes:
    """
    Return the CDR of ``JointTrajectoryPoint`` items starting 4 bytes off the 8-byte grid.

    Each one a uint32 count, its float64 positions (on the grid), three empty sequences and the
    ``time_from_start``, ``24 + 8 J`` bytes. Written into float64 rows of that size which start 4
    bytes before the first item, so the positions are one aligned strided copy.
    """
    n, joints = values.shape
    width = 3 + joints   # float64 words per item
    grid = np.zeros((n + 1, width))
    grid[:n, 1:1 + joints] = values
    words = grid.view('<u4')   # shape (n + 1, 2 width)
    words[:n, 1] = joints
    sec, nsec = np.divmod(times, 1_000_000_000)
    words[:n, 2 * joints + 5] = sec.astype('<i4').view('<u4')
    words[1:, 0] = nsec
    return grid.view(np.uint8).reshape(-1)[4:4 + 8 * width * n].tobytes()
