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
        service_pb2.RUN_STATE_CANCELLED)  # a paused run has not ended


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

    def status(self, run=""):
        """The run's RunStatus (state, generation, last summary, rates...).
        `run`: which run, on a coordinator that hosts several (--serve)."""
        return self._stub.GetStatus(service_pb2.StatusRequest(run=run), timeout=self.timeout)

    def watch(self, max_seconds=None, run=""):
        """Yields a RunStatus now and on every change until the run finishes,
        fails or is cancelled (the last one yielded says which).
        `max_seconds` bounds the whole watch (None: until the run ends);
        past it grpc.RpcError (DEADLINE_EXCEEDED) is raised. `run` as for
        status()."""
        stream = self._stub.Watch(service_pb2.WatchRequest(run=run), timeout=max_seconds)
        try:
            for s in stream:
                yield s
                if s.state in DONE:
                    return
        finally:
            stream.cancel()

    def champion(self, run=""):
        """The best genome so far (UNAVAILABLE before the first generation).
        `run` as for status()."""
        return Champion(self._stub.GetChampion(service_pb2.ChampionRequest(run=run),
                                               timeout=self.timeout))

    # A coordinator that hosts many runs (mlin_coordinator --serve).

    def submit(self, config_text, name="", weight=0.0, priority=0):
        """Submits a run (an ExperimentConfig in text format); returns its
        name. A bad request raises grpc.RpcError (INVALID_ARGUMENT naming the
        field; ALREADY_EXISTS for a name taken; RESOURCE_EXHAUSTED past the
        service's admission limits)."""
        req = service_pb2.SubmitRunRequest(name=name, config_text=config_text,
                                           weight=weight, priority=priority)
        return self._stub.SubmitRun(req, timeout=self.timeout).name

    def runs(self):
        """Every run's RunSummary (name, state, generation, best, slots...)."""
        return list(self._stub.ListRuns(service_pb2.ListRunsRequest(),
                                        timeout=self.timeout).runs)

    def pause(self, name, paused=True):
        """Holds the run before its next generation (its slots go to the
        other runs; the pause outlives a restart of the service); paused=False
        resumes it."""
        self._stub.PauseRun(service_pb2.PauseRunRequest(name=name, paused=paused),
                            timeout=self.timeout)

    def resume(self, name):
        self.pause(name, paused=False)

    def cancel(self, name):
        """Stops the run (its last checkpoint stays; a restart does not
        resume it)."""
        self._stub.CancelRun(service_pb2.CancelRunRequest(name=name), timeout=self.timeout)

    def workers(self):
        """The WorkerList (address, state, slots, evaluations...)."""
        return self._stub.ListWorkers(service_pb2.WorkersRequest(), timeout=self.timeout)
