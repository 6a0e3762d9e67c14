"""The hot-path messages on the wire: CDR images written in place, and CDR readers.

rclpy spends most of a 1 kHz step converting messages between Python objects and C
structs (docs/performance.md). The plant and the controller therefore publish their
per-step messages as serialized bytes (Publisher.publish accepts bytes) and take the
other side's per-step message raw (create_subscription(..., raw=True)):

    image = MessageImage(message, serialize_message, {
        'sec': ('header.stamp.sec', 'i4', 1), 'position': ('position', 'f8', 5)})
    image.fields['position'][:] = q          # numpy views into the serialized bytes
    publisher.publish(image.to_bytes())

    view = read_joint_state(data)            # sensor_msgs/JointState from CDR bytes
    view.header.stamp.sec, view.name, view.position   # like the message's attributes

A MessageImage is the message serialized once by rclpy's own serializer; each numeric
field is found in the bytes by unique sentinel values (so the offsets are the
serializer's, not a hand computation) and exposed as a writable numpy view. Every other
byte (names, frame_id, sequence lengths, constants such as a command's mode) stays as
serialized. Receivers see an ordinary message.

The readers parse plain CDR (XCDR1 little endian, the encapsulation rmw_fastrtps writes;
alignment counted from the end of the 4-byte encapsulation header) and raise CdrError
for anything else (big endian, truncated, wrong lengths): the caller then falls back to
rclpy's deserialize_message and its ordinary message path, so an unusual sender is
handled, just not fast. No rclpy import here: the serializer is passed in.
"""

import struct

import numpy as np

__all__ = ['CdrError', 'STAMP_FIELDS', 'MessageImage', 'Stamp', 'Header', 'JointStateView',
           'ServoCommandView', 'JointStateReader', 'read_joint_state', 'read_servo_command',
           'read_pose_position', 'read_twist_linear', 'read_contour_error_world']

_CDR_LE = b'\x00\x01'          # encapsulation kind CDR, little endian (options follow)
_ORIGIN = 4                    # CDR alignment origin: after the encapsulation header
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_U64 = struct.Struct('<Q')


# MessageImage fields of a std_msgs/Header stamp
STAMP_FIELDS = {'sec': ('header.stamp.sec', 'i4', 1),
                'nanosec': ('header.stamp.nanosec', 'u4', 1)}


class CdrError(ValueError):
    """Bytes that the fast readers do not parse (the caller falls back to rclpy)."""


def _resolve(msg, path):
    *parents, name = path.split('.')
    for parent in parents:
        msg = getattr(msg, parent)
    return msg, name


def _sentinels(dtype, count, salt):
    """`count` values of `dtype` whose bytes are unlikely anywhere else in a message."""
    dtype = np.dtype(dtype)
    if dtype.kind == 'f':
        values = [np.pi * 1e-123 * (1.0 + 0.0625 * (salt * 16 + j)) for j in range(count)]
    else:
        top = np.iinfo(dtype).max
        values = [(0x5D3A9C71E2B4F86D ^ (salt * 7919 + j * 104729)) % top for j in
                  range(count)]
    return np.array(values, dtype=dtype)


