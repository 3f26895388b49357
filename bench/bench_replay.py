"""Benchmark 3: replaying an hour of 1 kHz speed data (docs/performance.md).

    .venv/bin/python bench/bench_replay.py [--hours 1.0] [--baseline-messages 200000]

Generates (once, cached in --workdir) a bag of one hour of 1 kHz std_msgs/Float64 sun speed
(3.6 M messages, rosbag2 MCAP layout, zstd chunks), then measures

* messages per second through the whole replay analysis (read, decode, the node's sample
  checks, kinematics, resonance evaluation, band occupancy), and the full command with its
  outputs;
* the baseline: decoding each message with mcap-ros2-support's per-message decoder
  (mcap_ros2.decoder.DecoderFactory through mcap's reader), on the first
  --baseline-messages messages of the same bag.

Targets: >= 10x the baseline's messages per second, and the hour in under 30 s.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def make_bag(path: Path, hours: float) -> int:
    """A sun speed sweeping up and down through the example's resonances, 1 kHz."""
    from mcap.writer import CompressionType, Writer

    n = int(hours * 3600 * 1000)
    t = np.arange(n) * 1e-3
    rpm = 6000.0 + 5500.0 * np.sin(2 * np.pi * t / 600.0)  # 10-minute sweeps, 500..11500 rpm
    rpm += np.random.default_rng(0).normal(0.0, 2.0, n)
    header = b"\x00\x01\x00\x00"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="gear_dynamics bench")
        sid = w.register_schema("std_msgs/msg/Float64", "ros2msg", b"float64 data\n")
        cid = w.register_channel("/sun_speed", "cdr", sid)
        pack = struct.Struct("<d").pack
        for i in range(n):
            stamp = 1_700_000_000_000_000_000 + i * 1_000_000
            w.add_message(cid, log_time=stamp, publish_time=stamp, data=header + pack(rpm[i]), sequence=i)
        w.finish()
    return n


def baseline(path: Path, limit: int) -> tuple[int, float]:
    """mcap-ros2-support: decode every message object, read its field."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    count = 0
    total = 0.0
    t0 = time.perf_counter()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/sun_speed"]):
            total += msg.data
            count += 1
            if count >= limit:
                break
    return count, time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--baseline-messages", type=int, default=200_000)
    ap.add_argument("--workdir", default=str(Path(tempfile.gettempdir()) / "gear_dynamics_bench"))
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    work = Path(args.workdir)
    work.mkdir(parents=True, exist_ok=True)
    bag = work / f"speed_{args.hours:g}h_1khz.mcap"
    if not bag.exists():
        t = time.perf_counter()
        n = make_bag(bag, args.hours)
        print(f"generated {bag} ({n} messages, {bag.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t:.1f} s")

    from gear_dynamics_ros.replay import replay, write_outputs

    t = time.perf_counter()
    result = replay(bag, "/sun_speed", member="sun", units="rpm")
    t_analysis = time.perf_counter() - t
    n = int(result.reasons.size)
    t = time.perf_counter()
    write_outputs(result, work / "replay-out", period=0.01, rrd=False)
    t_outputs = time.perf_counter() - t
    count, t_base = baseline(bag, args.baseline_messages)
    rate = n / t_analysis
    base_rate = count / t_base
    figures = {
        "messages": n,
        "analysis_s": t_analysis,
        "analysis_messages_per_s": rate,
        "outputs_s_without_rrd": t_outputs,
        "baseline_messages": count,
        "baseline_messages_per_s": base_rate,
        "ratio": rate / base_rate,
        "hour_s_extrapolated": 3.6e6 / rate,
    }
    print(f"replay analysis: {n} messages in {t_analysis:.2f} s = {rate / 1e6:.2f} M msg/s")
    print(f"outputs (timeline at 100 Hz, bands, summary, MCAP, Campbell; no .rrd): {t_outputs:.2f} s")
    print(f"baseline (mcap-ros2-support per-message decode): {count} messages in {t_base:.2f} s = {base_rate / 1e3:.1f} k msg/s")
    print(f"ratio: {rate / base_rate:.1f} x (target >= 10 x); one hour at 1 kHz: {3.6e6 / rate:.1f} s analysis (target < 30 s)")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
