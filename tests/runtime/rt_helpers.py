"""Helpers shared by the runtime tests: build VMs and LocalSwarms quickly."""
from __future__ import annotations

from typing import Callable

import numpy as np

from runtime import VM, LocalSwarm, Medium, Script, TickIn, VMConfig


class FnScript(Script):
    """A script whose hooks are plain functions (tests only)."""

    def __init__(self, init: Callable | None = None, step: Callable | None = None) -> None:
        self._init = init
        self._step = step

    def init(self, robot) -> None:
        if self._init:
            self._init(robot)

    def step(self, robot) -> None:
        if self._step:
            self._step(robot)


def make_swarm(xy, scripts, *, range_m: float = 4.0, loss: float = 0.0, seed: int = 0,
               config: VMConfig = VMConfig(), ids=None, kinematics: str = "static"
               ) -> LocalSwarm:
    xy = np.asarray(xy, dtype=float)
    n = len(xy)
    ids = list(range(n)) if ids is None else list(ids)
    if not isinstance(scripts, list):
        scripts = [scripts() for _ in range(n)]
    vms = [VM(ids[i], scripts[i], role="worker", seed=seed, params={}, localization=True,
              config=config) for i in range(n)]
    return LocalSwarm(vms, xy, np.zeros(n), Medium(range_m=range_m, loss=loss, seed=seed),
                      kinematics=kinematics)


def line(n: int, spacing: float = 1.0) -> np.ndarray:
    return np.column_stack((np.arange(n) * spacing, np.zeros(n)))




def lone_vm(rid: int = 0, config: VMConfig = VMConfig(), script: Script | None = None) -> VM:
    """A started VM with no neighbours, for driving by hand with ``tick``."""
    vm = VM(rid, script or Script(), role="worker", seed=0, params={}, localization=False,
            config=config)
    vm.start()
    return vm


def tick(vm: VM, step: int, inbox=(), dead=(), nbrs=()):
    """One step of ``vm`` at time step * dt; ``nbrs``: ids of neighbours 1 m ahead."""
    ids = np.array(nbrs, np.int32)
    dist = np.ones(len(ids), np.float32)
    return vm.tick(TickIn(step, step * vm.config.dt, None, ids, dist, np.zeros_like(dist),
                          list(inbox), list(dead)))
