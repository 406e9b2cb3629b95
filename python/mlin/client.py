"""A client of the coordinator's gRPC service (proto/mlin/v1/service.proto)."""
import grpc

try:
    from mlin.v1 import service_pb2, service_pb2_grpc
except ImportError as e:  # the stubs are generated, not committed
    raise ImportError(
        "mlin's gRPC stubs are missing: run python/generate_stubs.sh (or build "
        "the project with CMake) first (%s)" % e) from e

from mlin.genome import parse_genome

RUN_STATES = {v: k for k, v in service_pb2.RunState.items()}
DONE = (service_pb2.RUN_STATE_FINISHED, service_pb2.RUN_STATE_FAILED,
        service_pb2.RUN_STATE_CANCELLED)


class Champion:
    """The champion a coordinator serves: its generation, fitness and genome
    (the .mlg bytes; .parsed() gives the named arrays)."""

    def __init__(self, msg):
        self.generation = msg.generation
        self.fitness = msg.fitness
        self.genome = msg.genome

    def parsed(self):
        return parse_genome(self.genome)


class Client:
    """Client("127.0.0.1:50050") talks to a coordinator (plaintext; pass
    `credentials=grpc.ssl_channel_credentials(...)` for a --tls_* one).
    Every call has a deadline of `timeout` seconds."""

    def __init__(self, address, timeout=10.0, credentials=None):
        self.address = address
        self.timeout = timeout
        if credentials is None:
            self._channel = grpc.insecure_channel(address)
        else:
            self._channel = grpc.secure_channel(address, credentials)
        self._stub = service_pb2_grpc.CoordinatorStub(self._channel)

    def close(self):
        self._channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def status(self):
        """The run's RunStatus (state, generation, last summary, rates...)."""
        return self._stub.GetStatus(service_pb2.StatusRequest(), timeout=self.timeout)

    def watch(self, max_seconds=None):
        """Yields a RunStatus now and on every change until the run finishes
        or fails (the last one yielded says which). `max_seconds` bounds the
        whole watch (None: until the run ends); past it grpc.RpcError
        (DEADLINE_EXCEEDED) is raised."""
        stream = self._stub.Watch(service_pb2.WatchRequest(), timeout=max_seconds)
        try:
            for s in stream:
                yield s
                if s.state in DONE:
                    return
        finally:
            stream.cancel()

    def champion(self):
        """The best genome so far (NOT_FOUND before the first generation)."""
        return Champion(self._stub.GetChampion(service_pb2.ChampionRequest(),
                                               timeout=self.timeout))

    def workers(self):
        """The WorkerList (address, state, slots, evaluations...)."""
        return self._stub.ListWorkers(service_pb2.WorkersRequest(), timeout=self.timeout)
