"""Benchmark 3: replaying recorded speed data end to end (docs/performance.md).

    .venv/bin/python bench/bench_replay.py [--cases 60s,1h] [--repeat 3] [--no-rrd] [--sqlite]
                                           [--baseline-messages 200000] [--json FILE]

Generates (once, cached in --workdir) rosbag2 bag folders of 1 kHz std_msgs/Float64 sun
speed, the node's layout (Rosbag2McapWriter: zstd chunks, metadata.yaml), sweeping up and
down through the example's resonances; then for each case:

* the whole replay, as a user runs it: ``python -m gear_dynamics_ros.cli replay BAG
  --speed-topic /sun_speed --member sun --units rpm --output DIR`` (with the .rrd unless
  --no-rrd) in a new process, from its start to its exit (the interpreter's start, the
  imports, the rerun worker and the drawing process included), --repeat times: wall (median,
  and each run, with the 1-minute load average before it) and CPU of the command and its
  children, against the target;
* its parts, in this process (imports done: they are in the whole only), the way the command
  runs them (replay_command.EarlyOutputs started first, then replay() and write_outputs()):
  reading (bag to arrays), building the model, the analysis (sample checks, kinematics,
  resonance evaluation, band occupancy), each output (timeline CSV/JSON, bands, Campbell
  PNG handed over, results MCAP, .rrd unless --no-rrd, the wait for the PNG, summary), wall
  and CPU time of this process;
* with --sqlite, the same bag as a Humble-style .db3 (written once), read the same way;
* the baseline: decoding each message with mcap-ros2-support's per-message decoder
  (mcap_ros2.decoder.DecoderFactory through mcap's reader), on the first
  --baseline-messages messages of the longest case.

With --listen SECONDS (issue 12, item 6): a bag of the rig simulator (bench_listen's rig: 4
housing channels at 20 kHz as VibrationChunks of 1000 samples, the sun sweeping 500 -> 12,000
-> 500 rpm, 1 kHz std_msgs/Float64 speed; the node's vibration_channels recorded in it; written
once, cached) replayed with listening on Dask (--workers, default one per core; --serial for
one process): reading (the speed; each channel's chunks, read inside its task), the listening
(every channel, on the cluster, wall), the outputs, the whole. Target: one hour <= 60 s.

Targets: the 60 s bag's whole replay <= 5 s and the hour's <= 60 s, outputs included
(the .rrd included: without --no-rrd); reading and analysis >= 10x the baseline's messages per
second.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench_listen: the rig
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))  # bag_fixtures: the rig's bag

ROOT = Path(__file__).resolve().parents[1]
T0_NS = 1_700_000_000_000_000_000
CASES = {"60s": 60.0, "10min": 600.0, "1h": 3600.0}
#: the whole replay's targets [s], outputs included (docs/performance.md, section 3)
TARGETS_S = {"60s": 5.0, "1h": 60.0}
SPEED_RATE_HZ = 1000.0


def speeds_rpm(n: int) -> np.ndarray:
    t = np.arange(n) * 1e-3
    rpm = 6000.0 + 5500.0 * np.sin(2 * np.pi * t / 600.0)  # 10-minute sweeps, 500..11500 rpm
    return rpm + np.random.default_rng(0).normal(0.0, 2.0, n)


def float64_payloads(values: np.ndarray):
    """CDR of std_msgs/Float64 for every value, packed (header 00 01 00 00, then the double)."""
    from gear_dynamics_ros.recording.mcap_bulk import PackedMessages

    n = values.size
    raw = np.zeros((n, 12), np.uint8)
    raw[:, 1] = 1
    raw[:, 4:] = values.astype("<f8").view(np.uint8).reshape(n, 8)
    return PackedMessages(raw.ravel(), np.arange(n, dtype=np.int64) * 12, np.full(n, 12, np.int64))


def make_bag(folder: Path, seconds: float) -> int:
    from gear_dynamics_ros.recording.mcap_log import Rosbag2McapWriter
    from gear_dynamics_ros.recording.rosbags_types import definition

    n = int(seconds * 1000)
    rpm = speeds_rpm(n)
    log_ns = T0_NS + np.arange(n, dtype=np.int64) * 1_000_000
    writer = Rosbag2McapWriter(folder, chunk_interval=3600.0)
    writer.add_topic("/sun_speed", "std_msgs/msg/Float64", 1000, type_hash="", definition=definition("std_msgs/msg/Float64"))
    step = 200_000
    for a in range(0, n, step):
        writer.write_many("/sun_speed", float64_payloads(rpm[a : a + step]), log_ns[a : a + step])
    writer.close()
    if not writer.healthy:
        raise SystemExit(f"bench_replay: could not write {folder}: {writer.error}")
    return n


def make_sqlite_bag(mcap_folder: Path, folder: Path) -> None:
    """The same messages in a Humble-style sqlite3 bag (schema 3: no message definitions)."""
    from gear_dynamics_ros.recording.bag_reader import read_field

    series = read_field(mcap_folder, "/sun_speed")
    folder.mkdir(parents=True, exist_ok=True)
    db = folder / f"{folder.name}_0.db3"
    con = sqlite3.connect(db)
    con.executescript(
        "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);"
        "CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, metadata TEXT NOT NULL);"
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,"
        " serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);"
        "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, timestamp INTEGER NOT NULL,"
        " data BLOB NOT NULL);"
        "CREATE INDEX timestamp_idx ON messages (timestamp ASC);"
        "INSERT INTO schema VALUES (3, 'humble');"
        "INSERT INTO topics VALUES (1, '/sun_speed', 'std_msgs/msg/Float64', 'cdr', '');"
    )
    payloads = float64_payloads(series.values)
    rows = zip(series.log_time_ns.tolist(), (payloads[i] for i in range(len(payloads))), strict=True)
    con.executemany("INSERT INTO messages (topic_id, timestamp, data) VALUES (1, ?, ?)", rows)
    con.commit()
    con.close()
    (folder / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n"
        f"  relative_file_paths:\n    - {db.name}\n  ros_distro: humble\n"
    )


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


def run_command(bag: Path, out: Path, rrd: bool) -> dict:
    """`gear-dynamics replay` in a new process, as a user runs it: wall from start to exit,
    CPU of it and its children (the rerun worker, the drawing process)."""
    argv = [sys.executable, "-m", "gear_dynamics_ros.cli", "replay", str(bag), "--speed-topic", "/sun_speed"]
    argv += ["--member", "sun", "--units", "rpm", "--output", str(out), "--progress", "off"] + ([] if rrd else ["--no-rrd"])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    shutil.rmtree(out, ignore_errors=True)
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.perf_counter()
    done = subprocess.run(argv, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - wall
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"bench_replay: {' '.join(argv)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    missing = [k for k in ("campbell:", "mcap:", "rrd:" if rrd else "summary:") if f"\n{k} " not in "\n" + done.stdout]
    if missing or "_error:" in done.stdout:
        raise SystemExit(f"bench_replay: an output is missing or failed ({missing}):\n{done.stdout[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "load_1min": load}


def run_parts(bag: Path, out: Path, rrd: bool) -> dict:
    """The parts, in this process, in the command's order (replay_command.run_replay_command)."""
    from gear_dynamics_ros.replay import replay, write_outputs
    from gear_dynamics_ros.replay_command import EarlyOutputs

    shutil.rmtree(out, ignore_errors=True)
    wall, cpu = time.perf_counter(), time.process_time()
    early = EarlyOutputs(out, rrd)
    result = replay(bag, "/sun_speed", member="sun", units="rpm")
    write_outputs(result, out, period=0.01, rrd=rrd, stream=early.stream, png=early.png)
    parts = dict(result.timings_s)
    parts["in_process"] = time.perf_counter() - wall
    return {
        "messages": int(result.reasons.size),
        "parts_s": parts,
        "parts_cpu_s": dict(result.cpu_s),
        "cpu_s": time.process_time() - cpu,
    }


