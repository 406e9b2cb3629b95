"""mlin's Python client.

    from mlin import Client, load_genome, read_run
    c = Client("127.0.0.1:50050")
    c.status()            # the run's RunStatus (a protobuf message)
    for s in c.watch():   # a RunStatus now, then on every change, to the end
        ...
    c.champion()          # the champion: generation, fitness, genome bytes
    g = load_genome("runs/quick/champion.mlg")  # named numpy arrays
    rows = read_run("runs/quick")               # metrics.jsonl as dicts
    read_events("runs/quick/tb/events.out...")   # TensorBoard scalars
    mlin.checkpoint.read_checkpoint("runs/quick/checkpoint.pb")  # import mlin.checkpoint

The file formats' checksums are here too: fnv1a64 (checkpoints), crc32c and
masked_crc32c (TFRecord).

The gRPC stubs come from proto/ (python/generate_stubs.sh, or the CMake
build; mlin.stubs.load() makes them when missing); everything else needs
only numpy.
"""
from mlin.checksums import crc32c, fnv1a64, masked_crc32c  # noqa: F401
from mlin.genome import (GENOME_SIZE, LAYOUT, LAYOUT_VERSION, Genome, Layer,  # noqa: F401
                         layout, load_genome, parse_genome)
from mlin.run import VOLATILE_FIELDS, deterministic, read_run  # noqa: F401
from mlin.tfrecord import read_events, read_records  # noqa: F401


def __getattr__(name):
    # The client imports grpc and the generated stubs only when used, so
    # load_genome and read_run work without them.
    if name in ("Client", "Champion"):
        from mlin import client
        return getattr(client, name)
    raise AttributeError(name)


__all__ = ["Client", "Champion", "GENOME_SIZE", "Genome", "LAYOUT", "LAYOUT_VERSION", "Layer",
           "VOLATILE_FIELDS", "crc32c", "deterministic", "fnv1a64", "layout", "load_genome",
           "masked_crc32c", "parse_genome", "read_events", "read_records", "read_run"]
