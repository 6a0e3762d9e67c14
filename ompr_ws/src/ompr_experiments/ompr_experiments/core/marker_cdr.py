"""visualization_msgs/MarkerArray to CDR bytes, fast: the scene's arrays hold hundreds of
points, which the generic encoder (core.message_codec, mcap_ros2's dynamic serializer)
writes one float at a time (about 3.5 ms per array of 500 trace points); here the point
and colour arrays go out as numpy blocks (tests/unit/test_markers.py: byte for byte what
message_codec.encode writes, and what rosbags and rclpy decode).

Plain CDR as rmw_fastrtps writes it: XCDR1 little endian, encapsulation header 00 01 00 00,
alignment counted from the end of that header; strings as uint32 length (with the NUL),
the bytes and a NUL; sequences as a uint32 count, then the elements.
"""

import struct

import numpy as np

_HEADER = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_IDS = struct.Struct('<iii')
_F64_10 = struct.Struct('<10d')
_F32_4 = struct.Struct('<4f')


class _Buffer:
    """Bytes being written, with CDR alignment relative to the encapsulation header."""

    def __init__(self):
        self.parts = [_HEADER]
        self.size = 0                    # bytes after the header

    def align(self, n):
        pad = -self.size % n
        if pad:
            self.parts.append(b'\x00' * pad)
            self.size += pad

    def raw(self, data):
        self.parts.append(data)
        self.size += len(data)

    def u32(self, value):
        self.align(4)
        self.raw(_U32.pack(value))

    def string(self, text):
        data = text.encode('utf-8') + b'\x00'
        self.u32(len(data))
        self.raw(data)

    def octets(self, data):
        self.u32(len(data))
        self.raw(bytes(data))

    def stamp(self, sec, nanosec):
        self.align(4)
        self.raw(_STAMP.pack(sec, nanosec))

    def to_bytes(self):
        return b''.join(self.parts)


def encode_marker_array(markers):
    """CDR bytes of a visualization_msgs/MarkerArray of `markers` (core.markers.Marker)."""
    out = _Buffer()
    out.u32(len(markers))
    for m in markers:
        sec, nanosec = divmod(int(m.stamp_ns), 1_000_000_000)
        out.stamp(sec, nanosec)
        out.string(m.frame_id)
        out.string(m.ns)
        out.align(4)
        out.raw(_IDS.pack(m.id, m.type, m.action))
        out.align(8)
        out.raw(_F64_10.pack(*m.position, *m.orientation, *m.scale))
        out.raw(_F32_4.pack(*m.color))                  # 8-aligned here, so 4-aligned
        out.raw(_STAMP.pack(0, 0))                       # lifetime 0: until replaced
        out.raw(b'\x01' if m.frame_locked else b'\x00')
        points = np.ascontiguousarray(m.points, dtype='<f8').reshape(-1, 3)
        out.u32(points.shape[0])
        if points.shape[0]:
            out.align(8)
            out.raw(points.tobytes())
        colors = np.ascontiguousarray(m.colors, dtype='<f4').reshape(-1, 4)
        out.u32(colors.shape[0])
        if colors.shape[0]:
            out.raw(colors.tobytes())
        out.string('')                                   # texture_resource
        out.stamp(0, 0)                                  # texture: CompressedImage header
        out.string('')
        out.string('')                                   # format
        out.octets(b'')                                  # data
        out.u32(0)                                       # uv_coordinates
        out.string(m.text)
        out.string('')                                   # mesh_resource
        out.string('')                                   # mesh_file.filename
        out.octets(b'')                                  # mesh_file.data
        out.raw(b'\x00')                                 # mesh_use_embedded_materials
    return out.to_bytes()
