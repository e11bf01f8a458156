"""The full lab square in real time against the same mission in lockstep simulation.

    python tests/robots/run_square6.py [--mission FILE] [--out DIR] [--noise S] [--drift F]

Runs the mission (default agents/missions/square-6.toml: 4 workers, 2 guides, 1 m) twice: as six
`smartswarm robot` processes with fake robots and the bridge world on a real router in real
time (several minutes of wall time), and in lockstep simulation (`smartswarm run --inprocess`,
same seed); then prints both runs' per-state times, distortion and end time side by side.
Not a test (too long for the suite): the figures go to docs/robots.md.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

from robot_procs import REPO, SQUARE6, Procs, free_port, start_swarm, summary

STATES = ("task_allocation", "shaping_setup", "shaping", "movement")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--mission", default=SQUARE6)
    p.add_argument("--out", default=None, help="directory for both runs (default: a temp dir)")
    p.add_argument("--noise", default="0.002", help="fake robots' wheel noise, m/s")
    p.add_argument("--drift", default="0.01", help="fake robots' right-wheel scale error")
    args = p.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="square6-")
    real, sim = os.path.join(out, "robots"), os.path.join(out, "lockstep")
    procs = Procs(os.path.join(out, "logs"))
    router = f"tcp/127.0.0.1:{free_port()}"
    try:
        procs.smartswarm("router", "router", "--listen", router)
        procs.wait_log("router", "listening", 120)
        start_swarm(procs, args.mission, router, real,
                    fake_args=["--noise", args.noise, "--drift", args.drift])
        procs.wait_exit("world", 7200)
    finally:
        procs.close()
    env = dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
    subprocess.run([sys.executable, "-m", "deploy.cli", "run", args.mission, "--inprocess",
                    "--quiet", "--out", sim], env=env, cwd=REPO, check=False,
                   stdout=subprocess.DEVNULL)
    a, b = summary(real), summary(sim)
    print(f"{'':18s}{'robots (real time)':>20s}{'lockstep':>12s}")
    for k in STATES:
        print(f"{k:18s}{a['states'].get(k) or 0:20.1f}{b['states'].get(k) or 0:12.1f}")
    print(f"{'end (s)':18s}{a['sim_seconds']:20.1f}{b['sim_seconds']:12.1f}")
    print(f"{'distortion (m)':18s}{a['distortion']['raw']:20.3f}{b['distortion']['raw']:12.3f}")
    print(f"{'completed':18s}{str(a['completed']):>20s}{str(b['completed']):>12s}")
    print(f"{'missed deadlines':18s}{a.get('missed_deadline_pct', 0):19.2f}%{'-':>12s}")
    print(json.dumps({"robots": real, "lockstep": sim}))
    return 0 if a["completed"] and b["completed"] else 1


if __name__ == "__main__":
    sys.exit(main())