def run_case(name: str, bag: Path, out: Path, rrd: bool, repeat: int) -> dict:
    runs = [run_command(bag, out, rrd) for _ in range(max(1, repeat))]
    case = run_parts(bag, out.with_name(out.name + "-parts"), rrd)
    case["command_runs"] = runs
    case["whole_s"] = statistics.median(r["wall_s"] for r in runs)
    case["whole_cpu_s"] = statistics.median(r["cpu_s"] for r in runs)
    case["target_s"] = TARGETS_S.get(name)
    return case


def print_case(name: str, figures: dict, rrd: bool) -> None:
    p = figures["parts_s"]
    order = ["reading", "model", "analysis", "timeline", "bands", "campbell", "mcap", "rrd", "campbell_wait", "summary"]
    text = ", ".join(f"{k} {p[k]:.2f}" for k in order if k in p)
    n = figures["messages"]
    with_rrd = "with" if rrd else "without"
    runs = figures["command_runs"]
    target = figures["target_s"]
    verdict = "" if target is None else f" (target <= {target:g} s: {'met' if figures['whole_s'] <= target else 'NOT met'})"
    print(
        f"{name}: {n} messages; whole replay (gear-dynamics replay, {with_rrd} .rrd, median of {len(runs)}):"
        f" {figures['whole_s']:.2f} s wall{verdict}, {figures['whole_cpu_s']:.2f} s CPU with its children"
    )
    print("  runs [s]: " + ", ".join(f"{r['wall_s']:.2f} (load {r['load_1min']:.2f})" for r in runs))
    print(f"  parts in this process, imports done [s]: {text}; together {p['in_process']:.2f} ({figures['cpu_s']:.2f} CPU)")
    c = figures["parts_cpu_s"]
    print(f"  parts, CPU [s]: {', '.join(f'{k} {c[k]:.2f}' for k in order if k in c)}")
    print(f"  reading + analysis: {n / (p['reading'] + p['analysis']) / 1e6:.2f} M msg/s")


