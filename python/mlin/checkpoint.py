"""mlin's checkpoint file (checkpoint.pb in a run dir; coordinator/run_store.cc
EncodeCheckpoint): b"MLCK", the body's length and its FNV-1a 64 checksum
(both little-endian uint64), then the body, a serialized mlin.v1.Checkpoint."""
import struct

from mlin.checksums import fnv1a64

MAGIC = b"MLCK"
_HEAD = struct.Struct("<4sQQ")


def encode(body):
    """The file's bytes around a serialized Checkpoint `body` (or a message)."""
    if hasattr(body, "SerializeToString"):
        body = body.SerializeToString()
    body = bytes(body)
    return _HEAD.pack(MAGIC, len(body), fnv1a64(body)) + body


def decode(data):
    """The serialized Checkpoint inside a file's bytes, its length and
    checksum verified (ValueError otherwise)."""
    data = bytes(data)
    if len(data) < _HEAD.size or data[:4] != MAGIC:
        raise ValueError("not an mlin checkpoint (missing the 'MLCK' header)")
    _, n, checksum = _HEAD.unpack_from(data)
    body = data[_HEAD.size:]
    if len(body) != n:
        raise ValueError("checkpoint body is %d bytes; its header says %d" % (len(body), n))
    if fnv1a64(body) != checksum:
        raise ValueError("checkpoint body's FNV-1a 64 checksum does not hold")
    return body


def read_checkpoint(path):
    """The mlin.v1.Checkpoint of a checkpoint file (needs the gRPC stubs)."""
    from mlin.stubs import load
    with open(path, "rb") as f:
        return load().checkpoint_pb2.Checkpoint.FromString(decode(f.read()))
