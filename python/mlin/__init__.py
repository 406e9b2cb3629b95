"""mlin's Python client.

    from mlin import Client, load_genome, read_run
    c = Client("127.0.0.1:50050")
    c.status()            # the run's RunStatus (a protobuf message)
    for s in c.watch():   # a RunStatus now, then on every change, to the end
        ...
    c.champion()          # the champion: generation, fitness, genome bytes
    g = load_genome("runs/quick/champion.mlg")  # named numpy arrays
    rows = read_run("runs/quick")               # metrics.jsonl as dicts

The gRPC stubs come from proto/ (python/generate_stubs.sh, or the CMake
build); everything else needs only numpy.
"""
from mlin.genome import Genome, Layer, load_genome, parse_genome, LAYOUT, layout  # noqa: F401
from mlin.run import read_run  # noqa: F401


def __getattr__(name):
    # The client imports grpc and the generated stubs only when used, so
    # load_genome and read_run work without them.
    if name in ("Client", "Champion"):
        from mlin import client
        return getattr(client, name)
    raise AttributeError(name)


__all__ = ["Client", "Champion", "Genome", "Layer", "LAYOUT", "layout", "load_genome",
           "parse_genome", "read_run"]
