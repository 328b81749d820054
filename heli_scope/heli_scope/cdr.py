"""The fields the scope draws, read straight from the loop messages' CDR bytes (no rclpy).

A header stamp and a few doubles cost well under a microsecond against ~20 µs for rclpy's
deserialization of a Measurement. Layout (ROS 2's CDR, XCDR1): a 4-byte encapsulation header
(byte 1: 1 little-endian, 0 big-endian), then std_msgs/Header (int32 sec, uint32 nanosec,
frame_id as uint32 length with its NUL and the bytes), then the fields, each aligned to its
size counted from the end of the encapsulation header.
"""

from __future__ import annotations

import struct

#: Per heli_msgs type: (has a uint64 seq after the header, its float64 fields in order).
LAYOUTS = {
    "Measurement": (True, ("pitch", "elevation", "travel", "pitch_rate", "elevation_rate",
                           "travel_rate", "v_f", "v_b")),
    "State": (True, ("pitch", "pitch_rate", "elevation", "elevation_rate", "travel",
                     "travel_rate")),
    "Reference": (False, ("pitch", "elevation_rate", "travel_rate", "elevation")),
    "Voltages": (True, ("v_s", "v_d")),
}


class Reader:
    """Reads (stamp s, seq or None, {field: value}) of one heli_msgs type's CDR bytes."""

    def __init__(self, type_name: str):
        self.has_seq, self.fields = LAYOUTS[type_name]
        codes = ("Q" if self.has_seq else "") + "d" * len(self.fields)
        self._formats = {1: struct.Struct("<" + codes), 0: struct.Struct(">" + codes)}
        self._heads = {1: struct.Struct("<iII"), 0: struct.Struct(">iII")}

    def read(self, data: bytes) -> tuple[float, int | None, tuple[float, ...]]:
        little = data[1] & 1
        sec, nanosec, length = self._heads[little].unpack_from(data, 4)
        body = 12 + length                  # bytes after the encapsulation header
        start = 4 + ((body + 7) & ~7)       # the next field is 8-byte aligned
        values = self._formats[little].unpack_from(data, start)
        if self.has_seq:
            return sec + nanosec * 1e-9, values[0], values[1:]
        return sec + nanosec * 1e-9, None, values
