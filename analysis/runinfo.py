"""Reading a run directory (results/<run>/ or a coordinator's --run_dir):
its per-generation metrics and the budget fields of its config. Shared by
the report tools."""
import json
import os
import re


def metrics(run_dir):
    """metrics.jsonl as a list of dicts, one per generation."""
    return [json.loads(l) for l in open(os.path.join(run_dir, "metrics.jsonl"))]


def _config_int(run_dir, field, default):
    cfg = open(os.path.join(run_dir, "config.textproto")).read()
    m = re.search(r"\b%s: (\d+)" % field, cfg)
    return int(m.group(1)) if m else default


def population(run_dir):
    return _config_int(run_dir, "population", 480)  # SPEC §4's default


def tasks_per_genome(run_dir):
    return _config_int(run_dir, "tasks_per_genome", 4)  # SPEC §4's default
