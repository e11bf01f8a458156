"""What one zenoh message costs in CPU, end to end on loopback: ``python -m bench.zenohcost``.

Two processes play ping-pong through the transport the runtime uses
(:class:`runtime.platform.transport.Transport`): ``ping`` puts a message and waits for the
answer, ``pong`` answers every message. Each message finds its receiver asleep, as a robot's
tick or act does at 10 Hz, so every thread hop along the way is paid. The CPU time of every
process involved (ping, pong, and the router where there is one) is read from ``/proc``
(:mod:`bench.measure`, by thread class: the Python main thread, zenoh's runtime threads,
other threads) over ``--messages`` round trips; the figure is CPU seconds per message (a round
trip is two messages).

Variants (``--variants``, comma list):

- ``router``: ping and pong are clients of a router process (the run's topology: a robot and
  the world), zenoh's default thread pools, the receiver blocked in a channel
  (:meth:`Transport.channel`, the hosts' and the world's hot path);
- ``router-1t``: the same with ``ZENOH_RUNTIME`` putting every zenoh pool of every process on
  one worker thread (``RUNTIME_ONE_THREAD``);
- ``clients-1t``: one worker thread in ping and pong only, the router's pools as by default
  (what the supervisor gives robot hosts: ``runtime.platform.transport.HOST_RUNTIME``);
- ``two-routers``: as ``clients-1t`` with pong on a second router linked to the first (a swarm
  split over two routers: each message crosses both);
- ``callback``: as ``router``, the receiver a Python callback feeding a queue
  (:meth:`Transport.subscribe`) instead of the channel;
- ``p2p``: ping and pong peers linked directly, no router;
- ``p2p-1t``: ``p2p`` with one zenoh worker thread per process;
- ``tcp``: the physical floor: the same ping-pong over a loopback TCP socket in plain Python.

Units: microseconds of CPU per message (``cpu_us_per_message``), microseconds of wall time per
round trip (``rtt_us_median``).
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import time

from bench import measure

from runtime.platform.transport import HOST_RUNTIME

RUNTIME_ONE_THREAD = HOST_RUNTIME  # every pool of a process on one worker thread

VARIANTS: dict[str, dict] = {
    "router": {"router": True, "runtime": None, "router_runtime": None, "recv": "channel"},
    "router-1t": {"router": True, "runtime": RUNTIME_ONE_THREAD,
                  "router_runtime": RUNTIME_ONE_THREAD, "recv": "channel"},
    "clients-1t": {"router": True, "runtime": RUNTIME_ONE_THREAD, "router_runtime": None,
                   "recv": "channel"},
    "two-routers": {"router": True, "runtime": HOST_RUNTIME, "router_runtime": None,
                    "recv": "channel", "second_router": True},
    "callback": {"router": True, "runtime": None, "router_runtime": None, "recv": "callback"},
    "p2p": {"router": False, "runtime": None, "router_runtime": None, "recv": "channel"},
    "p2p-1t": {"router": False, "runtime": RUNTIME_ONE_THREAD, "router_runtime": None,
               "recv": "channel"},
    "tcp": {"router": False, "runtime": None, "router_runtime": None, "recv": "tcp"},
}
PING, PONG = "bench/zenohcost/ping", "bench/zenohcost/pong"


# ---- the two ends (child processes) ----------------------------------------------------------
def _open(role: str, args: argparse.Namespace):
    from runtime.platform.transport import Transport

    if args.connect_router:
        return Transport.client(args.connect_router)
    if role == "pong":
        return Transport.peer([args.listen], [])
    return Transport.peer([], [args.listen])


def _receiver(tx, key: str, recv: str):
    """``(next, poll)`` for ``key``: the next payload, blocking; the next one or None."""
    if recv == "callback":
        sub = tx.subscribe(key)

        def poll() -> bytes | None:
            got = sub.recv(timeout=0)
            return None if got is None else got[1]
        return (lambda: sub.recv()[1]), poll  # type: ignore[index]
    ch = tx.channel(key)
    return ch.recv, ch.try_recv


def run_pong(args: argparse.Namespace) -> int:
    if args.recv == "tcp":
        srv = socket.create_server(("127.0.0.1", int(args.listen.rsplit(":", 1)[1])))
        print("up", flush=True)
        conn, _ = srv.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        while True:
            data = conn.recv(65536)
            if not data:
                return 0
            conn.sendall(data)
    tx = _open("pong", args)
    nxt, _ = _receiver(tx, PING, args.recv)
    print("up", flush=True)
    while True:
        data = nxt()
        if data == b"stop":
            tx.close()
            return 0
        tx.put(PONG, data)


def run_ping(args: argparse.Namespace) -> int:
    payload = b"x" * args.size
    if args.recv == "tcp":
        conn = socket.create_connection(("127.0.0.1", int(args.listen.rsplit(":", 1)[1])))
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

        def trip() -> None:
            conn.sendall(payload)
            got = 0
            while got < len(payload):
                got += len(conn.recv(65536))
        stop = conn.close
    else:
        tx = _open("ping", args)
        nxt, poll = _receiver(tx, PONG, args.recv)

        def trip() -> None:
            tx.put(PING, payload)
            nxt()

        # Until pong answers (its subscription may not have reached us yet: a put lost), then
        # the answers to those probes drained.
        while True:
            tx.put(PING, payload)
            time.sleep(0.05)
            if poll() is not None:
                break
        time.sleep(0.2)
        while poll() is not None:
            pass

        def stop() -> None:
            tx.put(PING, b"stop")
            tx.close()
    for _ in range(args.warmup):
        trip()
    print("ready", flush=True)
    sys.stdin.readline()
    rtts = []
    for _ in range(args.messages):
        t0 = time.perf_counter()
        trip()
        rtts.append(time.perf_counter() - t0)
        if args.pause:
            time.sleep(args.pause)
    print("done " + json.dumps({"rtt_us_median": round(1e6 * statistics.median(rtts), 1)}),
          flush=True)
    sys.stdin.readline()  # the parent has read the CPU counters
    stop()
    return 0


# ---- the measuring parent ----------------------------------------------------------------------
def _spawn(argv: list[str], runtime: str | None) -> subprocess.Popen:
    env = dict(os.environ)
    env.pop("ZENOH_RUNTIME", None)
    if runtime:
        env["ZENOH_RUNTIME"] = runtime
    return subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)


def _cpu(pids: dict[str, int]) -> dict[str, dict[str, float]]:
    return {name: measure.cpu_by_class(pid) for name, pid in pids.items()}


def measure_variant(name: str, messages: int, size: int, warmup: int, pause: float) -> dict:
    """One variant's record: CPU per message in every process and thread class."""
    v = VARIANTS[name]
    from runtime.platform.transport import free_port

    py = [sys.executable, "-m", "bench.zenohcost"]
    listen = f"tcp/127.0.0.1:{free_port()}"
    procs: dict[str, subprocess.Popen] = {}
    try:
        common = ["--recv", v["recv"], "--size", str(size)]
        pong_side = common
        if v["router"]:
            procs["router"] = _spawn([sys.executable, "-m", "deploy", "router", "--listen", listen],
                                     v["router_runtime"])
            procs["router"].stdout.readline()  # type: ignore[union-attr]
            common, pong_side = common + ["--connect-router", listen], common + ["--connect-router", listen]
            if v.get("second_router"):  # pong on a second router linked to the first
                second = f"tcp/127.0.0.1:{free_port()}"
                procs["router2"] = _spawn([sys.executable, "-m", "deploy", "router", "--listen",
                                           second, "--connect", listen], v["router_runtime"])
                procs["router2"].stdout.readline()  # type: ignore[union-attr]
                pong_side = pong_side[:-1] + [second]
        else:
            common = pong_side = common + ["--listen", listen]
        procs["pong"] = _spawn(py + ["--role", "pong", *pong_side], v["runtime"])
        procs["pong"].stdout.readline()  # type: ignore[union-attr]
        procs["ping"] = _spawn(py + ["--role", "ping", *common, "--messages", str(messages),
                                     "--warmup", str(warmup), "--pause", str(pause)], v["runtime"])
        ping = procs["ping"]
        if ping.stdout.readline().strip() != "ready":  # type: ignore[union-attr]
            raise RuntimeError(f"{name}: the ping process did not start")
        pids = {k: p.pid for k, p in procs.items()}
        before, t0 = _cpu(pids), time.perf_counter()
        ping.stdin.write("go\n")  # type: ignore[union-attr]
        ping.stdin.flush()  # type: ignore[union-attr]
        line = ping.stdout.readline()  # type: ignore[union-attr]
        after, wall = _cpu(pids), time.perf_counter() - t0
        if not line.startswith("done "):
            raise RuntimeError(f"{name}: the ping process failed")
        res = json.loads(line[5:])
        threads = thread_counts(ping.pid)
        ping.stdin.write("end\n")  # type: ignore[union-attr]
        ping.stdin.flush()  # type: ignore[union-attr]
        ping.wait(timeout=30)
    finally:
        # Last started first: a router whose linked router goes first may panic on a zenoh
        # thread while it unregisters the other's entities.
        for p in reversed(list(procs.values())):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    pass
        for p in procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    n = 2 * messages
    per = {f"{proc}_{cls}": round(1e6 * (after[proc][cls] - before[proc][cls]) / n, 1)
           for proc in after for cls in after[proc]}
    return {"variant": name, "messages": n, "size_bytes": size, "pause_s": pause,
            "zenoh_runtime": v["runtime"], "router_zenoh_runtime": v["router_runtime"],
            "router": v["router"], "recv": v["recv"],
            "cpu_us_per_message": round(sum(per.values()), 1),
            "cpu_us_per_message_by_part": {k: x for k, x in per.items() if x > 0},
            "rtt_us_median": res["rtt_us_median"], "wall_seconds": round(wall, 3),
            "ping_threads": threads}


