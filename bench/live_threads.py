"""Where the live path's CPU goes, per thread: the node (or the bare relay) at a per-message rate.

    source scripts/env.sh kilted
    python bench/live_threads.py --target node [--rate 500] [--seconds 15] [--node-param NAME=VALUE ...]
    python bench/live_threads.py --target node-outputs-off | relay | relay-events

The same three processes as bench_live.py (its publisher, the target, its status receiver).
Over the middle of the run the target's threads' CPU (/proc/<pid>/task/*/stat), each named by
its OS name and, for Python threads, by its Python name (``py-spy dump``); 100 % = one core.
``relay-events`` is the relay on rclpy's EventsExecutor (for comparison only).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))

import bench_live as bl  # noqa: E402

TARGETS = ("node", "node-outputs-off", "relay", "relay-events")


def thread_cpu_s(pid: int) -> dict[int, tuple[str, float]]:
    """tid -> (OS thread name, utime + stime [s]) of every thread of ``pid``."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat", encoding="ascii") as f:
                stat = f.read()
        except OSError:  # the thread ended meanwhile
            continue
        fields = stat.rsplit(")", 1)[1].split()
        out[int(tid)] = (stat[stat.index("(") + 1 : stat.rindex(")")], (int(fields[11]) + int(fields[12])) / bl.CLK_TCK)
    return out


def python_thread_names(pid: int) -> dict[int, str]:
    """tid -> Python thread name, from ``py-spy dump`` (empty where py-spy is missing or refused)."""
    py_spy = Path(sys.executable).with_name("py-spy")
    try:
        dump = subprocess.run([str(py_spy), "dump", "--pid", str(pid)], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.TimeoutExpired):
        return {}
    names = {}
    for tid, name in re.findall(r"Thread (\d+|0x[0-9A-Fa-f]+) \(\w+\): \"([^\"]+)\"", dump):
        names[int(tid, 0)] = name
    return names


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--target", choices=TARGETS, default="node")
    ap.add_argument("--rate", type=float, default=500.0, help="messages per second [Hz]")
    ap.add_argument("--seconds", type=float, default=15.0, help="after a 3 s warm-up; measured: all but the first and last 2 s")
    ap.add_argument("--node-param", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    ws = bl.Workspace.create()
    node = relay = None
    if args.target.startswith("relay"):
        in_topic, out_topic = "/threads/sun_speed", "/threads/relayed"
        relay = bl._child(ws, "_relay", in_topic, out_topic, *(["events"] if args.target == "relay-events" else []))
        pid, kind = relay.pid, "float64"
    else:
        on = args.target == "node"
        outputs = {"mcap_enabled": on, "rerun_mode": "save" if on else "off"}
        node = bl.NodeProcess(ws, "node", {**outputs, **bl.parse_node_params(ap, args.node_param)}, ns="threads")
        pid, kind, in_topic, out_topic = node.pid, "status", node.topic("sun_speed"), node.topic("resonance_status")
    receiver = bl._child(ws, "_receive", out_topic, kind, str(ws.tmp / "rx.npz"), stdout=subprocess.PIPE)
    try:
        receiver.stdout.readline()  # "receiver: ready"
        publisher = bl.start_publisher(ws, in_topic, args.rate, args.seconds, 3.0, ws.tmp / "tx.npz")
        time.sleep(3.0 + 2.0)  # the warm-up, and the first seconds of the measured run
        before, t0 = thread_cpu_s(pid), time.monotonic()
        names = python_thread_names(pid)
        time.sleep(max(1.0, args.seconds - 4.0 - (time.monotonic() - t0)))
        after, dt = thread_cpu_s(pid), time.monotonic() - t0
        publisher.wait()
    finally:
        if node is not None:
            counts = node.stop()
            print(f"node: {counts['accepted']} accepted, {counts['lost_before_node']} lost before it")
        if relay is not None:
            bl._stop(relay)
        bl._stop(receiver)
    shares = ((100.0 * (cpu - before.get(tid, (name, 0.0))[1]) / dt, tid, name) for tid, (name, cpu) in after.items())
    rows = sorted(shares, reverse=True)
    for share, tid, name in rows:
        if share >= 0.05:
            print(f"{share:6.1f} %  {tid:>7}  {name:<18} {names.get(tid, '')}")
    print(f"whole process: {sum(r[0] for r in rows):.1f} % of a core ({args.target}, {args.rate:g} Hz, {dt:.1f} s measured)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
