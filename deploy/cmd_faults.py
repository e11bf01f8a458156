"""`smartswarm faults`: run a mission under each fault of the fault matrix and tabulate the endings.

Each case is one ``smartswarm run`` (a child process in a session of its own) with one fault
injected when the guides first reach a given state: packet loss, robot hosts killed or paused,
the world paused or killed, the supervisor killed, junk and forged messages from a foreign
zenoh session on the run's router. Every case has a wall-clock time limit; a run still going
at its limit is interrupted (SIGINT, then SIGKILL) and the row says so. The table at the end
gives per case the summary's reason, completed, degraded, lost robots, dropped messages,
distortion (m), wall time (s) and the exit code; ``OUT/faults.json`` has the rows. See
docs/reliability.md.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from deploy.cli import UsageError

POLL = 0.2  # s between looks at the run's events


@dataclass
class Case:
    """One row of the matrix: ``inject(run)`` once a guide first reports state ``when``."""

    name: str
    what: str
    limit: float  # s of wall time for the whole run
    when: str | None = None
    inject: Callable[["Run"], str] | None = None
    run_args: list[str] = field(default_factory=list)


class Run:
    """One case's ``smartswarm run`` child and what the injectors need of it."""

    def __init__(self, argv: list[str], out: str) -> None:
        self.out = out
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, start_new_session=True)
        self.lines: list[str] = []
        self.endpoint: str | None = None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._pos = 0
        self.states: set[str] = set()

    def _read(self) -> None:
        for line in self.proc.stdout:  # type: ignore[union-attr]
            self.lines.append(line.rstrip("\n"))
            if self.endpoint is None and ", router " in line:
                self.endpoint = line.split(", router ", 1)[1].split(",", 1)[0].strip()

    def config(self) -> dict:
        with open(os.path.join(self.out, "config.json")) as f:
            return json.load(f)

    def guide_states(self) -> set[str]:
        """Guide states reported so far (reads the new part of events.jsonl)."""
        path = os.path.join(self.out, "events.jsonl")
        try:
            with open(path) as f:
                f.seek(self._pos)
                chunk = f.read()
        except OSError:
            return self.states
        done = chunk.rfind("\n") + 1
        self._pos += len(chunk[:done].encode())
        for line in chunk[:done].splitlines():
            if '"kind":"status"' in line and '"state"' in line:
                try:
                    self.states.add(str(json.loads(line)["state"]))
                except (ValueError, KeyError):
                    pass
        return self.states

    def pids(self, want: Callable[[list[str]], bool]) -> list[int]:
        """PIDs of this run's processes whose arguments satisfy ``want``."""
        found = []
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                with open(f"/proc/{entry}/cmdline", "rb") as f:
                    args = f.read().decode(errors="replace").split("\0")
            except OSError:
                continue
            if any(self.out in a for a in args) and want(args):
                found.append(int(entry))
        return found

    def host_pid(self, robot: int) -> tuple[str, int]:
        """The host name and PID of the host process of ``robot``."""
        host = next(h["name"] for h in self.config()["hosts"] if robot in h["robots"])
        pids = self.pids(lambda a: "--host" in a and a[a.index("--host") + 1:][:1] == [host])
        if not pids:
            raise RuntimeError(f"no process for host {host}")
        return host, pids[0]

    def world_pid(self) -> int:
        pids = self.pids(lambda a: a[1:3] == ["-m", "world"])
        if not pids:
            raise RuntimeError("no world process")
        return pids[0]

    def robots(self, role: str) -> list[int]:
        return [int(r["id"]) for r in self.config()["robots"] if r["role"] == role]


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass


def _kill_robots(role: str, n: int) -> Callable[[Run], str]:
    def inject(run: Run) -> str:
        done = []
        for rid in run.robots(role)[:n]:
            host, pid = run.host_pid(rid)
            _signal(pid, signal.SIGKILL)
            done.append(f"{host} (robot {rid})")
        return "SIGKILL " + ", ".join(done)
    return inject


def _pause(pid_of: Callable[[Run], tuple[str, int]], seconds: float) -> Callable[[Run], str]:
    def inject(run: Run) -> str:
        name, pid = pid_of(run)
        _signal(pid, signal.SIGSTOP)
        try:
            time.sleep(seconds)  # the pause is the fault itself
        finally:
            _signal(pid, signal.SIGCONT)
        return f"SIGSTOP {name} for {seconds:g} s"
    return inject


def _kill_world(run: Run) -> str:
    _signal(run.world_pid(), signal.SIGKILL)
    return "SIGKILL world"


def _kill_supervisor(run: Run) -> str:
    _signal(run.proc.pid, signal.SIGKILL)
    return "SIGKILL supervisor"


def _foreign(run: Run):  # noqa: ANN202
    from runtime.platform.transport import Transport

    if run.endpoint is None:
        raise RuntimeError("the run's router endpoint is unknown")
    return Transport.client(run.endpoint)


