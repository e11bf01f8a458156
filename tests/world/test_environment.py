"""config.json records the environment a run's floats depend on (world.environment)."""
import json
import platform
from importlib import metadata

import numpy as np

from world.environment import environment
from world.recording import write_config


def test_config_json_records_versions_cpu_and_simd(tmp_path):
    write_config(str(tmp_path), {"version": 1, "seed": 3})
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["seed"] == 3
    env = cfg["environment"]
    assert env == json.loads(json.dumps(environment()))
    assert env["python"] == platform.python_version()
    assert env["numpy"] == np.__version__
    assert env["zenoh"] == metadata.version("eclipse-zenoh")
    assert env["pymunk"] == metadata.version("pymunk")
    assert env["scipy"] == metadata.version("scipy")
    assert env["cpu"]
    assert env["simd"] in env["cpu_features"]  # the best level is one numpy found
