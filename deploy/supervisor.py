"""The supervisor: run one swarm as OS processes over zenoh and return its summary.

``run(config, out_dir, ...)`` resolves the run config, opens the embedded zenoh router on
loopback (or uses an external one), writes ``config.json``, spawns the world
(``python -m world``) and the robot hosts with ``subprocess`` (each child in its own session,
so a terminal's Ctrl-C reaches only the supervisor, which then stops the run in order), relays
progress, and on the end, on Ctrl-C or on SIGTERM stops and reaps every child. By default
(``launch="fork"``) one ``python -m deploy.launcher`` imports everything once and forks the
hosts (start-up of hundreds of robot processes in seconds, not tens of seconds);
``launch="spawn"`` starts one ``python -m runtime.platform.host`` per host instead. Children's output goes
to ``OUT/logs/<name>.log``. Hosts, the launcher and the world also exit on their own if the
supervisor dies (they watch their parent).

Every ending leaves a ``summary.json`` whose reason names the cause: the world writes it, and
if the world could not (killed, crashed before writing) the supervisor writes it from the
recording so far (``world killed (signal 9)``, ...; docs/reliability.md). The children get the
run's secret (``runtime.platform.auth``) in their environment; control and progress are sealed with it.
The hosts also get zenoh's thread pools for a robot host (``ZENOH_RUNTIME`` =
``runtime.platform.transport.HOST_RUNTIME``) unless the supervisor's environment sets
``ZENOH_RUNTIME`` itself (``ZENOH_RUNTIME='()'``: zenoh's defaults).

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
import traceback
from typing import Callable

from runtime.platform import auth, keys, wire
from runtime.platform.transport import HOST_RUNTIME, RUNTIME_ENV, Transport, free_port
from world.config import resolve, split_hosts
from world.recording import write_config, write_summary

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


def _open_router(listen: str | None, lease: float | None = None,
                 peers: list[str] | None = None) -> tuple[str, Transport]:
    """Open the embedded router at ``listen`` (or the default), else on a free port; linked to
    the routers at ``peers``.

    Several runs may start at once (sweeps): a port found free can be taken meanwhile.
    """
    endpoint = listen or (router_endpoint() if not peers else router_endpoint(free_port()))
    for attempt in range(5):
        try:
            return endpoint, Transport.router(endpoint, lease=lease, peers=peers)
        except Exception:
            if attempt == 4:
                raise
            endpoint = router_endpoint(free_port())
    raise AssertionError("unreachable")


class _Children:
    """The processes of one run; stops and reaps them all, whatever happened."""

    def __init__(self, out_dir: str, key: str) -> None:
        self.logs = os.path.join(out_dir, "logs")
        os.makedirs(self.logs, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self.key = key
        # A pipe never written: a child given its read end (``--parent-fd``) sees its end of
        # file when this process dies (runtime.platform.supervised)
        self.alive_r, self.alive_w = os.pipe()

    def spawn(self, name: str, argv: list[str], host: bool = False,
              watch: bool = False) -> subprocess.Popen:
        """Start child ``name``; a robot ``host`` (or the launcher of hosts) gets zenoh's
        thread pools for a host (``HOST_RUNTIME``) unless this process's environment names
        its own; with ``watch`` it gets ``--parent-fd`` and the pipe's read end."""
        if watch:
            argv = [*argv, "--parent-fd", str(self.alive_r)]
        log = open(os.path.join(self.logs, f"{name}.log"), "wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1", **{auth.ENV: self.key})
        if host:
            env.setdefault(RUNTIME_ENV, HOST_RUNTIME)
        try:
            proc = subprocess.Popen(
                argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env,
                start_new_session=True, close_fds=True,
                pass_fds=(self.alive_r,) if watch else (),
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

    def close(self) -> None:
        for fd in (self.alive_r, self.alive_w):
            try:
                os.close(fd)
            except OSError:
                pass   # closed already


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
    routers: int = 1,
    host_routers: list[str] | None = None,
    should_stop: Callable[[], bool] | None = None,
    resume: bool = False,
) -> dict:
    """Run ``config`` (partial or full run config) as processes; returns the summary dict.

    ``pack`` VMs per host (default: the config's hosts, else :func:`default_pack`); ``router`` an external router
    endpoint (default: an embedded router on loopback at ``listen``, by default port 7447 if
    free, else any free port); ``progress(info)`` gets the world's
    progress messages (about 2 Hz); ``announce(endpoint)`` is called once the router is known.
    The summary's ``reason`` is ``"interrupted"`` after Ctrl-C. ``launch``: ``"fork"`` (one
    launcher process forks the hosts) or ``"spawn"`` (one fresh interpreter per host).

    A swarm split over several routers: ``routers`` embedded routers on loopback (the first as
    above, each other one linked to it), or ``host_routers``, the endpoints of running
    routers linked with each other. Either way the hosts are dealt to the routers in
    contiguous groups (:func:`world.config.split_hosts`), the world and the first group on the
    first router (``router`` with ``host_routers``). Without either, host entries of
    ``config`` that name their ``connect`` keep it.

    ``should_stop()`` is asked after every progress message (and every 0.25 s without one):
    once it is true the world is told to stop and the run ends as after Ctrl-C, its reason
    ``"interrupted"`` (as :func:`world.inprocess.run_inprocess`'s ``should_stop``).

    With ``world.checkpoint_every`` > 0 (lockstep) the world and the hosts checkpoint into
    ``out_dir`` (``world.checkpoint``); ``resume=True`` goes on from its checkpoint, which
    must be of this run with the same hosts (``world.checkpoint.same_run``; else
    ``world.checkpoint.CheckpointError``): the summary's ``wall_seconds`` then adds the
    earlier sessions', and their process logs move to ``logs.1``, ``logs.2``, ...
    """
    if launch not in LAUNCH_MODES:
        raise ValueError(f"launch: {launch!r}; accepted: {', '.join(LAUNCH_MODES)}")
    if isinstance(routers, bool) or not isinstance(routers, int) or routers < 1:
        raise ValueError(f"routers: {routers!r}; accepted: integers >= 1")
    if routers > 1 and (router or host_routers):
        raise ValueError("routers: embedded routers only without router/host_routers; accepted: "
                         "routers=1 with an external router")
    if pack is None and "hosts" not in config:
        pack = default_pack(len(config.get("robots") or ()), clock=config.get("clock") or "lockstep")
    cfg = resolve(config, pack=pack)
    py = python or sys.executable
    os.makedirs(out_dir, exist_ok=True)
    if resume:
        cfg["run"] = _checkpoint_of(cfg, out_dir)["config"]["run"]
        _keep_logs(out_dir)
    else:  # a fresh run holds no one else's checkpoint
        from world import checkpoint

        checkpoint.remove(out_dir, [h["name"] for h in cfg["hosts"]])
    summary_path = os.path.join(out_dir, "summary.json")
    if os.path.exists(summary_path):
        os.remove(summary_path)  # an earlier run's: this run's ending writes its own
    restore = _sigterm_as_interrupt()
    key = auth.new_key()
    sealer = auth.Sealer(bytes.fromhex(key))
    rejects = auth.Rejects("supervisor")
    children = _Children(out_dir, key)
    tx = None
    more: list[Transport] = []  # the embedded routers after the first
    interrupted = False
    crashed: str | None = None
    try:
        if router:
            connect = router
            tx = Transport.client(connect, zenoh_config)
        else:
            connect, tx = _open_router(listen, cfg["world"]["lease"])
            host_routers = [connect]
            for _ in range(routers - 1):
                endpoint, extra_router = _open_router(None, cfg["world"]["lease"], peers=[connect])
                more.append(extra_router)
                host_routers.append(endpoint)
        if announce is not None:
            announce(connect)
        cfg["zenoh"] = {"connect": connect}
        if host_routers and host_routers != [connect]:
            cfg["hosts"] = split_hosts(cfg["hosts"], host_routers)
        path = os.path.join(os.path.abspath(out_dir), "config.json")
        write_config(out_dir, cfg)
        prog = tx.subscribe(keys.progress(cfg["run"]))

        def control(msg: dict) -> None:
            tx.put(keys.control(cfg["run"]), sealer.seal("control", wire.pack(msg)))

        extra = (["--zenoh-config", zenoh_config] if zenoh_config else []) + \
            (["--resume"] if resume else [])
        world = children.spawn("world", [py, "-m", "world", "--config", path,
                                         "--startup-timeout", str(startup_timeout), *extra],
                               watch=True)
        if launch == "fork":
            children.spawn("launcher", [py, "-m", "deploy.launcher", "--config", path, "--hosts",
                                        ",".join(h["name"] for h in cfg["hosts"]), *extra], host=True)
        else:
            for h in cfg["hosts"]:
                children.spawn(h["name"], [py, "-m", "runtime.platform.host", "--config", path,
                                           "--host", h["name"], *extra], host=True)
        started = False
        failed: str | None = None
        sent = asked = -1e9
        stop_asked = False
        try:
            while world.poll() is None:
                msg = prog.recv(timeout=0.25)
                info = None if msg is None else _progress(sealer, rejects, msg[1])
                if info is not None:
                    started = True
                    if progress is not None:
                        progress(info)
                children.alive()  # reaps hosts that exited (a killed robot is no zombie)
                if should_stop is not None and (stop_asked or should_stop()):
                    stop_asked = True
                    now = _time.monotonic()
                    if now - asked >= 1.0:  # again until the world ends: a put can be lost
                        control({"cmd": "stop"})
                        asked = now
                    continue
                if not started:
                    failed = failed or _failed_host(children, cfg)
                    now = _time.monotonic()
                    if failed and now - sent >= 1.0:  # the world would wait until its timeout
                        # Repeated until the world ends: a host can fail before the world
                        # has subscribed to control, and a put nobody hears is lost.
                        control({"cmd": "stop", "reason": failed})
                        sent = now
        except KeyboardInterrupt:
            interrupted = True
            control({"cmd": "stop"})
            _wait_exit(world, STOP_GRACE)
        except Exception as exc:  # a bug here: the world still ends the run and says why
            traceback.print_exc()
            crashed = f"supervisor crashed: {type(exc).__name__}: {exc}"
            control({"cmd": "stop", "reason": crashed})
            _wait_exit(world, STOP_GRACE)
        children.stop(grace=STOP_GRACE if not interrupted else KILL_GRACE)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        try:
            children.stop(grace=0.0)
            children.close()
        finally:
            for t in [*more, tx]:
                if t is not None:
                    t.close()
            restore()
    return _summary(out_dir, cfg, children, interrupted, crashed, rejects)