def make_listening_bag(folder: Path, seconds: float) -> None:
    from bag_fixtures import rig_bag
    from bench_listen import rig, speed_rpm

    from gear_dynamics_ros.model.kinematics import RPM_PER_RAD_S

    simulator, configs = rig(4, 20000.0)
    t = np.arange(int(seconds * SPEED_RATE_HZ) + 1) / SPEED_RATE_HZ
    entries = [f"/{c.name},{c.name},m/s^2,{np.degrees(c.angle_rad):g},20000" for c in configs]
    topics = {c.name: f"/{c.name}" for c in configs}
    rig_bag(folder, simulator, topics, t, speed_rpm(t) / RPM_PER_RAD_S, parameters={"vibration_channels": entries})


def host_speed_ms() -> float:
    """CPU time of a fixed pure-Python loop [ms], min of 5: how fast this (shared, virtual) host
    runs CPU-bound work now. The listening replay is CPU-bound, and on this machine the same code
    took 2.3x more CPU at one time of day than at another (docs/performance.md, section 12):
    figures taken at different host speeds do not compare."""
    best = float("inf")
    for _ in range(5):
        c0 = time.process_time()
        total = 0
        for i in range(300_000):
            total += i * i
        best = min(best, time.process_time() - c0)
    return 1e3 * best


def run_listening(bag: Path, out: Path, rrd: bool, workers: int | None, serial: bool) -> dict:
    from gear_dynamics_ros.replay import replay, write_outputs
    from gear_dynamics_ros.replay_command import EarlyOutputs

    # as the command does it (replay_command.run_replay_command): the rerun worker and the
    # Campbell process started first, the channels' tasks running while the speed's outputs are written
    wall, cpu = time.perf_counter(), time.process_time()
    early = EarlyOutputs(out, rrd)
    result = replay(bag, "/sun_speed", member="sun", units="rpm", workers=workers, serial=serial, listen_later=True)
    write_outputs(result, out, period=0.01, rrd=rrd, stream=early.stream, png=early.png)
    whole = time.perf_counter() - wall
    p = result.timings_s
    speed_path = ("reading", "model", "analysis")
    not_outputs = (*speed_path, "listening", "listening_wait", "after_listening")
    outputs = sum(v for k, v in p.items() if k not in not_outputs)
    tasks = {ch.channel: {"wall_s": ch.timings_s, "cpu_s": ch.cpu_s} for ch in result.vibration}
    return {
        "samples": int(sum(ch.summary["diagnostics"]["samples_used"] for ch in result.vibration)),
        "speed_reading_s": p["reading"],
        "model_s": p["model"],
        "speed_analysis_s": p["analysis"],
        "listening_s": p["listening"],
        "outputs_s": outputs,
        "outputs_parts_s": {k: v for k, v in p.items() if k not in speed_path and k != "listening"},
        "after_listening_s": p.get("after_listening", 0.0),
        "whole_s": whole,
        "main_process_cpu_s": time.process_time() - cpu,
        "tasks": tasks,
        "matched": {ch.channel: len(ch.report.matched) for ch in result.vibration},
    }


