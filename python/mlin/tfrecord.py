"""TFRecord files and the TensorBoard events in them, read without
TensorFlow (the --tensorboard_dir files of coordinator/tensorboard.h).

A record is its length (uint64, little-endian), the length's masked
CRC-32C (uint32), the data, the data's masked CRC-32C (uint32). An event
file's records are serialized tensorflow.Event messages: the first says
file_version "brain.Event:2", each later one holds a step and a Summary of
{tag: simple_value}.

    from mlin.tfrecord import read_events
    for e in read_events("tb/events.out.tfevents.1700000000.host"):
        e.step, e.scalars["fitness/best"]
"""
import struct
from dataclasses import dataclass, field
from typing import Dict, Optional

from mlin.checksums import masked_crc32c

_LENGTH = struct.Struct("<Q")
_CRC = struct.Struct("<I")


def encode_record(data):
    """One record's bytes (the inverse of read_records for one record)."""
    data = bytes(data)
    head = _LENGTH.pack(len(data))
    return head + _CRC.pack(masked_crc32c(head)) + data + _CRC.pack(masked_crc32c(data))


def read_records(source):
    """The records of a TFRecord file (a path, or the file's bytes), both
    checksums of each verified; a ValueError names the offset of the first
    record that is cut short or whose checksum does not hold."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
    else:
        with open(source, "rb") as f:
            data = f.read()
    out, i = [], 0
    while i < len(data):
        if len(data) - i < 12:
            raise ValueError("record at offset %d: its 12-byte header is cut short" % i)
        head = data[i:i + 8]
        (n,) = _LENGTH.unpack(head)
        (head_crc,) = _CRC.unpack_from(data, i + 8)
        if head_crc != masked_crc32c(head):
            raise ValueError("record at offset %d: the length's checksum does not hold" % i)
        if len(data) - i - 12 < n + 4:
            raise ValueError("record at offset %d: %d bytes of data and checksum announced, "
                             "%d left" % (i, n + 4, len(data) - i - 12))
        rec = data[i + 12:i + 12 + n]
        (crc,) = _CRC.unpack_from(data, i + 12 + n)
        if crc != masked_crc32c(rec):
            raise ValueError("record at offset %d: the data's checksum does not hold" % i)
        out.append(rec)
        i += 16 + n
    return out


def proto_fields(data):
    """(field number, wire type, value) of a serialized protobuf message's
    top level, in order: an int for varints (0), bytes for fixed64 (1),
    length-delimited (2) and fixed32 (5)."""
    data = bytes(data)
    i = 0

    def varint():
        nonlocal i
        v, shift = 0, 0
        while True:
            if i >= len(data):
                raise ValueError("a varint runs past the message's end")
            b = data[i]
            i += 1
            v |= (b & 0x7f) << shift
            shift += 7
            if b < 0x80:
                return v

    while i < len(data):
        key = varint()
        num, wt = key >> 3, key & 7
        if wt == 0:
            yield num, wt, varint()
            continue
        if wt == 1:
            n = 8
        elif wt == 5:
            n = 4
        elif wt == 2:
            n = varint()
        else:
            raise ValueError("field %d: wire type %d is not supported" % (num, wt))
        if i + n > len(data):
            raise ValueError("field %d runs past the message's end" % num)
        yield num, wt, data[i:i + n]
        i += n


@dataclass
class Event:
    """The parts of a tensorflow.Event that an mlin event file holds."""
    wall_time: float = 0.0
    step: int = 0
    file_version: Optional[str] = None
    scalars: Dict[str, float] = field(default_factory=dict)  # Summary simple_values


def decode_event(data):
    """An Event from a serialized tensorflow.Event (wall_time = 1, step = 2,
    file_version = 3, summary = 5: values (1) of tag (1), simple_value (2))."""
    e = Event()
    for num, _, v in proto_fields(data):
        if num == 1:
            (e.wall_time,) = struct.unpack("<d", v)
        elif num == 2:
            e.step = v
        elif num == 3:
            e.file_version = v.decode()
        elif num == 5:
            for f2, _, value in proto_fields(v):
                if f2 != 1:
                    continue
                tag, x = None, None
                for f3, _, y in proto_fields(value):
                    if f3 == 1:
                        tag = y.decode()
                    elif f3 == 2:
                        (x,) = struct.unpack("<f", y)
                e.scalars[tag] = x
    return e


def read_events(source):
    """The Events of a TensorBoard event file (a path, or its bytes)."""
    return [decode_event(r) for r in read_records(source)]
