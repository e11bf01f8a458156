"""The supervisor: run one swarm as OS processes over zenoh and return its summary.

``run(config, out_dir, ...)`` resolves the run config, opens the embedded zenoh router on
loopback (or uses an external one), writes ``config.json``, spawns the world
(``python -m world``) and the robot hosts with ``subprocess`` (each child in its own session,
so a terminal's Ctrl-C reaches only the supervisor, which then stops the run in order), relays
progress, and on the end, on Ctrl-C or on SIGTERM stops and reaps every child. By default
(``launch="fork"``) one ``python -m deploy.launcher`` imports everything once and forks the
hosts (start-up of hundreds of robot processes in seconds, not tens of seconds);
``launch="spawn"`` starts one ``python -m runtime.host`` per host instead. Children's output goes
to ``OUT/logs/<name>.log``. Hosts, the launcher and the world also exit on their own if the
supervisor dies (they watch their parent).

The sweep runner calls :func:`run` from worker processes; ``smartswarm run`` is a thin CLI on it.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time as _time
from typing import Callable

from runtime import keys, wire
from runtime.transport import Transport, free_port
from world.config import resolve
from world.recording import write_config

DEFAULT_PORT = 7447
PROCESSES_PER_CORE = 128  # robots per core that still get one process each by default
HOSTS_PER_CORE = {"lockstep": 1, "realtime": 2}  # host processes per core when packing by default
STOP_GRACE = 10.0  # s the world gets to flush after a stop request
KILL_GRACE = 3.0  # s between SIGTERM and SIGKILL
LAUNCH_MODES = ("fork", "spawn")

Progress = Callable[[dict], None]


def default_pack(robots: int, cores: int | None = None, clock: str = "lockstep") -> int:
    """VMs per host process when the caller gives none: 1 (one process per robot) up to
    ``PROCESSES_PER_CORE`` robots per core, else ``HOSTS_PER_CORE[clock]`` host processes per
    core.

    Why: a robot process costs its own interpreter's memory and a wake-up per step, so a few
    hundred of them saturate a small machine. In lockstep the hosts step in parallel and the
    world waits for all of them: one host per core keeps every core busy, and every host more
    routes the world's state again and adds messages and switches. In real time a host must
    step all its VMs within one period, and smaller hosts finish sooner. The measurements
    behind both numbers are in bench/README.md ("Packing").
    """
    if clock not in HOSTS_PER_CORE:
        raise ValueError(f"clock: {clock!r}; accepted: {', '.join(HOSTS_PER_CORE)}")
    cores = cores or os.cpu_count() or 1
    if robots <= PROCESSES_PER_CORE * cores:
        return 1
    return -(-robots // (HOSTS_PER_CORE[clock] * cores))


def router_endpoint(port: int | None = None) -> str:
    """``tcp/127.0.0.1:<port>``: the default port if free, else any free port."""
    if port is None:
        try:
            import socket

            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                s.bind(("127.0.0.1", DEFAULT_PORT))
            port = DEFAULT_PORT
        except OSError:
            port = free_port()
    return f"tcp/127.0.0.1:{port}"


def _open_router(listen: str | None) -> tuple[str, Transport]:
    """Open the embedded router at ``listen`` (or the default), else on a free port.

    Several runs may start at once (sweeps): a port found free can be taken meanwhile.
    """
    endpoint = listen or router_endpoint()
    for attempt in range(5):
        try:
            return endpoint, Transport.router(endpoint)
        except Exception:
            if attempt == 4:
                raise
            endpoint = router_endpoint(free_port())
    raise AssertionError("unreachable")


class _Children:
    """The processes of one run; stops and reaps them all, whatever happened."""

    def __init__(self, out_dir: str) -> None:
        self.logs = os.path.join(out_dir, "logs")
        os.makedirs(self.logs, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}

    def spawn(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = open(os.path.join(self.logs, f"{name}.log"), "wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        try:
            proc = subprocess.Popen(
                argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
                start_new_session=True, close_fds=True,
            )
        finally:
            log.close()  # the child holds its own descriptor
        self.procs[name] = proc
        return proc

    def alive(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is None]

    def stop(self, grace: float) -> None:
        """Wait ``grace`` s for the children to exit, then SIGTERM, then SIGKILL; reap all."""
        end = _time.monotonic() + grace
        while self.alive() and _time.monotonic() < end:
            _time.sleep(0.05)
        for sig, wait in ((signal.SIGTERM, KILL_GRACE), (signal.SIGKILL, KILL_GRACE)):
            left = self.alive()
            if not left:
                break
            for n in left:
                _signal_group(self.procs[n], sig)
            end = _time.monotonic() + wait
            while self.alive() and _time.monotonic() < end:
                _time.sleep(0.05)
        for p in self.procs.values():
            try:
                p.wait(timeout=KILL_GRACE)
            except subprocess.TimeoutExpired:
                pass
            # Anything left in a child's process group (it leads its own) goes too.
            if p.returncode is not None:
                _signal_group(p, signal.SIGKILL)


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    """``sig`` to the process group of child ``p`` (it leads its own session)."""
    try:
        if p.returncode is None:
            p.send_signal(sig)
        os.killpg(p.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _failed_host(children: _Children, cfg: dict) -> str | None:
    """Why the run cannot start: a host process (or the launcher) that already exited, else
    None."""
    for h in cfg["hosts"]:
        p = children.procs.get(h["name"])
        if p is not None and p.poll() is not None:
            return f"host {h['name']} exited with code {p.returncode} at startup (see logs/{h['name']}.log)"
    launcher = children.procs.get("launcher")
    if launcher is not None:
        try:
            with open(os.path.join(children.logs, "exits.jsonl")) as f:
                first = f.readline()
            if first.endswith("\n"):
                ex = json.loads(first)
                return (f"host {ex['host']} exited with code {ex['code']} at startup "
                        f"(see logs/{ex['host']}.log)")
        except (OSError, ValueError, KeyError):
            pass
        if launcher.poll() is not None:
            return f"the launcher exited with code {launcher.returncode} at startup (see logs/launcher.log)"
    return None


def _sigterm_as_interrupt() -> Callable[[], None]:
    """Treat SIGTERM like Ctrl-C while a run is going on; returns the restore function.

    After the run is stopped and its children reaped, restoring re-delivers a SIGTERM that
    came, so the caller (e.g. a sweep worker) still ends as it would have.
    """
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    got = []

    def handler(*_: object) -> None:
        got.append(True)
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)

    def restore() -> None:
        signal.signal(signal.SIGTERM, old)
        if got:
            os.kill(os.getpid(), signal.SIGTERM)

    return restore


def run(
    config: dict,
    out_dir: str,
    *,
    pack: int | None = None,
    router: str | None = None,
    listen: str | None = None,
    zenoh_config: str | None = None,
    progress: Progress | None = None,
    announce: Callable[[str], None] | None = None,
    startup_timeout: float = 120.0,
    python: str | None = None,
    launch: str = "fork",
) -> dict:
    """Run ``config`` (partial or full run config) as processes; returns the summary dict.

    ``pack`` VMs per host (default: the config's hosts, else :func:`default_pack`); ``router`` an external router
    endpoint (default: an embedded router on loopback at ``listen``, by default port 7447 if
    free, else any free port); ``progress(info)`` gets the world's
    progress messages (about 2 Hz); ``announce(endpoint)`` is called once the router is known.
    The summary's ``reason`` is ``"interrupted"`` after Ctrl-C. ``launch``: ``"fork"`` (one
    launcher process forks the hosts) or ``"spawn"`` (one fresh interpreter per host).
    """
    if launch not in LAUNCH_MODES:
        raise ValueError(f"launch: {launch!r}; accepted: {', '.join(LAUNCH_MODES)}")
    if pack is None and "hosts" not in config:
        pack = default_pack(len(config.get("robots") or ()), clock=config.get("clock") or "lockstep")
    cfg = resolve(config, pack=pack)
    py = python or sys.executable
    os.makedirs(out_dir, exist_ok=True)
    restore = _sigterm_as_interrupt()
    children = _Children(out_dir)
    tx = None
    interrupted = False
    try:
        if router:
            connect = router
            tx = Transport.client(connect, zenoh_config)
        else:
            connect, tx = _open_router(listen)
        if announce is not None:
            announce(connect)
        cfg["zenoh"] = {"connect": connect}
        path = os.path.join(os.path.abspath(out_dir), "config.json")
        write_config(out_dir, cfg)
        prog = tx.subscribe(keys.progress(cfg["run"]))
        extra = ["--zenoh-config", zenoh_config] if zenoh_config else []
        world = children.spawn("world", [py, "-m", "world", "--config", path,
                                         "--startup-timeout", str(startup_timeout), *extra])
        if launch == "fork":
            children.spawn("launcher", [py, "-m", "deploy.launcher", "--config", path, "--hosts",
                                        ",".join(h["name"] for h in cfg["hosts"]), *extra])
        else:
            for h in cfg["hosts"]:
                children.spawn(h["name"], [py, "-m", "runtime.host", "--config", path,
                                           "--host", h["name"], *extra])
        started = False
        failed: str | None = None
        sent = -1e9
        try:
            while world.poll() is None:
                msg = prog.recv(timeout=0.25)
                if msg is not None:
                    started = True
                    try:
                        info = wire.unpack(msg[1], "progress")
                    except wire.WireError:
                        continue
                    if progress is not None:
                        progress(info)
                children.alive()  # reaps hosts that exited (a killed robot is no zombie)
                if not started:
                    failed = failed or _failed_host(children, cfg)
                    now = _time.monotonic()
                    if failed and now - sent >= 1.0:  # the world would wait until its timeout
                        # Repeated until the world ends: a host can fail before the world
                        # has subscribed to control, and a put nobody hears is lost.
                        tx.put(keys.control(cfg["run"]), wire.pack({"cmd": "stop", "reason": failed}))
                        sent = now
        except KeyboardInterrupt:
            interrupted = True
            tx.put(keys.control(cfg["run"]), wire.pack({"cmd": "stop"}))
            deadline = _time.monotonic() + STOP_GRACE
            while world.poll() is None and _time.monotonic() < deadline:
                _time.sleep(0.05)
        children.stop(grace=STOP_GRACE if not interrupted else KILL_GRACE)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        try:
            children.stop(grace=0.0)
        finally:
            if tx is not None:
                tx.close()
            restore()
    summary_path = os.path.join(out_dir, "summary.json")
    if os.path.exists(summary_path):
        with open(summary_path) as f:
            summary = json.load(f)
    else:
        code = children.procs["world"].returncode if "world" in children.procs else None
        summary = {"completed": False, "reason": "interrupted" if interrupted else f"world exited with {code}",
                   "robots": len(cfg["robots"])}
    return summary