def _junk(count: int) -> Callable[[Run], str]:
    def inject(run: Run) -> str:
        import random

        from runtime.platform import keys

        cfg = run.config()
        rid = cfg["run"]
        rng = random.Random(1)
        targets = [keys.act(rid, h["name"]) for h in cfg["hosts"]]
        targets += [keys.tick(rid), keys.control(rid), keys.progress(rid)]
        with _foreign(run) as tx:
            for i in range(count):
                tx.put(targets[i % len(targets)], rng.randbytes(rng.randint(1, 120)))
        return f"{count} junk messages on act/*, tick, control, progress"
    return inject


def _forge(seconds: float) -> Callable[[Run], str]:
    """Well-formed but unsealed acts (commands, done for every guide, events), stop controls
    and stop ticks, each answering a tick read off the router, for ``seconds`` s."""
    def inject(run: Run) -> str:
        import numpy as np

        from runtime.platform import auth, keys, wire

        cfg = run.config()
        rid = cfg["run"]
        roles = {int(r["id"]): r["role"] for r in cfg["robots"]}
        sent = 0
        with _foreign(run) as tx:
            ticks = tx.subscribe(keys.tick(rid))
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                got = ticks.recv(timeout=0.1)
                if got is None:
                    continue
                try:
                    state = wire.decode_state(got[1][:-auth.TAG])
                except wire.WireError:
                    continue
                for h in cfg["hosts"]:
                    ids = np.array(sorted(h["robots"]), np.int32)
                    n = len(ids)
                    act = wire.ActBatch(
                        state.t, h["name"], ids, np.zeros((n, 2), np.float32), [None] * n,
                        [None] * n, events=[[int(i), "forged", {"by": "foreign"}] for i in ids],
                        done=[[int(i), "forged"] for i in ids if roles[int(i)] == "guide"])
                    tx.put(keys.act(rid, h["name"]), wire.encode_act(act))
                    sent += 1
                tx.put(keys.control(rid), wire.pack({"cmd": "stop", "reason": "forged stop"}))
                tx.put(keys.tick(rid), wire.encode_state(wire.StateBatch(
                    state.t, state.time, state.ids, state.xy, state.theta, state.send,
                    state.packets, [], stop=True)))
                sent += 2
        return f"{sent} forged acts (zero commands, done, events), stop controls, stop ticks"
    return inject


def _guide(run: Run) -> tuple[str, int]:
    return run.host_pid(run.robots("guide")[0])


def _worker(run: Run) -> tuple[str, int]:
    return run.host_pid(run.robots("worker")[0])


def _world(run: Run) -> tuple[str, int]:
    return "world", run.world_pid()


LIMIT = 1800.0  # s of wall time per run of the demo on a small machine (about 300 s unloaded)
CASES: list[Case] = [
    Case("baseline", "no fault", LIMIT),
    Case("loss-10", "10 % packet loss", LIMIT, run_args=["--loss", "0.1"]),
    Case("loss-30", "30 % packet loss", LIMIT, run_args=["--loss", "0.3"]),
    Case("kill-5-workers", "5 worker hosts killed during shaping", LIMIT, "shaping",
         _kill_robots("worker", 5)),
    Case("kill-guide-setup", "one guide host killed during shaping setup", LIMIT,
         "shaping_setup", _kill_robots("guide", 1)),
    Case("kill-guide-movement", "one guide host killed during movement", LIMIT, "movement",
         _kill_robots("guide", 1)),
    Case("pause-guide-20s", "one guide host paused 20 s (past the lease)", LIMIT,
         "shaping_setup", _pause(_guide, 20.0)),
    Case("pause-worker-5s", "one worker host paused 5 s", LIMIT, "shaping",
         _pause(_worker, 5.0)),
    Case("pause-world-3s", "the world paused 3 s", LIMIT, "shaping", _pause(_world, 3.0)),
    Case("kill-world", "the world killed", 300.0, "shaping", _kill_world),
    Case("kill-supervisor", "the supervisor killed", 300.0, "shaping", _kill_supervisor),
    Case("junk-50000", "50,000 junk messages from a foreign session", LIMIT, "shaping_setup",
         _junk(50_000)),
    Case("forged", "forged act, done, control, tick and events from a foreign session", LIMIT,
         "shaping_setup", _forge(10.0)),
]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "faults", help="run a mission under each fault of the fault matrix, tabulate the endings",
        description=__doc__.split("\n\n", 1)[1].replace("``", ""))
    p.add_argument("--mission", default="demo",
                   help="mission TOML file or shipped mission name (default: demo)")
    p.add_argument("--case", action="append", default=[], metavar="NAME",
                   help="run only this case (repeatable; --list names them)")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--out", default=None, help="output directory (default runs/faults-<time>)")
    p.add_argument("--limit", default=None,
                   help="wall-clock limit of every case, s (default: each case's own)")
    p.add_argument("--run-arg", action="append", default=[], metavar="ARG",
                   help="extra argument for every `smartswarm run`, e.g. --run-arg=--workers "
                   "--run-arg=12 (repeatable)")
    p.set_defaults(func=main)


