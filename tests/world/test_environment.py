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


def _tree(root, files):
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def test_source_fingerprint_follows_the_code_and_nothing_else(tmp_path):
    """source() hashes agents/, runtime/ and world/ (.py, .toml): a changed byte, a renamed
    file or a new mission changes it; a file outside them or of another kind does not."""
    from world.environment import source

    base = {"agents/a.py": "x = 1\n", "agents/missions/m.toml": "workers = 3\n",
            "runtime/r.py": "", "world/w.py": "y = 2\n"}
    cases = {"same": {}, "byte": {"agents/a.py": "x = 2\n"},
             "renamed": {"agents/a.py": None, "agents/b.py": "x = 1\n"},
             "mission": {"agents/missions/n.toml": "workers = 4\n"},
             "outside": {"deploy/d.py": "z = 3\n", "README.md": "hi"},
             "not code": {"world/notes.txt": "text", "world/__pycache__/w.py": "cached"}}
    digests = {}
    for name, change in cases.items():
        root = tmp_path / name.replace(" ", "_")
        files = {**base, **change}
        _tree(root, {k: v for k, v in files.items() if v is not None})
        got = source.__wrapped__(root)
        assert got["files"] == sum(1 for k, v in files.items() if v is not None
                                   and k.split("/")[0] in ("agents", "runtime", "world")
                                   and k.endswith((".py", ".toml")) and "__pycache__" not in k)
        assert got["git"] is None  # not a git checkout
        digests[name] = got["sha256"]
    assert digests["outside"] == digests["not code"] == digests["same"]
    assert len({digests[k] for k in ("same", "byte", "renamed", "mission")}) == 4


def test_config_json_records_the_source_fingerprint(tmp_path):
    from world.environment import source

    write_config(str(tmp_path), {"version": 1, "seed": 3})
    src = json.loads((tmp_path / "config.json").read_text())["environment"]["source"]
    assert src == source() and len(src["sha256"]) == 64 and src["files"] > 50
