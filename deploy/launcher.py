"""The forking launcher: ``python -m deploy.launcher --config OUT/config.json --hosts h0,h1,...``.

Start-up of a few hundred robot processes is dominated by each one starting Python and
importing numpy, the runtime and the scripts (bench/README.md has the figures). The launcher does that once, then ``os.fork()``s one child per host;
each child only builds its VMs, opens its own zenoh session (never one opened before the fork:
the launcher opens none) and runs :func:`runtime.platform.host.run_host`, exactly as
``python -m runtime.platform.host`` would. A child's command line reads
``python -m runtime.platform.host --config ... --host NAME`` (rewritten in place, for ``ps`` and the
bench's process roles) and its output goes to ``OUT/logs/NAME.log``.

At most ``STARTING_PER_CORE`` hosts per core are starting at any time (a child says it is
up, liveliness token declared, with one byte on a pipe): hundreds of processes starting at
once only thrash the caches and starve the fork loop. The launcher stays as the children's
parent (each child in a session of its own, as a spawned host): it reaps them and appends one line per exit to
``OUT/logs/exits.jsonl`` (``{"host", "code"}``; the supervisor reads it to notice a host that
failed at start-up), forwards SIGTERM/SIGINT to them, and when its own parent (the supervisor)
dies it terminates them and exits. The children watch their parent (this launcher) as every
host does, so a SIGKILLed launcher leaves no robot behind either. It exits when every child
has.
"""
from __future__ import annotations

import argparse
import ctypes
import gc
import json
import os
import select
import signal
import sys
import time
import traceback
from typing import TextIO

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # no BLAS thread pool to fork with

POLL = 0.1  # s between reaps and parent checks
TERM_GRACE = 3.0  # s the children get after SIGTERM before SIGKILL
STARTING_PER_CORE = 16  # hosts starting at once, per core
STALL = 2.0  # s without a host coming up after which the next ones start anyway
REALTIME_HOST_NICE = 5  # real-time hosts run this much nicer than the world and the router


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m deploy.launcher", description=__doc__.split("\n")[0])
    p.add_argument("--config", required=True, help="the run's config.json")
    p.add_argument("--hosts", required=True, help="comma-separated host names of the config")
    p.add_argument("--zenoh-config", default=None, help="a zenoh JSON5 config file for the hosts")
    p.add_argument("--resume", action="store_true",
                   help="every host goes on from its share of the out dir's checkpoint")
    return p.parse_args(argv)