def thread_counts(pid: int) -> dict[str, int]:
    """Threads of process ``pid`` by zenoh pool (``rx``, ``tx``, ``net``, ``app``, ``acc``)
    and ``other`` (Python's main thread among them)."""
    out: dict[str, int] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/comm") as f:
                name = f.read().strip()
        except OSError:
            continue
        key = name.split("-")[0] if measure.ZENOH_THREAD.match(name) else "other"
        out[key] = out.get(key, 0) + 1
    return dict(sorted(out.items()))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.zenohcost", description=__doc__.split("\n")[0])
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help=f"comma list of {', '.join(VARIANTS)} (default all)")
    p.add_argument("--messages", type=int, default=2000, help="round trips measured (default 2000)")
    p.add_argument("--warmup", type=int, default=200, help="round trips before (default 200)")
    p.add_argument("--size", type=int, default=200, help="payload bytes (default 200)")
    p.add_argument("--pause", type=float, default=0.0,
                   help="s between round trips (default 0: the next one at once)")
    p.add_argument("--json", metavar="FILE", help="write the records (a JSON list) to FILE")
    # the ends of the ping-pong (internal)
    p.add_argument("--role", choices=("ping", "pong"), help=argparse.SUPPRESS)
    p.add_argument("--recv", default="channel", help=argparse.SUPPRESS)
    p.add_argument("--listen", help=argparse.SUPPRESS)
    p.add_argument("--connect-router", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role == "pong":
        return run_pong(args)
    if args.role == "ping":
        return run_ping(args)
    names = [x.strip() for x in args.variants.split(",") if x.strip()]
    bad = [x for x in names if x not in VARIANTS]
    if bad or not names:
        p.error(f"--variants: {args.variants!r}; accepted: comma list of {', '.join(VARIANTS)}")
    for flag, v, lo in (("--messages", args.messages, 10), ("--warmup", args.warmup, 0),
                        ("--size", args.size, 1)):
        if v < lo:
            p.error(f"{flag}: {v}; accepted: integers >= {lo}")
    if args.pause < 0:
        p.error(f"--pause: {args.pause}; accepted: numbers >= 0")
    from world.environment import environment

    print(f"zenoh per-message CPU, {args.messages} round trips of {args.size} B, pause "
          f"{args.pause} s, load average {', '.join(f'{x:.1f}' for x in os.getloadavg())}",
          flush=True)
    records = []
    for name in names:
        rec = measure_variant(name, args.messages, args.size, args.warmup, args.pause)
        rec["environment"] = environment()
        records.append(rec)
        parts = ", ".join(f"{k} {v:.1f}" for k, v in rec["cpu_us_per_message_by_part"].items())
        print(f"{name:<10} {rec['cpu_us_per_message']:8.1f} us CPU/message  rtt "
              f"{rec['rtt_us_median']:7.1f} us  ({parts}; ping's threads {rec['ping_threads']})",
              flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(records, f, indent=1)
            f.write("\n")
    return 0


if __name__ == "__main__":
    from deploy.pipes import run_tool

    raise SystemExit(run_tool(main))
