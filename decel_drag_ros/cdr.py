"""Fixed-layout CDR codecs for the contract's message types, without a dynamic decoder.

``geometry_msgs/msg/TwistStamped`` and ``geometry_msgs/msg/WrenchStamped`` share one layout:
a 4-byte encapsulation header, ``std_msgs/Header`` (int32 sec, uint32 nanosec, string frame_id),
padding to 8 bytes, six float64. ``rosgraph_msgs/msg/Clock`` is one ``builtin_interfaces/Time``.
Decoding one message with :func:`decode_stamped6` costs about a microsecond, an order of
magnitude less than a generic deserializer; both node (``raw=True`` subscriptions) and replay
use it, so they see identical numbers.
"""
import struct

_LE_HDR = struct.Struct('<iII')
_BE_HDR = struct.Struct('>iII')
_LE_6D = struct.Struct('<6d')
_BE_6D = struct.Struct('>6d')
_LE_CLOCK = struct.Struct('<iI')
CDR_LE_HEADER = b'\x00\x01\x00\x00'


class CdrError(ValueError):
    """A message whose bytes do not fit the expected fixed CDR layout."""


def decode_stamped6(raw):
    """Decode a TwistStamped / WrenchStamped CDR buffer.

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
    try:
        little = raw[1] & 1
        sec, nsec, n = (_LE_HDR if little else _BE_HDR).unpack_from(raw, 4)
        end = 16 + n
        body = 4 + ((end - 4 + 7) & ~7)
        values = (_LE_6D if little else _BE_6D).unpack_from(raw, body)
        frame_id = bytes(raw[16:end - 1]).decode('utf-8', 'replace') if n > 1 else ''
    except (struct.error, IndexError) as exc:
        raise CdrError(f'not a Stamped 6-vector CDR message ({len(raw)} bytes): {exc}') from None
    return (sec + nsec * 1e-9, frame_id) + values


def encode_stamped6(stamp_ns: int, frame_id: str, values) -> bytes:
    """Encode a TwistStamped / WrenchStamped (little-endian CDR).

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


def encode_clock(stamp_ns: int) -> bytes:
    """Encode a ``rosgraph_msgs/msg/Clock`` at ``stamp_ns`` (integer ns)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return CDR_LE_HEADER + _LE_CLOCK.pack(sec, nsec)