def set_cmdline(args: list[str]) -> bool:
    """Rewrite this process's ``/proc/self/cmdline`` in place (truncated to the original
    length); False where that is not possible."""
    try:
        with open("/proc/self/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        start, end = int(fields[45]), int(fields[46])  # arg_start, arg_end (proc(5) 48, 49)
    except (OSError, IndexError, ValueError):
        return False
    size = end - start
    if size <= 1:
        return False
    new = "\0".join(args).encode()[: size - 1] + b"\0"
    ctypes.memmove(start, new + b"\0" * (size - len(new)), size)
    return True


def preload(cfg: dict, hosts: set[str]) -> None:
    """Import what the hosts will need: the runtime and every script of their robots."""
    import runtime.platform.host  # noqa: F401  (runtime, VM, wire, numpy)
    from runtime.platform.hostcore import ScriptError, load_script

    mine = {int(r) for h in cfg["hosts"] if h["name"] in hosts for r in h["robots"]}
    for spec in sorted({r["script"] for r in cfg["robots"] if int(r["id"]) in mine}):
        try:
            load_script(spec)
        except ScriptError:
            pass  # the host child reports it itself (exit code 2, in its log)


def _child(cfg: dict, name: str, config_path: str, zenoh_config: str | None, logs: str,
           up: int, resume: bool = False) -> int:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    # With the scheduler's autogroups (the Linux default) a session gets one share of the
    # CPU, whatever its number of processes. Lockstep: each host in a session of its own,
    # as a host spawned by the supervisor is (left in the launcher's session, the hosts
    # together got one process's share on a busy machine). Real time: the hosts stay in the
    # launcher's session, so that the world and the router (each a session of its own),
    # which carry every host, keep their share however many hosts wake ten times a second;
    # the nice value does the same where autogroups are off.
    if cfg.get("clock") == "realtime":
        os.nice(REALTIME_HOST_NICE)
    else:
        os.setsid()
    extra = (["--zenoh-config", zenoh_config] if zenoh_config else []) + (["--resume"] if resume else [])
    set_cmdline([sys.executable, "-m", "runtime.platform.host", "--config", config_path, "--host", name, *extra])
    fd = os.open(os.path.join(logs, f"{name}.log"), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    from runtime.platform.host import run_host

    def ready() -> None:
        try:
            os.write(up, b".")  # one byte to the launcher: this host is up
        except OSError:
            pass  # the launcher has forked every host already and closed its end
        os.close(up)

    return run_host(cfg, name, zenoh_config=zenoh_config, ready=ready,
                    out_dir=os.path.dirname(config_path), resume=resume)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from runtime.platform.host import read_config

    cfg = read_config(args.config, "launcher: --config")
    if cfg is None:
        return 2
    names = [h for h in args.hosts.split(",") if h]
    known = {h["name"] for h in cfg["hosts"]}
    unknown = [h for h in names if h not in known]
    if unknown:
        print(f"launcher: --hosts: {unknown[0]!r} not in config", file=sys.stderr)
        return 2
    logs = os.path.join(os.path.dirname(os.path.abspath(args.config)), "logs")
    os.makedirs(logs, exist_ok=True)
    exits = open(os.path.join(logs, "exits.jsonl"), "w")
    from runtime.platform.supervised import Supervisor  # after OPENBLAS_NUM_THREADS is set

    parent = Supervisor()
    stop: list[int] = []
    signal.signal(signal.SIGTERM, lambda s, _f: stop.append(s))
    signal.signal(signal.SIGINT, lambda s, _f: stop.append(s))
    t0 = time.perf_counter()
    preload(cfg, set(names))
    t_import = time.perf_counter() - t0
    gc.freeze()  # the imported objects stay out of the children's collections: fewer copied pages
    kids: dict[int, str] = {}
    # At most STARTING hosts start at a time (each says when it is up through the pipe): a
    # few hundred starting at once only thrash the caches and starve this loop.
    up_r, up_w = os.pipe()
    starting = 0
    limit = STARTING_PER_CORE * (os.cpu_count() or 1)
    for name in names:
        if stop or parent.gone():
            break
        waited = time.monotonic()
        while starting >= limit and not stop and not parent.gone():
            got = _wait_up(up_r, kids, exits)
            starting -= got
            if got:
                waited = time.monotonic()
            elif time.monotonic() - waited > STALL:
                starting = 0  # hosts slow to come up (or hung in a script's init): go on
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            code = 1
            os.close(up_r)
            try:
                code = _child(cfg, name, os.path.abspath(args.config), args.zenoh_config, logs, up_w,
                              args.resume)
            except BaseException:  # noqa: BLE001  (a child never returns into the launcher)
                traceback.print_exc()
            finally:
                try:
                    sys.stdout.flush()
                    sys.stderr.flush()
                finally:
                    os._exit(code)
        kids[pid] = name
        starting += 1
    os.close(up_w)
    os.close(up_r)
    print(f"launcher: imports {t_import:.3f} s, {len(kids)} hosts forked in "
          f"{time.perf_counter() - t0 - t_import:.3f} s", flush=True)
    term_at = None
    while kids:
        _reap(kids, exits)
        if not kids:
            break
        if term_at is None and (stop or parent.gone()):
            term_at = time.monotonic()
            _signal_all(kids, signal.SIGTERM)
        elif term_at is not None and time.monotonic() - term_at > TERM_GRACE:
            _signal_all(kids, signal.SIGKILL)
            term_at = time.monotonic()
        time.sleep(POLL)
    exits.close()
    return 0


def _wait_up(up_r: int, kids: dict[int, str], exits: TextIO) -> int:
    """Hosts that came up or exited within ``POLL`` s (exited ones reaped)."""
    got = 0
    if select.select([up_r], [], [], POLL)[0]:
        got += len(os.read(up_r, 4096))
    return got + _reap(kids, exits)  # an exited host no longer starts (if it said up: harmless)


def _reap(kids: dict[int, str], exits: TextIO) -> int:
    """Reap every child that exited, one line each in ``exits``; how many."""
    n = 0
    while kids:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            kids.clear()
            break
        if pid == 0:
            break
        name = kids.pop(pid, None)
        if name is not None:
            exits.write(json.dumps({"host": name, "code": os.waitstatus_to_exitcode(status)}) + "\n")
            exits.flush()
            n += 1
    return n


def _signal_all(kids: dict[int, str], sig: int) -> None:
    for pid in kids:
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass


if __name__ == "__main__":
    sys.exit(main())