class MessageImage:
    """One message serialized once, with numpy views on its numeric fields.

    `fields`: {name: (attribute path, numpy dtype ('f8', 'i4', 'u4', 'u8', ...), count)},
    a path such as 'header.stamp.sec' or 'position' (count > 1: a fixed array or a
    sequence of that length, which the message must already have), or a tuple of `count`
    scalar paths that the serializer writes one after the other (e.g. a Point's x, y, z).
    `serialize`: a function message -> bytes (rclpy.serialization.serialize_message). The
    fields start at zero; `fields[name]` are little-endian views into `buffer` (write them
    with `[:] = ...`).
    """

    def __init__(self, msg, serialize, fields):
        for salt, (name, (path, dtype, count)) in enumerate(fields.items()):
            if np.dtype(dtype).itemsize * count < 4:
                raise ValueError('field %s: fewer than 4 bytes cannot be located; keep it '
                                 'constant in the message instead' % path)
            values = _sentinels(dtype, count, salt)
            if isinstance(path, tuple):                 # scalars written consecutively
                if len(path) != count:
                    raise ValueError('field %s: %d paths for %d values' % (name, len(path),
                                                                            count))
                for one, value in zip(path, values):
                    setattr(*_resolve(msg, one), value.item())
                continue
            owner, attribute = _resolve(msg, path)
            if count == 1:
                setattr(owner, attribute, values[0].item())
            else:
                current = getattr(owner, attribute)
                if len(current) != count:
                    raise ValueError('field %s has %d values, not %d: give the message its '
                                     'final layout first' % (path, len(current), count))
                setattr(owner, attribute, [v.item() for v in values])
        self.buffer = bytearray(serialize(msg))
        if bytes(self.buffer[:2]) != _CDR_LE:
            raise ValueError('not little-endian CDR: %s' % bytes(self.buffer[:4]).hex())
        self.fields = {}
        for salt, (name, (path, dtype, count)) in enumerate(fields.items()):
            dtype = np.dtype(dtype).newbyteorder('<')
            pattern = _sentinels(dtype, count, salt).astype(dtype).tobytes()
            offset = self.buffer.find(pattern)
            if offset < 0 or self.buffer.find(pattern, offset + 1) >= 0:
                raise ValueError('field %s not found exactly once in the serialized message'
                                 ' (for several paths: not consecutive)' % (path,))
            view = np.frombuffer(self.buffer, dtype=dtype, count=count, offset=offset)
            view[:] = 0
            self.fields[name] = view

    def to_bytes(self):
        """The serialized message as it is now (a copy: publish it)."""
        return bytes(self.buffer)


# ---------------------------------------------------------------------------- readers
class Stamp:
    __slots__ = ('sec', 'nanosec')

    def __init__(self, sec, nanosec):
        self.sec = sec
        self.nanosec = nanosec


class Header:
    __slots__ = ('stamp', 'frame_id')

    def __init__(self, stamp, frame_id):
        self.stamp = stamp
        self.frame_id = frame_id


class JointStateView:
    """sensor_msgs/JointState read from CDR: header, name (list of str), position, velocity,
    effort (float64 numpy arrays, read-only views of the received bytes)."""
    __slots__ = ('header', 'name', 'position', 'velocity', 'effort')


class ServoCommandView:
    """ompr_msgs/ServoCommand read from CDR: header, step_index, mode and the four
    float64[5] arrays (read-only numpy views of the received bytes)."""
    __slots__ = ('header', 'step_index', 'mode', 'position_reference', 'compensation',
                 'velocity_feedforward', 'torque_feedforward')


def _check_encapsulation(data):
    if len(data) < _ORIGIN + 8 or data[:2] != _CDR_LE:
        raise CdrError('not little-endian CDR (%d bytes, header %s)'
                       % (len(data), bytes(data[:4]).hex()))


def _align(offset, size):
    return offset + (-(offset - _ORIGIN)) % size


def _read_u32(data, offset):
    offset = _align(offset, 4)
    if offset + 4 > len(data):
        raise CdrError('truncated at byte %d' % offset)
    return _U32.unpack_from(data, offset)[0], offset + 4


def _read_string(data, offset):
    length, offset = _read_u32(data, offset)         # includes the terminating NUL
    end = offset + length
    if length < 1 or end > len(data) or data[end - 1] != 0:
        raise CdrError('bad string of length %d at byte %d' % (length, offset))
    try:
        return bytes(data[offset:end - 1]).decode('utf-8'), end
    except UnicodeDecodeError as error:
        raise CdrError('string at byte %d: %s' % (offset, error)) from None


def _read_header(data):
    sec, nanosec = _STAMP.unpack_from(data, _ORIGIN)
    frame_id, offset = _read_string(data, _ORIGIN + 8)
    return Header(Stamp(sec, nanosec), frame_id), offset


def _read_doubles(data, offset, count):
    offset = _align(offset, 8)
    end = offset + 8 * count
    if end > len(data):
        raise CdrError('truncated: %d doubles at byte %d of %d' % (count, offset, len(data)))
    return np.frombuffer(data, dtype='<f8', count=count, offset=offset), end


def _read_double_sequence(data, offset):
    count, offset = _read_u32(data, offset)
    if count > (len(data) - offset) // 8:
        raise CdrError('sequence of %d doubles does not fit at byte %d' % (count, offset))
    return _read_doubles(data, offset, count) if count else (np.empty(0), offset)


