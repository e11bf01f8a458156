"""The dependency direction of docs/CONTRACTS.md, checked on the parsed imports of every module.

agents -> runtime; world -> runtime; deploy and bench -> anything; runtime -> nothing of ours.
zenoh only in runtime/transport.py among runtime, world, agents and bench (they reach zenoh
through it); deploy/ may import it (its command-line checks). Imports inside functions count.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("runtime", "agents", "world", "deploy", "bench")
ALLOWED = {
    "runtime": {"runtime"},
    "agents": {"runtime", "agents"},
    "world": {"runtime", "world"},
    "deploy": set(PARTS),
    "bench": set(PARTS),
}
ZENOH_OK = {"runtime/transport.py"}


def imported(path: Path) -> set[str]:
    """Top-level names of every module ``path`` imports (absolute imports only)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def modules() -> list[Path]:
    return sorted(p for part in PARTS for p in (ROOT / part).rglob("*.py"))


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_dependency_direction(path):
    rel = path.relative_to(ROOT).as_posix()
    part = rel.split("/")[0]
    names = imported(path)
    ours = names & set(PARTS)
    assert ours <= ALLOWED[part], f"{rel} imports {sorted(ours - ALLOWED[part])}"
    if "zenoh" in names:
        assert rel in ZENOH_OK or part == "deploy", f"{rel} imports zenoh"


def test_checker_sees_imports(tmp_path):
    """The parser finds plain, from- and function-level imports (so the test above can fail)."""
    f = tmp_path / "m.py"
    f.write_text("import os.path\nfrom world.core import X\ndef f():\n    import zenoh\n")
    assert imported(f) == {"os", "world", "zenoh"}
