"""mlin's binary genome format (common/genome.h, docs/SPEC.md §2).

A file is b"MLG1", the layout version (uint32, 1), the parameter count
(uint32, 34,309), the learning rate (float64), then the parameters as
little-endian float32. The parameters are, in order:

    actor      10 -> 100 -> 100 -> 2      (layers l1, l2, l3)
    log_std    2
    critic     10 -> 100 -> 100 -> 1      (layers l1, l2, l3)
    instinct   10 -> 100 -> 100, heads action (2) and suppression (2)

Each layer is its weight matrix, out x in, stored column-major (element
(o, i) at o + out * i), then its bias of `out` values. `load_genome` gives
each weight as a numpy array of shape (out, in) (PyTorch's nn.Linear.weight
convention; a view of the flat parameters) and each bias of shape (out,).
"""
import struct
from dataclasses import dataclass, field
from typing import Dict

import numpy as np

MAGIC = b"MLG1"
LAYOUT_VERSION = 1
OBS_DIM, HIDDEN, ACTION_DIM = 10, 100, 2
HEADER = struct.Struct("<4sIId")  # magic, layout version, count, learning rate


def _layers():
    """(network, layer, offset, out, in) in genome order."""
    out = []
    offset = 0

    def dense(net, name, n_out, n_in):
        nonlocal offset
        out.append((net, name, offset, n_out, n_in))
        offset += n_out * n_in + n_out

    for net, n_out in (("actor", ACTION_DIM),):
        dense(net, "l1", HIDDEN, OBS_DIM)
        dense(net, "l2", HIDDEN, HIDDEN)
        dense(net, "l3", n_out, HIDDEN)
    log_std = offset
    offset += ACTION_DIM
    dense("critic", "l1", HIDDEN, OBS_DIM)
    dense("critic", "l2", HIDDEN, HIDDEN)
    dense("critic", "l3", 1, HIDDEN)
    policy_size = offset
    dense("instinct", "l1", HIDDEN, OBS_DIM)
    dense("instinct", "l2", HIDDEN, HIDDEN)
    dense("instinct", "action", ACTION_DIM, HIDDEN)
    dense("instinct", "suppression", ACTION_DIM, HIDDEN)
    return out, log_std, policy_size, offset


LAYERS, LOG_STD_OFFSET, POLICY_SIZE, GENOME_SIZE = _layers()
assert (LOG_STD_OFFSET, POLICY_SIZE, GENOME_SIZE) == (11402, 22705, 34309)
# {"actor.l1": (offset, out, in), ...} and the log_std's offset.
LAYOUT = {"%s.%s" % (n, l): (o, a, b) for n, l, o, a, b in LAYERS}


@dataclass
class Layer:
    weight: np.ndarray  # (out, in), a view of the genome's parameters
    bias: np.ndarray    # (out,)


@dataclass
class Genome:
    learning_rate: float
    params: np.ndarray  # float32, GENOME_SIZE values, in the file's order
    layers: Dict[str, Layer] = field(default_factory=dict)  # "actor.l1", ...

    @property
    def log_std(self):
        return self.params[LOG_STD_OFFSET:LOG_STD_OFFSET + ACTION_DIM]

    @property
    def policy(self):
        """The prefix a lifetime trains (actor, log_std, critic)."""
        return self.params[:POLICY_SIZE]

    @property
    def instinct(self):
        """The suffix a lifetime only reads."""
        return self.params[POLICY_SIZE:]

    def network(self, name):
        """{"l1": Layer, ...} of one network: actor, critic or instinct."""
        return {k.split(".", 1)[1]: v for k, v in self.layers.items()
                if k.startswith(name + ".")}

    def to_bytes(self):
        """The genome in the binary format (the inverse of parse_genome)."""
        p = np.asarray(self.params, dtype="<f4")
        if p.shape != (GENOME_SIZE,):
            raise ValueError("params: %s values; the layout has %d" % (p.shape, GENOME_SIZE))
        return HEADER.pack(MAGIC, LAYOUT_VERSION, GENOME_SIZE, float(self.learning_rate)) + \
            p.tobytes()


def parse_genome(data):
    """A Genome from the bytes of a .mlg file (or Client.champion().genome)."""
    data = bytes(data)
    if len(data) < HEADER.size or data[:4] != MAGIC:
        raise ValueError("not an mlin genome (missing the 'MLG1' header)")
    _, version, count, lr = HEADER.unpack_from(data)
    if version != LAYOUT_VERSION:
        raise ValueError("genome layout version %d is not supported (this client: %d)"
                         % (version, LAYOUT_VERSION))
    if count != GENOME_SIZE:
        raise ValueError("genome has %d parameters; expected %d" % (count, GENOME_SIZE))
    if len(data) != HEADER.size + 4 * count:
        raise ValueError("genome is %d bytes; a %d-parameter genome is %d"
                         % (len(data), count, HEADER.size + 4 * count))
    params = np.frombuffer(data, dtype="<f4", count=count, offset=HEADER.size).astype(
        np.float32)
    g = Genome(learning_rate=lr, params=params)
    for net, name, off, n_out, n_in in LAYERS:
        w = params[off:off + n_out * n_in].reshape(n_in, n_out).T  # column-major
        b = params[off + n_out * n_in:off + n_out * n_in + n_out]
        g.layers["%s.%s" % (net, name)] = Layer(weight=w, bias=b)
    return g


def load_genome(path):
    """A Genome from a .mlg file (champion.mlg, best/gen_*.mlg)."""
    with open(path, "rb") as f:
        return parse_genome(f.read())
