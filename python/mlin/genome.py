"""mlin's binary genome format (common/nn/genome.h, docs/SPEC.md §2).

A file is b"MLG1", the layout version (uint32), the parameter count
(uint32), the learning rate (float64), then the parameters as
little-endian float32. For the navigation task (layout version 1, 34,309
parameters) the parameters are, in order:

    actor      10 -> 100 -> 100 -> 2      (layers l1, l2, l3)
    log_std    2
    critic     10 -> 100 -> 100 -> 1      (layers l1, l2, l3)
    instinct   10 -> 100 -> 100, heads action (2) and suppression (2)

Another environment (docs/SPEC.md §6; PointGoal: 36 observations, 42,109
parameters; Safety Gym's PointGoal1, §7: 60 observations, 49,309) changes only the first layers' input size and has layout
version 2; the count names the observation size (3 x 100 parameters per
input). Each layer is its weight matrix, out x in, stored column-major (element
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


def _layers(obs_dim=OBS_DIM):
    """(network, layer, offset, out, in) in genome order."""
    OBS_DIM = obs_dim  # noqa: N806 (the layout's observation size)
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
_PER_INPUT = _layers(1)[3] - _layers(0)[3]
MAX_OBS_DIM = 64  # common/env/nav_env.h kMaxObsDim


def obs_dim_for(count):
    """The observation size whose layout has `count` parameters."""
    extra = count - _layers(0)[3]
    if extra < _PER_INPUT or extra % _PER_INPUT or extra // _PER_INPUT > MAX_OBS_DIM:
        raise ValueError("a genome of %d parameters matches no layout" % count)
    return extra // _PER_INPUT


def layout(obs_dim=OBS_DIM):
    """{"actor.l1": (offset, out, in), ...} of the layout for `obs_dim`
    inputs (10: the navigation task; 36: PointGoal)."""
    return {"%s.%s" % (n, l): (o, a, b) for n, l, o, a, b in _layers(obs_dim)[0]}


# The navigation task's layout; layout(obs_dim), or Genome.layout, for others.
LAYOUT = layout()


@dataclass
class Layer:
    weight: np.ndarray  # (out, in), a view of the genome's parameters
    bias: np.ndarray    # (out,)


@dataclass
class Genome:
    learning_rate: float
    params: np.ndarray  # float32, the layout's values, in the file's order
    layers: Dict[str, Layer] = field(default_factory=dict)  # "actor.l1", ...
    obs_dim: int = OBS_DIM  # the environment's observation size

    @property
    def layout(self):
        """{"actor.l1": (offset, out, in), ...} of this genome's layout."""
        return layout(self.obs_dim)

    @property
    def log_std(self):
        off = _layers(self.obs_dim)[1]
        return self.params[off:off + ACTION_DIM]

    @property
    def policy(self):
        """The prefix a lifetime trains (actor, log_std, critic)."""
        return self.params[:_layers(self.obs_dim)[2]]

    @property
    def instinct(self):
        """The suffix a lifetime only reads."""
        return self.params[_layers(self.obs_dim)[2]:]

    def network(self, name):
        """{"l1": Layer, ...} of one network: actor, critic or instinct."""
        return {k.split(".", 1)[1]: v for k, v in self.layers.items()
                if k.startswith(name + ".")}

    def to_bytes(self):
        """The genome in the binary format (the inverse of parse_genome)."""
        p = np.asarray(self.params, dtype="<f4")
        size = _layers(self.obs_dim)[3]
        if p.shape != (size,):
            raise ValueError("params: %s values; the layout has %d" % (p.shape, size))
        version = 1 if self.obs_dim == OBS_DIM else 2
        return HEADER.pack(MAGIC, version, size, float(self.learning_rate)) + p.tobytes()


def parse_genome(data):
    """A Genome from the bytes of a .mlg file (or Client.champion().genome)."""
    data = bytes(data)
    if len(data) < HEADER.size or data[:4] != MAGIC:
        raise ValueError("not an mlin genome (missing the 'MLG1' header)")
    _, version, count, lr = HEADER.unpack_from(data)
    if version not in (1, 2):
        raise ValueError("genome layout version %d is not supported (this client: 1 and 2)"
                         % version)
    obs_dim = obs_dim_for(count)
    if (version == 1) != (obs_dim == OBS_DIM):
        raise ValueError("genome layout version %d does not fit %d parameters (observation "
                         "size %d)" % (version, count, obs_dim))
    if len(data) != HEADER.size + 4 * count:
        raise ValueError("genome is %d bytes; a %d-parameter genome is %d"
                         % (len(data), count, HEADER.size + 4 * count))
    params = np.frombuffer(data, dtype="<f4", count=count, offset=HEADER.size).astype(
        np.float32)
    g = Genome(learning_rate=lr, params=params, obs_dim=obs_dim)
    for net, name, off, n_out, n_in in _layers(obs_dim)[0]:
        w = params[off:off + n_out * n_in].reshape(n_in, n_out).T  # column-major
        b = params[off + n_out * n_in:off + n_out * n_in + n_out]
        g.layers["%s.%s" % (net, name)] = Layer(weight=w, bias=b)
    return g


def load_genome(path):
    """A Genome from a .mlg file (champion.mlg, best/gen_*.mlg)."""
    with open(path, "rb") as f:
        return parse_genome(f.read())
