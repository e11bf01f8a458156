"""The bench's fixed scenarios, each with a fixed seed.

A scenario is a swarm (a shipped mission with its worker and guide counts), a mode and a
group. Modes:

- ``process``: one robot VM per host process, over zenoh (the platform's default);
- ``packed``: K VMs per host process (K from :func:`default_pack` unless the scenario or the
  command line gives one);
- ``inprocess``: the whole swarm in one process, no zenoh (``world.inprocess``);
- ``localsim``: the CP propagation experiment on ``runtime.localsim`` (stigmergy only);
- ``realtime``: every robot process on its own 10 Hz wall clock (``"clock": "realtime"``),
  for ``REALTIME_STEPS`` periods (60 s) unless ``--steps`` says otherwise;
- ``realtime-packed``: the same with K VMs per host process (K as for ``packed``), each host
  on its own 10 Hz clock.

Groups: ``main`` (the scenarios with the platform's targets, ``bench.suite.TARGETS``) and ``scale`` (steps/s and memory against the robot
count, per mode). Selecting a group name selects all its scenarios; ``all`` selects both.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

SEED = 1
DT = 0.1  # s per control step (the run config's default)
WARMUP_STEPS = 20  # steps run before the measured window (caches, first allocation round)
STEPS = 200  # measured steps per scenario, unless --steps says otherwise
REALTIME_STEPS = 600  # periods of the real-time scenario (60 s at dt), unless --steps says otherwise
SCALE_COUNTS = (50, 100, 300, 1000, 2000, 5000)
MODES = ("process", "packed", "inprocess", "localsim", "realtime", "realtime-packed")


def guides_for(workers: int) -> int:
    """Guides for a scale-table swarm: the paper's ratio (4 per 50, 16 per 300, 32 per 1000)."""
    return {50: 4, 100: 8, 300: 16, 1000: 32, 2000: 64, 5000: 128}.get(
        workers, max(4, int(round(workers / 31.25))))


def default_pack(robots: int, cores: int | None = None, clock: str = "lockstep") -> int:
    """VMs per host process in packed mode: the supervisor's packed default, its
    ``HOSTS_PER_CORE[clock]`` host processes per core, whatever the robot count (the
    supervisor packs only big swarms by itself; a packed scenario packs always)."""
    from deploy.supervisor import HOSTS_PER_CORE

    cores = cores or os.cpu_count() or 1
    return max(1, math.ceil(robots / (HOSTS_PER_CORE[clock] * cores)))


@dataclass(frozen=True)
class Scenario:
    """One benchmark configuration; ``robots`` = workers + guides."""

    name: str
    mode: str
    workers: int
    guides: int
    group: str = "main"
    mission: str = "clover-50"  # shipped mission whose counts are overridden
    pack: int | None = None  # packed mode: None = default_pack(robots)
    description: str = ""
    script: str | None = None  # set: every robot runs this script, no mission (ad-hoc swarms)
    world: tuple[tuple[str, object], ...] = ()  # run config "world" fields to override

    @property
    def robots(self) -> int:
        return self.workers + self.guides

    def pack_size(self, override: int | None = None) -> int:
        if self.mode not in ("packed", "realtime-packed"):
            return 1
        clock = "realtime" if self.mode.startswith("realtime") else "lockstep"
        return override or self.pack or default_pack(self.robots, clock=clock)

    def key(self, pack_override: int | None = None) -> tuple:
        """What makes two scenarios the same measurement (shared between groups)."""
        return (self.mode, self.mission, self.script, self.workers, self.guides,
                self.pack_size(pack_override))


def adhoc(robots: list[int], modes: list[str], script: str) -> list[Scenario]:
    """Ad-hoc swarms: ``script`` on every robot, placed as docs/algorithm.md says ("Placement
    and experiments")."""
    return [Scenario(f"{script.rsplit(':', 1)[-1].lower()}-{n}-{mode}", mode, n, 0, group="adhoc",
                     mission="", script=script, description=f"{script} on {n} robots, {mode}")
            for n in robots for mode in modes]


def _main() -> list[Scenario]:
    return [
        Scenario("clover-50-process", "process", 50, 4,
                 description="clover, 50 workers + 4 guides, one process per robot"),
        Scenario("clover-300-process", "process", 300, 16,
                 description="clover, 300 workers + 16 guides, one process per robot"),
        Scenario("clover-300-packed", "packed", 300, 16,
                 description="clover, 300 workers + 16 guides, packed host processes"),
        Scenario("clover-1000-packed", "packed", 1000, 32,
                 description="clover, 1000 workers + 32 guides, packed host processes"),
        Scenario("cpprop-5000", "localsim", 5000, 4, mission="",
                 description="CP propagation experiment, 5000 workers + 4 guides, whole run"),
        Scenario("realtime-300", "realtime", 300, 0, mission="",
                 script="agents.examples.aggregate:Aggregate",
                 description="300 robot processes, each on its own 10 Hz clock (aggregation)"),
        Scenario("realtime-300-packed", "realtime-packed", 300, 0, mission="",
                 script="agents.examples.aggregate:Aggregate",
                 description="300 robots in packed host processes, each host on its own 10 Hz clock"),
    ]


def _scale() -> list[Scenario]:
    out = []
    for n in SCALE_COUNTS:
        for mode in ("process", "packed", "inprocess"):
            out.append(Scenario(f"scale-{n}-{mode}", mode, n, guides_for(n), group="scale",
                                description=f"clover, {n} workers + {guides_for(n)} guides, {mode}"))
    return out


SCENARIOS: dict[str, Scenario] = {s.name: s for s in _main() + _scale()}
GROUPS: dict[str, list[str]] = {
    "main": [s.name for s in _main()],
    "scale": [s.name for s in _scale()],
}
GROUPS["all"] = GROUPS["main"] + GROUPS["scale"]


class UnknownScenario(ValueError):
    """A name that is neither a scenario nor a group (one-line message)."""


def select(names: list[str] | None) -> list[Scenario]:
    """Scenarios for names and group names, in order, without repeats (default: ``all``)."""
    picked: list[str] = []
    for name in names or ["all"]:
        if name in GROUPS:
            picked.extend(GROUPS[name])
        elif name in SCENARIOS:
            picked.append(name)
        else:
            raise UnknownScenario(
                f"scenario {name!r}: unknown; accepted: a group ({', '.join(GROUPS)}) or one of "
                f"{', '.join(SCENARIOS)}")
    seen: set[str] = set()
    return [SCENARIOS[n] for n in picked if not (n in seen or seen.add(n))]