def print_listening(figures: dict, workers) -> None:
    f = figures
    reading = sum(t["wall_s"]["reading"] for t in f["tasks"].values())
    analysis = sum(t["wall_s"]["analysis"] for t in f["tasks"].values())
    cpu = sum(t["cpu_s"]["reading"] + t["cpu_s"]["analysis"] for t in f["tasks"].values())
    print(f"listening: {len(f['tasks'])} channels, {f['samples'] / 1e6:.1f} M samples, workers {workers}")
    print(
        f"  whole replay {f['whole_s']:.1f} s wall (target <= 60 s): speed reading {f['speed_reading_s']:.2f}, model"
        f" {f['model_s']:.2f}, speed analysis {f['speed_analysis_s']:.2f}, listening {f['listening_s']:.1f}"
        f" (tasks submitted to the last channel's result: reading and analysis of every channel), outputs"
        f" {f['outputs_s']:.2f} s (the speed's while the tasks run, each channel's as it returns);"
        f" after the last channel {f['after_listening_s']:.2f} s"
    )
    print(f"  in the tasks, summed over channels: reading {reading:.1f} s, analysis {analysis:.1f} s wall; {cpu:.1f} s CPU")
    print(f"  outputs [s]: {', '.join(f'{k} {v:.2f}' for k, v in f['outputs_parts_s'].items())}")
    print(f"  matched resonances per channel: {f['matched']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default="60s,1h", help=f"comma-separated, of {', '.join(CASES)} (default 60s,1h)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of the command per case (the median is the figure)")
    ap.add_argument("--no-rrd", action="store_true", help="leave out the .rrd (the rerun part)")
    ap.add_argument("--sqlite", action="store_true", help="also read each case as a Humble sqlite3 bag")
    ap.add_argument("--baseline-messages", type=int, default=200_000)
    ap.add_argument("--workdir", default=str(Path(tempfile.gettempdir()) / "gear_dynamics_bench"))
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--listen", type=float, metavar="SECONDS", help="the listening case: a bag of this many seconds (3600)")
    ap.add_argument("--workers", type=int, help="--listen: local Dask workers (default: one per core)")
    ap.add_argument("--serial", action="store_true", help="--listen: every channel in this process")
    args = ap.parse_args()
    from gear_dynamics_ros.model.blas import prefer_single_thread

    prefer_single_thread()  # as the command does (cli.main): the parts in this process run as there
    work = Path(args.workdir)
    work.mkdir(parents=True, exist_ok=True)
    rrd = not args.no_rrd
    figures: dict = {"rrd": rrd, "cases": {}}
    longest = None
    if args.listen:
        bag = work / f"listen_{args.listen:g}s_4x20khz"
        if not (bag / "metadata.yaml").is_file():
            t = time.perf_counter()
            make_listening_bag(bag, args.listen)
            size = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
            print(f"generated {bag} ({size:.0f} MB) in {time.perf_counter() - t:.1f} s")
        figures["host_speed_ms"] = host_speed_ms()
        print(f"host speed: {figures['host_speed_ms']:.1f} ms of CPU for a fixed Python loop (lower = a faster host now)")
        figures["listening"] = run_listening(bag, work / f"replay-listen-{os.getpid()}", rrd, args.workers, args.serial)
        figures["host_speed_ms_after"] = host_speed_ms()
        print(f"host speed after: {figures['host_speed_ms_after']:.1f} ms")
        print_listening(figures["listening"], "serial" if args.serial else (args.workers or os.cpu_count()))
        args.cases = "" if args.cases == ap.get_default("cases") else args.cases
    for name in [c.strip() for c in args.cases.split(",") if c.strip()]:
        if name not in CASES:
            ap.error(f"--cases: {name!r} is not one of {', '.join(CASES)}")
        bag = work / f"speed_{name}_1khz"
        if not (bag / "metadata.yaml").is_file():
            t = time.perf_counter()
            n = make_bag(bag, CASES[name])
            size = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
            print(f"generated {bag} ({n} messages, {size:.1f} MB) in {time.perf_counter() - t:.1f} s")
        longest = bag
        case = run_case(name, bag, work / f"replay-{name}-{os.getpid()}", rrd, args.repeat)
        print_case(name, case, rrd)
        if args.sqlite:
            db = work / f"speed_{name}_1khz_sqlite3"
            if not (db / "metadata.yaml").is_file():
                make_sqlite_bag(bag, db)
            case["sqlite3"] = run_case(name, db, work / f"replay-{name}-sqlite3-{os.getpid()}", rrd, args.repeat)
            print_case(f"{name} (sqlite3)", case["sqlite3"], rrd)
        figures["cases"][name] = case
    if longest is not None:
        count, t_base = baseline(longest / f"{longest.name}_0.mcap", args.baseline_messages)
        base_rate = count / t_base
        last = figures["cases"][name]
        rate = last["messages"] / (last["parts_s"]["reading"] + last["parts_s"]["analysis"])
        figures.update({"baseline_messages_per_s": base_rate, "ratio": rate / base_rate})
        print(
            f"baseline (mcap-ros2-support per-message decode): {count} messages in {t_base:.2f} s = {base_rate / 1e3:.1f} k msg/s"
        )
        print(f"ratio, reading + analysis of {name} over the baseline: {rate / base_rate:.1f} x (target >= 10 x)")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