class JointStateReader:
    """sensor_msgs/msg/JointState CDR bytes -> JointStateView (CdrError if not parsed).

    Remembers the bytes of the last frame_id and name block: a sender that always sends
    the same names (the plant) is read with one comparison instead of decoding them."""

    def __init__(self):
        self._block = None           # bytes from the frame_id length to the names' end
        self._frame_id = None
        self._names = None

    def __call__(self, data):
        _check_encapsulation(data)
        view = JointStateView()
        sec, nanosec = _STAMP.unpack_from(data, _ORIGIN)
        block = self._block
        start = _ORIGIN + 8
        if block is not None and data.startswith(block, start):
            frame_id, names, offset = self._frame_id, list(self._names), start + len(block)
        else:
            frame_id, offset = _read_string(data, start)
            count, offset = _read_u32(data, offset)
            if count > len(data) - offset:
                raise CdrError('%d names do not fit' % count)
            names = []
            for _ in range(count):
                name, offset = _read_string(data, offset)
                names.append(name)
            self._block = bytes(data[start:offset])
            self._frame_id, self._names = frame_id, tuple(names)
        view.header = Header(Stamp(sec, nanosec), frame_id)
        view.name = names
        view.position, offset = _read_double_sequence(data, offset)
        view.velocity, offset = _read_double_sequence(data, offset)
        view.effort, offset = _read_double_sequence(data, offset)
        return view


def read_joint_state(data):
    """sensor_msgs/msg/JointState CDR bytes -> JointStateView (CdrError if not parsed)."""
    return JointStateReader()(data)


def read_servo_command(data):
    """ompr_msgs/msg/ServoCommand CDR bytes -> ServoCommandView (CdrError if not parsed)."""
    _check_encapsulation(data)
    view = ServoCommandView()
    view.header, offset = _read_header(data)
    offset = _align(offset, 8)
    if offset + 9 > len(data):
        raise CdrError('truncated at byte %d' % offset)
    view.step_index = _U64.unpack_from(data, offset)[0]
    view.mode = data[offset + 8]
    offset += 9
    view.position_reference, offset = _read_doubles(data, offset, 5)
    view.compensation, offset = _read_doubles(data, offset, 5)
    view.velocity_feedforward, offset = _read_doubles(data, offset, 5)
    view.torque_feedforward, offset = _read_doubles(data, offset, 5)
    return view


# --------------------------------------------- readers of the plant's and controller's streams
_D3 = struct.Struct('<3d')
_D7 = struct.Struct('<7d')


def _after_header(data, needed, what):
    """(header, offset of the 8-aligned body) of a stamped message with at least `needed`
    bytes of body; CdrError naming `what` otherwise."""
    _check_encapsulation(data)
    header, offset = _read_header(data)
    offset = _align(offset, 8)
    if offset + needed > len(data):
        raise CdrError('truncated %s' % what)
    return header, offset


def read_pose_position(data):
    """geometry_msgs/PoseStamped CDR -> (sec, nanosec, x, y, z) of the position (m)."""
    header, offset = _after_header(data, 56, 'PoseStamped')
    return (header.stamp.sec, header.stamp.nanosec) + _D3.unpack_from(data, offset)


def read_twist_linear(data):
    """geometry_msgs/TwistStamped CDR -> (sec, nanosec, vx, vy, vz) of the linear part."""
    header, offset = _after_header(data, 48, 'TwistStamped')
    return (header.stamp.sec, header.stamp.nanosec) + _D3.unpack_from(data, offset)


def read_contour_error_world(data):
    """ompr_msgs/ContourError CDR -> (sec, nanosec, step_index, error_world x y z (m),
    magnitude (m))."""
    header, offset = _after_header(data, 8, 'ContourError')
    step = _U64.unpack_from(data, offset)[0]
    _, offset = _read_string(data, offset + 8)            # estimator
    offset = _align(offset, 8)
    if offset + 17 * 8 > len(data):                         # the 17 doubles that follow
        raise CdrError('truncated ContourError')
    values = _D7.unpack_from(data, offset)                  # error_frenet, error_world, |eps|
    return (header.stamp.sec, header.stamp.nanosec, step) + values[3:]
