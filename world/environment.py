"""The software and hardware a run or a benchmark ran on, recorded with its results.

Float results (and so ``trajectory_sha256``) are bit-identical between runs of one commit on
the same machine with the same library versions, whatever the mode or packing; another CPU
(another SIMD level picks other numpy kernels) or another numpy, scipy or pymunk build may
round differently. :func:`environment` is what ``config.json`` (``"environment"``) and the
bench's JSON records carry, so two digests are compared only where these fields match
(``DIGEST_KEYS``) and two benchmark figures only where the machine is the same too
(``BENCH_KEYS``: also the cores and the memory; :func:`differences`).
Versions are read from the installed distributions' metadata: nothing is imported for it (no
zenoh outside ``runtime/platform/transport.py``, no scipy in a process that does not use it).
``source`` fingerprints the code a run's results depend on (:func:`source`), so a sweep's
report can say whether all its runs ran the same controller and simulator.
"""
from __future__ import annotations

import hashlib
import os
import platform
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

#: the project's root (the parent of world/)
ROOT = Path(__file__).resolve().parents[1]
#: the code a run's results depend on: the scripts and missions, the runtime, the world
SOURCE_DIRS = ("agents", "runtime", "world")
SOURCE_SUFFIXES = (".py", ".toml")

#: distribution name -> the key it is recorded under
PACKAGES = {"numpy": "numpy", "scipy": "scipy", "pymunk": "pymunk", "eclipse-zenoh": "zenoh",
            "msgpack": "msgpack"}
# numpy's SIMD feature names, best first, per architecture family
_SIMD_ORDER = ("AVX512_SPR", "AVX512_ICL", "AVX512_CNL", "AVX512_CLX", "AVX512_KNM",
               "AVX512_KNL", "AVX512_SKX", "AVX512F", "AVX2", "FMA3", "AVX", "SSE42", "SSE41",
               "SSSE3", "SSE3", "SSE2", "SSE",
               "SVE", "ASIMDFHM", "ASIMDDP", "ASIMDHP", "ASIMD", "NEON",
               "VSX4", "VSX3", "VSX2", "VSX", "VXE2", "VXE", "VX")


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("model name", "Processor", "cpu model")):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _numpy_cpu_features() -> dict[str, bool]:
    try:  # numpy 2 moved the extension module to numpy._core
        from numpy._core import _multiarray_umath as umath
    except ImportError:
        from numpy.core import _multiarray_umath as umath  # type: ignore[no-redef]
    return dict(getattr(umath, "__cpu_features__", {}))


def _memory_gib() -> float | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    return round(int(line.split()[1]) / 2**20, 1)
    except (OSError, ValueError, IndexError):
        pass
    return None


def _git_commit(root: Path) -> str | None:
    """The checkout's commit (12 hex digits), "+" when the source dirs have changes; None
    outside a git checkout or without git."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()

    try:
        commit = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--", *SOURCE_DIRS)
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+" if dirty else "") if commit else None


@lru_cache(maxsize=1)
def source(root: Path = ROOT) -> dict[str, Any]:
    """``{"sha256", "files", "git"}``: the SHA-256 over the paths and bytes of every ``.py``
    and ``.toml`` file under agents/, runtime/ and world/ (sorted by path), how many there
    are, and the git commit they were read at (None outside a checkout). Two runs with the
    same ``sha256`` ran the same scripts, missions, runtime and physics, whatever the commit."""
    h = hashlib.sha256()
    files = sorted(p for d in SOURCE_DIRS if (root / d).is_dir() for p in (root / d).rglob("*")
                   if p.suffix in SOURCE_SUFFIXES and p.is_file()
                   and "__pycache__" not in p.parts)
    for p in files:
        rel = p.relative_to(root).as_posix().encode()
        data = p.read_bytes()
        h.update(len(rel).to_bytes(4, "big") + rel + len(data).to_bytes(8, "big") + data)
    return {"sha256": h.hexdigest(), "files": len(files), "git": _git_commit(root)}


#: what the floats of a run depend on: two digests are compared only where these match
DIGEST_KEYS = ("python", *PACKAGES.values(), "machine", "cpu", "simd", "openblas_coretype")
#: what a benchmark figure depends on besides the code: the digest's and the machine's size
BENCH_KEYS = (*DIGEST_KEYS, "cores", "memory_gib")


@lru_cache(maxsize=1)
def environment() -> dict[str, Any]:
    """``{"python", "numpy", "scipy", "pymunk", "zenoh", "msgpack", "machine", "cpu", "simd",
    "cpu_features", "openblas_coretype", "cores", "memory_gib", "kernel", "source"}``:
    versions (None when not installed), the CPU model, the best SIMD level numpy uses on it,
    every SIMD feature numpy found on it, the logical CPUs, the memory (GiB), the kernel
    release and the code's fingerprint (:func:`source`)."""
    env: dict[str, Any] = {"python": platform.python_version()}
    env.update({key: _version(dist) for dist, key in PACKAGES.items()})
    feats = _numpy_cpu_features()
    have = sorted(k for k, v in feats.items() if v)
    env["machine"] = platform.machine()
    env["cpu"] = _cpu_model()
    env["simd"] = next((k for k in _SIMD_ORDER if feats.get(k)), None)
    env["cpu_features"] = have
    env["openblas_coretype"] = os.environ.get("OPENBLAS_CORETYPE")
    env["cores"] = os.cpu_count()
    env["memory_gib"] = _memory_gib()
    env["kernel"] = platform.release()
    env["source"] = source()
    return env


def differences(a: dict, b: dict, keys: tuple[str, ...] = BENCH_KEYS) -> list[str]:
    """``"key: A vs B"`` for every field of ``keys`` where environments ``a`` and ``b``
    differ (a field one of them lacks counts as different): empty when they compare."""
    missing = "(not recorded)"
    return [f"{k}: {a.get(k, missing)} vs {b.get(k, missing)}" for k in keys
            if a.get(k, missing) != b.get(k, missing)]
