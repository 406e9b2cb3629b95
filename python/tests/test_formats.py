"""mlin's checksums and file formats against known values (no build needed).

    /usr/bin/python3 -m pytest -q python/tests/test_formats.py
"""
import os
import re
import struct
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(ROOT, "python"))  # straight from the tree
sys.dont_write_bytecode = True

import mlin  # noqa: E402
from mlin import checkpoint, tfrecord  # noqa: E402
from mlin.checksums import crc32c, fnv1a64, masked_crc32c  # noqa: E402


def test_fnv1a64_known_values():
    # The FNV reference values, as common/math/fnv_test.cc pins them.
    assert fnv1a64(b"") == 0xcbf29ce484222325
    assert fnv1a64(b"a") == 0xaf63dc4c8601ec8c
    assert fnv1a64(b"foobar") == 0x85944171f73967e8
    # Continuing from a prefix's hash is hashing the whole.
    assert fnv1a64(b"bar", fnv1a64(b"foo")) == fnv1a64(b"foobar")


def test_fnv1a64_matches_the_cpp_tests_values():
    # Every Hash("...") == 0x... pinned in common/math/fnv_test.cc.
    with open(os.path.join(ROOT, "common", "math", "fnv_test.cc")) as f:
        pins = re.findall(r'Hash\("([^"\\]*)"\), (0x[0-9a-fA-F]+)ULL', f.read())
    assert len(pins) >= 3, pins
    for text, value in pins:
        assert fnv1a64(text.encode()) == int(value, 16), text


def test_crc32c_known_values():
    # The check value of CRC-32C, and RFC 3720's (iSCSI) test vectors.
    assert crc32c(b"123456789") == 0xE3069283
    assert crc32c(b"") == 0
    assert crc32c(bytes(32)) == 0x8A9136AA
    assert crc32c(b"\xff" * 32) == 0x62A8AB43
    assert crc32c(bytes(range(32))) == 0x46DD794E
    assert crc32c(bytes(range(31, -1, -1))) == 0x113FDB5C
    assert crc32c(b"56789", crc32c(b"1234")) == 0xE3069283


def test_masked_crc32c_is_tfrecords_rotation_plus_constant():
    c = crc32c(b"123456789")
    assert masked_crc32c(b"123456789") == \
        ((((c >> 15) | (c << 17)) & 0xFFFFFFFF) + 0xa282ead8) & 0xFFFFFFFF
    # An empty record as TensorFlow writes it: the zero length, its masked
    # CRC, no data, and the masked CRC of nothing (the constant alone).
    assert masked_crc32c(b"") == 0xa282ead8
    assert tfrecord.encode_record(b"") == \
        bytes(8) + b"\x29\x03\x98\x07" + b"\xd8\xea\x82\xa2"


def test_tfrecord_round_trip_and_corruption_named():
    records = [b"", b"x", bytes(range(256)) * 3]
    data = b"".join(tfrecord.encode_record(r) for r in records)
    assert tfrecord.read_records(data) == records
    assert len(tfrecord.encode_record(b"abc")) == 16 + 3
    # The framing: length, its masked CRC, data, the data's masked CRC.
    one = tfrecord.encode_record(b"abc")
    assert struct.unpack("<QI", one[:12]) == (3, masked_crc32c(struct.pack("<Q", 3)))
    assert struct.unpack("<I", one[15:]) == (masked_crc32c(b"abc"),)
    second = len(tfrecord.encode_record(b""))
    flipped = bytearray(data)
    flipped[second + 12] ^= 1  # the second record's data
    with pytest.raises(ValueError, match="offset %d: the data's checksum" % second):
        tfrecord.read_records(bytes(flipped))
    flipped = bytearray(data)
    flipped[0] ^= 1  # the first record's length
    with pytest.raises(ValueError, match="offset 0: the length's checksum"):
        tfrecord.read_records(bytes(flipped))
    with pytest.raises(ValueError, match="cut short|left"):
        tfrecord.read_records(data[:-1])


def _varint(v):
    out = bytearray()
    while True:
        b = v & 0x7f
        v >>= 7
        out.append(b | (0x80 if v else 0))
        if not v:
            return bytes(out)


def _field(num, wt, payload):
    key = _varint(num << 3 | wt)
    if wt == 2:
        return key + _varint(len(payload)) + payload
    return key + payload


def test_events_decode_from_hand_made_protobuf():
    value = _field(1, 2, b"fitness/best") + _field(2, 5, struct.pack("<f", 1.5))
    summary = _field(1, 2, value)
    event = (_field(1, 1, struct.pack("<d", 1700000000.25)) + _field(2, 0, _varint(300))
             + _field(5, 2, summary))
    header = _field(1, 1, struct.pack("<d", 1.0)) + _field(3, 2, b"brain.Event:2")
    data = tfrecord.encode_record(header) + tfrecord.encode_record(event)
    first, second = mlin.read_events(data)
    assert first.file_version == "brain.Event:2" and first.scalars == {}
    assert second.wall_time == 1700000000.25
    assert second.step == 300
    assert second.scalars == {"fitness/best": 1.5}
    assert list(tfrecord.proto_fields(_field(7, 0, _varint(2**40)))) == [(7, 0, 2**40)]
    with pytest.raises(ValueError, match="past the message's end"):
        list(tfrecord.proto_fields(_field(1, 2, b"abc")[:-1]))


def test_checkpoint_framing():
    body = b"\x08\x05"  # any bytes: the framing does not parse the body
    data = checkpoint.encode(body)
    assert data[:4] == b"MLCK"
    assert struct.unpack("<QQ", data[4:20]) == (2, fnv1a64(body))
    assert checkpoint.decode(data) == body
    with pytest.raises(ValueError, match="checksum"):
        checkpoint.decode(data[:-1] + b"\x06")
    with pytest.raises(ValueError, match="header says"):
        checkpoint.decode(data + b"\x00")
    with pytest.raises(ValueError, match="MLCK"):
        checkpoint.decode(b"MLCX" + data[4:])


def test_layout_constants_are_common_nn_genome_hs():
    # The one Python copy of the layout's constants (mlin.genome) against
    # the C++ header they come from.
    with open(os.path.join(ROOT, "common", "nn", "genome.h")) as f:
        header = f.read()
    version = re.search(r"kLayoutVersion = (\d+);", header)
    size = re.search(r"static_assert\(layout::kGenomeSize == (\d+),", header)
    assert version and size
    assert mlin.LAYOUT_VERSION == int(version.group(1))
    assert mlin.GENOME_SIZE == int(size.group(1))


@pytest.mark.skipif(not __import__("shutil").which("grpc_python_plugin"),
                    reason="no grpc_python_plugin (apt-get install protobuf-compiler-grpc)")
def test_one_stub_generator_writes_every_module(tmp_path):
    from mlin import stubs
    written = stubs.generate(str(tmp_path))
    assert set(m + ".py" for m in stubs.MODULES) <= set(written)
    assert stubs.fresh(str(tmp_path / "mlin" / "v1"))
    assert not stubs.fresh(str(tmp_path / "none"))
    pb = stubs.load()
    assert pb.service_pb2.EvaluateRequest.DESCRIPTOR.full_name == "mlin.v1.EvaluateRequest"
    assert hasattr(pb.service_pb2_grpc, "WorkerStub")
