"""The dependency direction of docs/CONTRACTS.md, checked on the parsed imports of every module.

agents -> runtime; world -> runtime; deploy and bench -> anything; runtime -> nothing of ours.
zenoh only in runtime/platform/transport.py among runtime, world, agents and bench (they reach zenoh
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
ZENOH_OK = {"runtime/platform/transport.py"}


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


PLATFORM = "runtime.platform"


def imported_modules(path: Path) -> set[str]:
    """Full dotted names of every module ``path`` imports (``from a import b`` gives ``a`` and
    ``a.b``, so a submodule imported by name counts)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def script_layer() -> list[Path]:
    """runtime/ without runtime/platform/: the script API and the VM."""
    return sorted(p for p in (ROOT / "runtime").glob("*.py"))


@pytest.mark.parametrize("path", script_layer() + sorted((ROOT / "agents").rglob("*.py")),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_script_layer_does_not_import_the_platform(path):
    """Neither the script API and VM nor the behaviour scripts import runtime.platform."""
    bad = {m for m in imported_modules(path) if m == PLATFORM or m.startswith(PLATFORM + ".")}
    assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_platform_is_a_package_beside_the_script_layer():
    """The boundary test above sees modules on both sides (it can fail)."""
    assert (ROOT / "runtime" / "platform" / "transport.py").is_file()
    assert {p.name for p in script_layer()} >= {"vm.py", "robot.py", "neighbors.py"}
    assert not (ROOT / "runtime" / "realtime.py").exists()  # rtclock.py: no clash with world/
    f = ROOT / "runtime" / "platform" / "host.py"
    assert any(m.startswith(PLATFORM + ".") for m in imported_modules(f))

