"""A run dir's metrics (metrics.jsonl: one JSON object per generation)."""
import json
import os

# The fields of a metrics line that depend on the machine and the fleet, not
# on the run: wall time, worker count, retries and the verification counts.
# Every other field is the same bit for bit wherever the run is computed.
VOLATILE_FIELDS = frozenset({"seconds", "workers", "retries", "verifications", "mismatches"})


def deterministic(row):
    """A metrics line without its VOLATILE_FIELDS."""
    return {k: v for k, v in row.items() if k not in VOLATILE_FIELDS}


def read_run(run_dir):
    """The run's metrics as a list of dicts, one per completed generation,
    in order (fields as the coordinator writes them: generation, best, mean,
    median, sd, best_eval_return, best_violations, sigma_m, lr_best,
    evaluations, ...). A line still being written is left out."""
    path = os.path.join(run_dir, "metrics.jsonl")
    with open(path) as f:
        text = f.read()
    rows = []
    for line in text.split("\n")[:-1]:  # the part after the last newline is partial
        if line.strip():
            rows.append(json.loads(line))
    return rows
