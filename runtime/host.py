"""Robot host process: ``python -m runtime.host --config OUT/config.json --host h0``.

Runs the VMs of one host of the run config (one robot by default, K with ``--pack K``) in
lockstep with the world: it waits for ``tick/<host>``, steps every VM (``runtime.hostcore``) and
answers with one ``act/<host>`` message. It declares liveliness tokens for itself and for each of
its robots, serves ``robot/<id>/state`` (the VM snapshot, msgpack) and exits cleanly, closing
its zenoh session, when the world sends ``stop``, when the world's token disappears, when its
parent process dies, or on SIGINT/SIGTERM. Malformed ticks are counted and dropped.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import threading

from runtime import keys, signals, wire
from runtime.hostcore import HostCore, ScriptError

POLL = 0.5  # s: how often the host checks that its parent and the world are still there


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m runtime.host", description=__doc__.split("\n")[0])
    p.add_argument("--config", required=True, help="the run's config.json")
    p.add_argument("--host", required=True, help="host name in the config's hosts list")
    p.add_argument("--connect", default=None, help="router endpoint (default: the config's zenoh.connect)")
    p.add_argument("--zenoh-config", default=None, help="a zenoh JSON5 config file to use instead")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        with open(args.config) as f:
            cfg = json.load(f)
        hosts = {h["name"]: h for h in cfg["hosts"]}
        if args.host not in hosts:
            print(f"host: --host {args.host!r} not in config; accepted: {', '.join(hosts)}", file=sys.stderr)
            return 2
        mine = set(int(i) for i in hosts[args.host]["robots"])
        core = HostCore(args.host, [r for r in cfg["robots"] if int(r["id"]) in mine], seed=int(cfg["seed"]))
    except (OSError, ValueError, KeyError, ScriptError) as exc:
        print(f"host {args.host}: error: {exc}", file=sys.stderr)
        return 2
    stopping = threading.Event()
    signals.block()  # the main thread blocks in zenoh: signals go to a watch thread
    from runtime.transport import Transport  # after the imports of scripts: no fork after zenoh

    run = cfg["run"]
    parent = os.getppid()
    lock = threading.Lock()  # snapshot queries arrive on zenoh's threads
    malformed = 0
    transport = Transport.client(args.connect or cfg["zenoh"]["connect"], args.zenoh_config)
    try:
        ticks = transport.channel(keys.tick(run, args.host))

        def stop() -> None:
            stopping.set()
            ticks.wake()

        def check() -> None:
            while (ev := world.recv(timeout=0)) is not None:
                if ev[1] == b"0":
                    stop()  # the world is gone
            if os.getppid() != parent:
                stop()  # the supervisor is gone: do not linger as an orphan

        world = transport.watch(keys.alive_world(run), notify=check)

        def snapshot(rid: int) -> bytes | None:
            with lock:
                snap = core.snapshot(rid)
            return None if snap is None else wire.pack({"robot": rid, "state": snap})

        for rid in core.ids.tolist():
            transport.serve(keys.robot_state(run, rid), lambda rid=rid: snapshot(rid))
            transport.token(keys.alive_robot(run, rid))
        core.start()
        watch = signals.SignalWatch(on_signal=stop, tick=check, poll=POLL)
        watch.start()
        transport.token(keys.alive_host(run, args.host))  # last: the world starts on it
        while not stopping.is_set():
            data = ticks.recv()
            if stopping.is_set():
                break
            try:
                tick = wire.decode_tick(data)
            except wire.WireError as exc:
                malformed += 1
                print(f"host {args.host}: dropped malformed tick ({malformed}): {exc}", file=sys.stderr)
                continue
            if tick.stop:
                break
            with lock:
                act = core.step(tick)
            transport.put(keys.act(run, args.host), wire.encode_act(act))
        watch.stop()
    finally:
        with lock:
            core.stop()
        transport.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