def resumable(config: dict, out_dir: str, pack: int | None = None) -> bool:
    """Whether ``out_dir`` holds a checkpoint of the run ``config`` packed ``pack`` VMs per
    host (as :func:`run` packs it: then ``run(config, out_dir, pack=pack, resume=True)``
    goes on from it)."""
    from world import checkpoint

    if pack is None and "hosts" not in config:
        pack = default_pack(len(config.get("robots") or ()), clock=config.get("clock") or "lockstep")
    try:
        _checkpoint_of(resolve(config, pack=pack), out_dir)
    except checkpoint.CheckpointError:
        return False
    return True


def _checkpoint_of(cfg: dict, out_dir: str) -> dict:
    """The header of ``out_dir``'s checkpoint of the run ``cfg``; raises CheckpointError."""
    from world import checkpoint

    head = checkpoint.header(out_dir)
    if not checkpoint.same_run(head["config"], cfg):
        raise checkpoint.CheckpointError(
            f"{os.path.join(out_dir, checkpoint.FILE)}: the checkpoint of another run (or of "
            "other hosts); accepted: the config and packing it was written with")
    return head


def _keep_logs(out_dir: str) -> None:
    """The earlier session's process logs to ``logs.N`` (the first free N): a resumed run's
    processes write ``logs/`` afresh."""
    logs = os.path.join(out_dir, "logs")
    if os.path.isdir(logs):
        n = 1
        while os.path.exists(f"{logs}.{n}"):
            n += 1
        os.rename(logs, f"{logs}.{n}")


