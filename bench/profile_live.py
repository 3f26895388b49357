"""Where the node's CPU goes under load (issue 11.2): py-spy on the installed node at a rate.

    source scripts/env.sh kilted
    python bench/profile_live.py [--rate 1000] [--seconds 10] [--py-spy .venv/bin/py-spy] [--raw FILE]

The installed gear_dynamics_node with its default outputs (MCAP on, rerun saving), fed
std_msgs/Float64 at --rate by bench_live's publisher process, its statuses taken by
bench_live's receiver process; after a 3 s warm-up ``py-spy record -r 500 -f raw --threads
--gil`` samples it for --seconds (only the samples where a thread holds the GIL: where the
Python share of the core goes). Printed: each thread's share of the samples, and within
each thread the share of the first matching step in :data:`STEPS` (a stack is counted
once, at its innermost match). To profile another checkout's node (the previous commit,
for a before/after), source that checkout's scripts/env.sh and run this file from here.
"""

from __future__ import annotations

import argparse
import collections
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_live as live  # noqa: E402  (the workspace, the node process, publisher and receiver)

#: (step, substrings of a frame that mark it), innermost match wins; the order breaks ties
STEPS = (
    ("take messages (rclpy take_message)", ("take_message", "take_all", "_take_subscription")),
    ("decode inputs", ("cdr.py:float64_values", "inputs.py", "deserialize_message")),
    ("judge samples (speed checks, fusion)", ("speed_checks.py", "_on_float", "_on_joint_state", "check_value")),
    ("resonance evaluation, occupancy, crossings", ("resonance.py", "live.py", "_note_crossings", "describe")),
    ("build and encode statuses", ("cdr.py", "ResonanceStatus", "_process")),
    ("publish", ("publisher.py",)),
    ("serialize for the recorders", ("serialize_message", "serialization.py")),
    ("hand to the recorders", ("mcap_recorder.py:on_", "rerun_recorder.py", "outputs.py:record", "RecorderSet")),
    ("diagnostics, timers", ("diagnostics.py", "_diagnose", "_watch_level", "timer.py")),
    ("MCAP writer (chunks, compression, records)", ("mcap_log.py", "mcap/writer.py", "mcap_recorder.py:_run", "zstd")),
    ("rerun stream", ("rerun_stream.py", "rerun")),
    ("executor: wait set and dispatch", ("executors.py", "wait_for_ready", "_wait_for_ready_callbacks", "spin_once")),
)


def classify(stack: list[str]) -> str:
    for frame in reversed(stack):  # innermost first
        for step, marks in STEPS:
            if any(m in frame for m in marks):
                return step
    return "other"


def parse_raw(path: Path) -> dict[str, collections.Counter]:
    """py-spy raw (collapsed) output: 'thread;frame;...;frame count' lines -> per thread, step -> samples."""
    out: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for line in path.read_text(errors="replace").splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        frames = stack.split(";")
        thread = frames[0]
        out[thread][classify(frames[1:])] += int(count)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--py-spy", default=str(Path(__file__).resolve().parents[1] / ".venv" / "bin" / "py-spy"))
    ap.add_argument("--raw", help="keep py-spy's raw output here")
    ap.add_argument("--node-param", action="append", default=[], metavar="NAME=VALUE", help="a node parameter (repeatable)")
    ap.add_argument("--all-samples", action="store_true", help="sample every thread on or off the GIL (no --gil)")
    args = ap.parse_args()
    node_params = live.parse_node_params(ap, args.node_param)
    ws = live.Workspace.create()
    raw = Path(args.raw) if args.raw else ws.tmp / "profile.txt"
    try:
        node = live.NodeProcess(ws, "profiled", {"mcap_enabled": True, "rerun_mode": "save", **node_params})
        receiver = live._child(
            ws, "_receive", node.topic("resonance_status"), "status", str(ws.tmp / "rx.npz"), stdout=subprocess.PIPE
        )
        receiver.stdout.readline()
        publisher = live.start_publisher(ws, node.topic("sun_speed"), args.rate, args.seconds + 8.0, 0.0, ws.tmp / "tx.npz")
        time.sleep(3.0 + 2.0)  # discovery, the publisher's start, a warm-up
        cmd = [args.py_spy, "record", "-r", "500", "-f", "raw", "--threads", *([] if args.all_samples else ["--gil"])]
        cmd += ["-d", str(int(args.seconds))]
        spy = subprocess.run([*cmd, "-o", str(raw), "--pid", str(node.pid)], capture_output=True, text=True, check=False)
        if spy.returncode != 0:
            print(f"py-spy failed: {spy.stderr.strip()}", file=sys.stderr)
            return 1
        publisher.wait()
        counts = node.stop()
        live._stop(receiver)
    finally:
        ws.close()
    per_thread = parse_raw(raw)
    total = sum(sum(c.values()) for c in per_thread.values()) or 1
    print(
        f"py-spy, {args.rate:g} Hz, {args.seconds:g} s, GIL-holding samples: {total}; node accepted {counts['accepted']}, "
        f"lost before it {counts.get('lost_before_node', '?')}"
    )
    for thread, c in sorted(per_thread.items(), key=lambda kv: -sum(kv[1].values())):
        n = sum(c.values())
        print(f"  {thread}: {100 * n / total:.1f} % of the samples")
        for step, k in c.most_common():
            print(f"      {100 * k / total:5.1f} %  {step}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