def _row(case: Case, out: str, wall: float, code: int | None, note: str) -> dict:
    row = {"case": case.name, "fault": case.what, "injected": note, "wall_s": round(wall, 1),
           "exit": code}
    try:
        with open(os.path.join(out, "summary.json")) as f:
            s = json.load(f)
    except (OSError, ValueError) as exc:
        row.update(reason=f"no summary.json ({type(exc).__name__})", completed=None,
                   degraded=None, lost=None, rejected=None, distortion=None)
        return row
    dist = s.get("distortion")
    row.update(reason=s.get("reason"), completed=s.get("completed"), degraded=s.get("degraded"),
               lost=len(s["lost"]) if isinstance(s.get("lost"), list) else None,
               rejected=sum(sum(v.values()) for v in (s.get("rejected") or {}).values()),
               distortion=dist.get("raw") if isinstance(dist, dict) else None,
               sim_s=s.get("sim_seconds"))
    try:
        row["world_log_kb"] = round(os.path.getsize(os.path.join(out, "logs", "world.log")) / 1e3, 1)
    except OSError:
        pass
    return row


def run_case(case: Case, mission: str, out: str, limit: float, run_args: list[str]) -> dict:
    """Run one case to its end (or its limit); its table row."""
    argv = [sys.executable, "-m", "deploy", "run", mission, "--out", out, "--quiet",
            *case.run_args, *run_args]
    t0 = time.monotonic()
    run = Run(argv, out)
    note, over = "", False
    try:
        while run.proc.poll() is None:
            if time.monotonic() - t0 > limit:
                over = True
                break
            if case.inject is not None and not note and case.when in run.guide_states():
                try:
                    note = case.inject(run)
                except Exception as exc:  # the row says the injection failed
                    note = f"injection failed: {type(exc).__name__}: {exc}"
                print(f"  {case.name}: {note} at {time.monotonic() - t0:.1f} s", flush=True)
            time.sleep(POLL)
        if over:
            _signal(run.proc.pid, signal.SIGINT)
            try:
                run.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(run.proc.pid, signal.SIGKILL)
        run.proc.wait()
    except KeyboardInterrupt:
        _signal(run.proc.pid, signal.SIGINT)
        run.proc.wait(timeout=60)
        raise
    wall = time.monotonic() - t0
    # The supervisor's children outlive a SIGKILLed supervisor for a moment: wait for them.
    end = time.monotonic() + 60
    while run.pids(lambda a: True) and time.monotonic() < end:
        time.sleep(POLL)
    row = _row(case, out, wall, run.proc.returncode, note or ("-" if case.inject is None
                                                              else f"never reached {case.when}"))
    if over:
        row["reason"] = f"time limit {limit:g} s hit ({row['reason']})"
    left = run.pids(lambda a: True)
    if left:
        row["left_processes"] = len(left)
    return row


def table(rows: list[dict]) -> str:
    """The matrix as a Markdown table."""
    def fmt(v: object) -> str:
        if isinstance(v, float):
            return f"{v:.2f}"
        return "-" if v is None else str(v)

    cols = ("case", "reason", "completed", "degraded", "lost", "rejected", "distortion",
            "wall_s", "exit")
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c)) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    names = [c.name for c in CASES]
    if args.list:
        for c in CASES:
            print(f"{c.name:22s} {c.what} (limit {c.limit:g} s)")
        return 0
    unknown = [n for n in args.case if n not in names]
    if unknown:
        raise UsageError(f"--case: {unknown[0]!r}; accepted: {', '.join(names)}")
    limit = None
    if args.limit is not None:
        try:
            limit = float(args.limit)
        except ValueError:
            limit = -1.0
        if not limit > 0:
            raise UsageError(f"--limit: {args.limit!r}; accepted: seconds > 0")
    from agents.missions import MissionError, load_mission

    try:
        load_mission(args.mission)
    except MissionError as exc:
        raise UsageError(str(exc)) from None
    out = args.out or os.path.join("runs", f"faults-{time.strftime('%Y%m%d-%H%M%S')}")
    if os.path.exists(out) and not os.path.isdir(out):
        raise UsageError(f"--out: {out!r} is a file; accepted: a directory")
    os.makedirs(out, exist_ok=True)
    rows = []
    for case in [c for c in CASES if not args.case or c.name in args.case]:
        print(f"{case.name}: {case.what}", flush=True)
        row = run_case(case, args.mission, os.path.join(out, case.name),
                       limit or case.limit, args.run_arg)
        rows.append(row)
        print(f"  {case.name}: {row['reason']} (completed {row['completed']}, exit "
              f"{row['exit']}, {row['wall_s']} s)", flush=True)
        with open(os.path.join(out, "faults.json"), "w") as f:
            json.dump(rows, f, indent=1)
            f.write("\n")
    text = table(rows)
    with open(os.path.join(out, "faults.md"), "w") as f:
        f.write(text + "\n")
    print(text)
    return 0