def _progress(sealer: auth.Sealer, rejects: auth.Rejects, data: bytes) -> dict | None:
    """The world's progress message in ``data``, checked; None (counted) if it is not one."""
    body = sealer.open("progress", data)
    if body is None:
        rejects.add("progress", "unauthenticated")
        return None
    try:
        info = wire.unpack(body, "progress")
    except wire.WireError as exc:
        rejects.add("progress", "malformed", str(exc))
        return None
    for k in ("t", "time", "robots", "rsps"):
        v = info.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            rejects.add("progress", "malformed", f"progress.{k}: expected a number")
            return None
    if not isinstance(info.get("states"), dict):
        rejects.add("progress", "malformed", "progress.states: expected a map")
        return None
    return info


def _lost_in(out_dir: str) -> list[int]:
    """Robots the recording's ``lost`` events name."""
    lost: set[int] = set()
    try:
        with open(os.path.join(out_dir, "events.jsonl")) as f:
            for line in f:
                if '"kind":"lost"' in line:
                    try:
                        lost.add(int(json.loads(line)["robot"]))
                    except (ValueError, KeyError, TypeError):
                        pass  # a line cut by the kill
    except OSError:
        pass
    return sorted(lost)


def _wait_exit(p: subprocess.Popen, grace: float) -> None:
    end = _time.monotonic() + grace
    while p.poll() is None and _time.monotonic() < end:
        _time.sleep(0.05)


def _summary(out_dir: str, cfg: dict, children: _Children, interrupted: bool,
             crashed: str | None, rejects: auth.Rejects) -> dict:
    """The run's summary: the world's ``summary.json`` (with what the supervisor dropped
    added), or, when the world wrote none, one written here from the recording so far whose
    reason names the cause."""
    path = os.path.join(out_dir, "summary.json")
    if os.path.exists(path):
        with open(path) as f:
            summary = json.load(f)
        if rejects.counts:
            summary["rejected"] = auth.merge(summary.get("rejected") or {}, rejects.counts)
            with open(path, "w") as f:
                json.dump(summary, f, indent=1)
                f.write("\n")
        return summary
    world = children.procs.get("world")
    code = world.returncode if world is not None else None
    if crashed:
        reason = crashed
    elif code is not None and code < 0 and not (interrupted and code == -signal.SIGTERM):
        reason = f"world killed (signal {-code})"
    elif interrupted:
        reason = "interrupted"
    elif code is None:
        reason = "world did not start"
    else:
        reason = f"world exited with code {code} without a summary (see logs/world.log)"
    lost = _lost_in(out_dir)
    summary = {"completed": False, "reason": reason, "robots": len(cfg["robots"]),
               "lost": lost, "degraded": bool(lost), "rejected": rejects.counts}
    if os.path.exists(os.path.join(out_dir, "trajectory.csv")):
        return write_summary(out_dir, summary)  # digest and metrics of what was recorded
    with open(path, "w") as f:
        json.dump(summary, f, indent=1)
        f.write("\n")
    return summary
