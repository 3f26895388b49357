"""Benchmark of the live path (issues 5.2, 11.6, 10.4): the installed node end to end, against a bare rclpy relay.

    source scripts/env.sh kilted      # (or jazzy): needs rclpy and the built packages
    python bench/bench_live.py [--seconds 15] [--rates 500,1000] [--chunk-rate 10000] [--chunk 100]
                               [--startup-runs 3] [--only cases|startup] [--json FILE]

Every case runs three processes of its own: a publisher (this file, ``_publish``: sample i
carries 1000 rpm + i * 1e-4 rpm, on absolute deadlines, as std_msgs/Float64 messages or as
gear_dynamics_msgs/SpeedChunk chunks), the target, and a receiver (``_receive``: every
ResonanceStatus, or the relay's Float64, with time.time_ns() at reception). Targets: the
installed gear_dynamics_node with its default outputs (MCAP on, rerun saving an .rrd), the
node with its outputs off, and a bare rclpy relay (``_relay``: subscribe Float64, publish
Float64, nothing else: what Python rclpy itself costs here). Cases: each target at every
--rates per message; the node at --chunk-rate in SpeedChunks of --chunk samples; the node
and the relay at the highest rate with a busy-loop process on every core.

Per case: the target's CPU share over the measured window (/proc/<pid>/stat, 100 % = one
core), the latency from the publisher's publish of a sample (of its chunk) to the
receiver's reception of its status, p50 / p99 / max, and the messages that got no status
(lost), with what the node itself counted as lost before it (summary.json). One clock,
CLOCK_REALTIME, in all processes. Targets (issue 11.1, this machine): the node takes every
sample at 500 Hz and 1 kHz, its CPU <= 1.5 x the relay's and its p99 <= 2 x the relay's p99
+ 5 ms in the same run; 10 kHz chunked without loss. Start-up (issue 10.4): process start to
the node subscribed and its modal frequencies and spectra received, <= 1.5 s.

On a shared machine the figures are noisy: compare within one run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))  # ros_helpers: isolation, the installed executables, /dev/shm hygiene

BASE_RPM, STEP_RPM = 1000.0, 1e-4  # sample i carries 1000 rpm + i * 1e-4 rpm
WARM_RPM = 600.0
RAD_S_PER_RPM = 2.0 * math.pi / 60.0
CLK_TCK = os.sysconf("SC_CLK_TCK")


# --------------------------------------------------------------------------------------
# /proc readings
# --------------------------------------------------------------------------------------


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process [s] (/proc/<pid>/stat)."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def machine_busy() -> tuple[float, float]:
    """(busy, total) jiffies of all CPUs (/proc/stat): the busy share between two readings."""
    with open("/proc/stat", encoding="ascii") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    idle = v[3] + v[4]
    return float(sum(v) - idle), float(sum(v))


def rss_kb(pid: int, key: str = "VmRSS") -> int:
    with open(f"/proc/{pid}/status", encoding="ascii") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    raise KeyError(key)


class Window:
    """CPU of some processes and of the machine between start() and stop()."""

    def __init__(self, pids: dict[str, int]):
        self.pids = pids

    def start(self) -> None:
        self.t0 = time.monotonic()
        self.cpu0 = {k: cpu_seconds(p) for k, p in self.pids.items()}
        self.m0 = machine_busy()
        self.load0 = os.getloadavg()[0]

    def stop(self) -> dict:
        dt = time.monotonic() - self.t0
        m1 = machine_busy()
        out = {}
        for k, p in self.pids.items():
            try:
                out[f"{k}_cpu_percent"] = 100.0 * (cpu_seconds(p) - self.cpu0[k]) / dt
            except OSError:  # gone already
                out[f"{k}_cpu_percent"] = math.nan
        out["machine_busy_percent"] = 100.0 * (m1[0] - self.m0[0]) / max(1.0, m1[1] - self.m0[1])
        out["machine_cpus"] = os.cpu_count()
        out["load_average_1min"] = [self.load0, os.getloadavg()[0]]
        out["window_s"] = dt
        return out


# --------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------


def percentiles(us: np.ndarray) -> dict:
    if us.size == 0:
        return {"n": 0}
    return {
        "n": int(us.size),
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
        "mean_us": float(us.mean()),
    }


def fmt(p: dict) -> str:
    if not p.get("n"):
        return "no samples"
    return f"p50 {p['p50_us']:8.1f} us   p99 {p['p99_us']:8.1f} us   max {p['max_us']:9.1f} us   (n = {p['n']})"


# --------------------------------------------------------------------------------------
# The isolated ROS environment, the node, the publisher process
# --------------------------------------------------------------------------------------


@dataclass
class Workspace:
    """A temporary directory, a ROS_DOMAIN_ID of this benchmark process, and the Fast DDS janitor."""

    tmp: Path
    domain: int
    env: dict = field(default_factory=dict)

    @classmethod
    def create(cls, keep: bool = False) -> Workspace:
        from ros_helpers import ShmJanitor, ros_env

        tmp = Path(tempfile.mkdtemp(prefix="gear_dynamics_bench_"))
        domain = 200 + os.getpid() % 30  # tests use 10..99, the smoke check 100+, the demo 150+
        ws = cls(tmp, domain, ros_env(domain, tmp))
        if os.environ.get("ROS_DISTRO", "") not in ("", "humble"):
            ws.env.pop("ROS_LOCALHOST_ONLY", None)  # Jazzy and newer: deprecated (ROS_AUTOMATIC_DISCOVERY_RANGE does it)
        ws.keep = keep
        ws.janitor = ShmJanitor()
        for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR", "ROS_HOME"):
            os.environ[key] = ws.env[key]
        for key in ("ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY"):
            if key in ws.env:
                os.environ[key] = ws.env[key]
            else:
                os.environ.pop(key, None)
        return ws

    def close(self) -> None:
        import shutil

        self.janitor.clean()
        if not self.keep:
            shutil.rmtree(self.tmp, ignore_errors=True)


class NodeProcess:
    """The installed gear_dynamics_node in namespace ``ns`` with the given parameters."""

    def __init__(self, ws: Workspace, name: str, params: dict, ns: str = "bench"):
        from ros_helpers import Program, write_params

        self.out = ws.tmp / name
        self.ns = ns
        params = {"rerun_mode": "off", **params, "output_dir": str(self.out)}
        path = write_params(ws.tmp / f"{name}.yaml", f"/{ns}/gear_dynamics", params)
        args = ["--ros-args", "--params-file", str(path), "-r", f"__ns:=/{ns}"]
        self.program = Program("gear_dynamics_node", args, ws.env, ws.tmp / f"{name}.log")
        self.pid = self.program.pid

    def topic(self, name: str) -> str:
        return f"/{self.ns}/{name}"

    def stop(self) -> dict:
        """SIGINT; the counts from its summary.json."""
        status = self.program.stop(signal.SIGINT, timeout=60)
        output = self.program.output()
        self.program.close()
        if status != 0:
            raise RuntimeError(f"gear_dynamics_node exited with {status}:\n{output[-3000:]}")
        return json.loads((self.out / "summary.json").read_text())["counts"]

    def close(self) -> None:
        self.program.close()


def start_publisher(
    ws: Workspace, topic: str, rate: float, seconds: float, warmup: float, out: Path, chunk: int = 0
) -> subprocess.Popen:
    """This file run as the publisher process (see publisher_main); ``chunk`` > 0: SpeedChunks of that many samples."""
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "_publish",
        topic,
        str(rate),
        str(seconds),
        str(warmup),
        str(out),
        str(chunk),
    ]
    return subprocess.Popen(cmd, env=ws.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _init_rclpy():
    import rclpy

    try:
        from rclpy.signals import SignalHandlerOptions

        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    except ImportError:
        rclpy.init()
    return rclpy


def _qos(depth: int):
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

    return QoSProfile(depth=depth, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE)


def publisher_main(argv: list[str]) -> int:
    """Publish sample i = 1000 rpm + i * 1e-4 rpm at ``rate`` on absolute deadlines, as Float64
    messages or (chunk > 0) as SpeedChunks of ``chunk`` samples; save time.time_ns() of every
    publish (per message) to ``out`` (.npz)."""
    topic, rate, seconds, warmup, out = argv[0], float(argv[1]), float(argv[2]), float(argv[3]), Path(argv[4])
    chunk = int(argv[5]) if len(argv) > 5 else 0
    rclpy = _init_rclpy()
    from std_msgs.msg import Float64

    node = rclpy.create_node(f"bench_speed_publisher_{os.getpid()}")
    if chunk:
        from gear_dynamics_msgs.msg import SpeedChunk

        pub = node.create_publisher(SpeedChunk, topic, _qos(1000))
    else:
        pub = node.create_publisher(Float64, topic, _qos(5000))
    deadline = time.monotonic() + 120.0
    while pub.get_subscription_count() < 1:
        if time.monotonic() > deadline:
            print("publisher: no subscriber within 120 s", flush=True)
            return 1
        time.sleep(0.05)
    time.sleep(1.0)  # discovery both ways (the receiver of the statuses too)
    per_msg = chunk or 1
    msg_rate = rate / per_msg
    n_msgs = int(round((warmup + seconds) * msg_rate))
    warm = int(round(warmup * msg_rate))
    sent = np.zeros(n_msgs, dtype=np.int64)
    late = np.zeros(n_msgs, dtype=np.float64)
    msg = SpeedChunk(sample_rate_hz=rate, member="sun", unit="rpm") if chunk else Float64()
    t0_ns = time.time_ns()
    start = time.monotonic() + 0.1
    cpu0, wall0 = time.process_time(), time.monotonic()
    for k in range(n_msgs):
        if k == warm:
            cpu0, wall0 = time.process_time(), time.monotonic()
        due = start + k / msg_rate
        while True:
            now = time.monotonic()
            if now >= due:
                break
            time.sleep(due - now if due - now > 2e-4 else 0)
        if chunk:
            msg.sequence = k
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0_ns + int(k * chunk * 1e9 / rate), 1_000_000_000)
            msg.samples = (BASE_RPM + (k * chunk + np.arange(chunk)) * STEP_RPM).tolist()
        else:
            msg.data = BASE_RPM + k * STEP_RPM
        sent[k] = time.time_ns()
        pub.publish(msg)
        late[k] = now - due
    cpu_percent = 100.0 * (time.process_time() - cpu0) / max(1e-9, time.monotonic() - wall0)
    np.savez(out, sent_ns=sent, late_s=late, warm=warm, rate=rate, chunk=chunk, cpu_percent=cpu_percent)
    print(f"publisher: {n_msgs} messages, lateness p99 {np.percentile(late, 99) * 1e6:.0f} us", flush=True)
    time.sleep(1.0)  # let the reliable writer finish
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def receiver_main(argv: list[str]) -> int:
    """Subscribe to ``topic`` (ResonanceStatus, or Float64 from the relay) until SIGINT; save, per
    message, the sample number its speed carries and its middleware reception time (.npz).

    Raw, every queued message taken in one callback (the node's own compat.subscribe_batches)
    and the one field read from the CDR at its offset: the receiver must not be what lags.
    The reception time is the rmw's ``received_timestamp``, so the latency is publish -> the
    status delivered here, whatever this process's executor does after."""
    import struct

    from gear_dynamics_ros.ros import compat

    topic, kind, out = argv[0], argv[1], Path(argv[2])
    rclpy = _init_rclpy()
    node = rclpy.create_node(f"bench_status_receiver_{os.getpid()}")
    seq, rx = [], []
    if kind == "status":
        from gear_dynamics_msgs.msg import ResonanceStatus as msg_type

        offset, scale = 20, 1.0 / RAD_S_PER_RPM  # sun_speed_rad_s: after the stamp and an empty frame_id
    else:
        from std_msgs.msg import Float64 as msg_type

        offset, scale = 4, 1.0

    def on_batch(batch):
        for payload, info in batch:
            rx.append(int(info.get("received_timestamp") or time.time_ns()))
            seq.append(round((struct.unpack_from("<d", payload, offset)[0] * scale - BASE_RPM) / STEP_RPM))

    compat.subscribe_batches(node, msg_type, topic, on_batch, _qos(20000), limit=20000)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print("receiver: ready", flush=True)
    count_file = out.with_suffix(".count")
    next_report = 0.0
    while not stop:
        executor.spin_once(timeout_sec=0.1)
        if time.monotonic() >= next_report:  # progress for the benchmark: how many so far
            count_file.write_text(str(len(seq)))
            next_report = time.monotonic() + 0.5
    np.savez(out, seq=np.array(seq, dtype=np.int64), rx_ns=np.array(rx, dtype=np.int64), cpu_s=time.process_time())
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def relay_main(argv: list[str]) -> int:
    """The bare rclpy relay: subscribe Float64 ``in``, publish it on ``out``; nothing else.
    A third argument ``events`` spins rclpy's EventsExecutor instead (bench/live_threads.py:
    for comparison only; the floor of the targets is the default, SingleThreadedExecutor)."""
    rclpy = _init_rclpy()
    from std_msgs.msg import Float64

    node = rclpy.create_node(f"bench_relay_{os.getpid()}")
    pub = node.create_publisher(Float64, argv[1], _qos(1000))
    node.create_subscription(Float64, argv[0], pub.publish, _qos(1000))
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    from rclpy.executors import SingleThreadedExecutor

    if argv[2:] == ["events"]:
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not stop:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _child(ws: Workspace, *args: str, stdout=subprocess.DEVNULL) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), *args], env=ws.env, stdout=stdout, stderr=subprocess.STDOUT, text=True
    )


def _stop(proc: subprocess.Popen, timeout: float = 60.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class CpuHog:
    """A busy-loop process per core (the benchmark's own children, ended by their pids)."""

    def __init__(self, n: int):
        self.procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]

    def close(self) -> None:
        for p in self.procs:
            p.kill()
            p.wait()


# --------------------------------------------------------------------------------------
# One end-to-end case
# --------------------------------------------------------------------------------------


@dataclass
class Case:
    target: str  # "node" (default outputs), "node-outputs-off", "relay"
    rate: float
    chunk: int = 0  # samples per SpeedChunk; 0 = one Float64 per sample
    hog: bool = False

    @property
    def name(self) -> str:
        feed = f"{self.rate / 1000:g} kHz" + (f" in chunks of {self.chunk}" if self.chunk else " per message")
        return f"{self.target}, {feed}" + (", CPU hog on every core" if self.hog else "")


def wait_received(count_file: Path, quiet_s: float = 3.0) -> None:
    """Until the receiver's count has not grown for quiet_s: everything still on its way has arrived."""
    last, since = None, time.monotonic()
    while time.monotonic() - since < quiet_s:
        time.sleep(0.25)
        try:
            now = count_file.read_text()
        except OSError:
            now = None
        if now != last:
            last, since = now, time.monotonic()


def parse_node_params(ap: argparse.ArgumentParser, items: list[str]) -> dict:
    """--node-param NAME=VALUE items as a dict of YAML values."""
    import yaml

    node_params = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            ap.error(f"--node-param: {item!r} is not NAME=VALUE")
        node_params[name.strip()] = yaml.safe_load(value)
    return node_params


def run_case(ws: Workspace, case: Case, seconds: float, warmup: float, index: int, node_params: dict | None = None) -> dict:
    name = f"case{index}"
    ns = f"bench{index}"
    hog = CpuHog(os.cpu_count() or 2) if case.hog else None
    try:
        if case.target == "relay":
            in_topic, out_topic = f"/{ns}/sun_speed", f"/{ns}/relayed"
            target = _child(ws, "_relay", in_topic, out_topic)
            pid, node = target.pid, None
            receiver = _child(ws, "_receive", out_topic, "float64", str(ws.tmp / f"{name}_rx.npz"), stdout=subprocess.PIPE)
        else:
            params = (
                {"mcap_enabled": True, "rerun_mode": "save"}
                if case.target == "node"
                else {"mcap_enabled": False, "rerun_mode": "off"}
            )
            if case.chunk:
                params.update({"sun_speed_topic": "", "speed_chunk_topic": "speed_chunks"})
            params.update(node_params or {})
            node = NodeProcess(ws, name, params, ns=ns)
            pid, target = node.pid, None
            in_topic = node.topic("speed_chunks" if case.chunk else "sun_speed")
            receiver = _child(
                ws, "_receive", node.topic("resonance_status"), "status", str(ws.tmp / f"{name}_rx.npz"), stdout=subprocess.PIPE
            )
        receiver.stdout.readline()  # "receiver: ready"
        publisher = start_publisher(ws, in_topic, case.rate, seconds, warmup, ws.tmp / f"{name}_tx.npz", case.chunk)
        window = Window({"target": pid, "receiver": receiver.pid})
        started = False
        t_start = time.monotonic()
        while publisher.poll() is None:
            time.sleep(0.05)
            if not started and time.monotonic() - t_start > warmup + 1.0:  # the measured part (after discovery, warm-up)
                window.start()
                started = True
        cpu = window.stop() if started else {}
        pub_out = publisher.stdout.read().strip()
        wait_received(ws.tmp / f"{name}_rx.count")
        counts = node.stop() if node is not None else {}
        if target is not None:
            _stop(target)
        _stop(receiver)
    finally:
        if hog is not None:
            hog.close()
    tx, rx = np.load(ws.tmp / f"{name}_tx.npz"), np.load(ws.tmp / f"{name}_rx.npz")
    chunk = int(tx["chunk"])
    per_msg = chunk or 1
    warm = int(tx["warm"])
    n_msgs = tx["sent_ns"].size
    seq, rx_ns = rx["seq"], rx["rx_ns"]
    msg_of = seq // per_msg  # the message that carried the status's sample
    ok = (msg_of >= warm) & (msg_of < n_msgs)
    latency_us = (rx_ns[ok] - tx["sent_ns"][msg_of[ok]]) * 1e-3
    got = np.unique(msg_of[ok]).size
    expected = n_msgs - warm
    out = {
        "case": case.name,
        "target": case.target,
        "rate_hz": case.rate,
        "chunk": chunk,
        "hog": case.hog,
        "seconds": seconds,
        "messages_published": int(expected),
        "messages_with_status": int(got),
        "lost": int(expected - got),
        "latency": percentiles(latency_us),
        "publisher": pub_out,
        "publisher_cpu_percent": float(tx["cpu_percent"]),
        **cpu,
    }
    if counts:
        out["node_lost_before_node_counted"] = int(counts.get("lost_before_node", -1))
        out["node_accepted"] = int(counts["accepted"])
    return out


def measure_startup(ws: Workspace, repeats: int) -> dict:
    """Process start -> the node subscribed to its speed topic and its modal frequencies and
    spectra received (transient local), default parameters (MCAP on, rerun saving)."""
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

    latched = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    # the node's Python writes and reads .pyc caches as a rig's does (this machine's shell sets
    # PYTHONDONTWRITEBYTECODE, and colcon's symlinked sources would then be compiled at every start:
    # ~0.3 s); the caches go to a folder of the run, filled by a first start that is not counted
    saved_env = ws.env
    ws.env = {k: v for k, v in saved_env.items() if k != "PYTHONDONTWRITEBYTECODE"}
    ws.env["PYTHONPYCACHEPREFIX"] = str(ws.tmp / "pycache")
    try:
        return _startup_runs(ws, repeats, latched)
    finally:
        ws.env = saved_env


def _startup_runs(ws: Workspace, repeats: int, latched) -> dict:
    import rclpy
    from gear_dynamics_msgs.msg import MeshForceSpectra, ModalFrequencies
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64

    times = []
    for k in range(-1, repeats):  # k = -1: the warm-up start (fills the .pyc caches), not counted
        context = Context()
        rclpy.init(context=context)
        peer = rclpy.create_node(f"bench_startup_{os.getpid()}_{k + 1}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(peer)
        ns = f"startup{k}" if k >= 0 else "startup_warmup"
        got = {"modes": None, "spectra": None}
        for key, cls, name in (
            ("modes", ModalFrequencies, "modal_frequencies"),
            ("spectra", MeshForceSpectra, "mesh_force_spectra"),
        ):
            peer.create_subscription(
                cls, f"/{ns}/{name}", lambda _m, key=key, got=got: got.__setitem__(key, time.monotonic()), latched
            )
        pub = peer.create_publisher(Float64, f"/{ns}/sun_speed", _qos(10))
        executor.spin_once(timeout_sec=0.2)
        t0 = time.monotonic()
        node = NodeProcess(ws, ns, {"mcap_enabled": True, "rerun_mode": "save"}, ns=ns)
        subscribed = None
        try:
            while time.monotonic() - t0 < 120 and (subscribed is None or None in got.values()):
                executor.spin_once(timeout_sec=0.005)
                if subscribed is None and pub.get_subscription_count() >= 1:
                    subscribed = time.monotonic()
            node.stop()
        finally:
            node.close()
            executor.shutdown(timeout_sec=1.0)
            peer.destroy_node()
            rclpy.try_shutdown(context=context)
        if k >= 0:
            times.append({"subscribed_s": subscribed - t0, "modes_s": got["modes"] - t0, "spectra_s": got["spectra"] - t0})
    ready = [max(t.values()) for t in times]
    return {"runs": times, "ready_median_s": float(np.median(ready)), "target_s": 1.5}


# --------------------------------------------------------------------------------------


def default_cases(rates: list[float], chunk_rate: float, chunk: int) -> list[Case]:
    cases = []
    for rate in rates:
        cases += [Case("node", rate), Case("node-outputs-off", rate), Case("relay", rate)]
    cases += [Case("node", chunk_rate, chunk), Case("node-outputs-off", chunk_rate, chunk)]
    cases += [Case("node", max(rates)), Case("relay", max(rates))]
    cases[-2].hog = cases[-1].hog = True
    return cases


def print_row(r: dict) -> None:
    lat = r["latency"]
    counted = f", node counted {r['node_lost_before_node_counted']} lost" if "node_lost_before_node_counted" in r else ""
    print(
        f"  {r['case']:<52} CPU {r.get('target_cpu_percent', math.nan):5.0f} %  "
        f"latency p50 {lat.get('p50_us', math.nan) / 1e3:8.2f} ms  p99 {lat.get('p99_us', math.nan) / 1e3:8.2f} ms  "
        f"max {lat.get('max_us', math.nan) / 1e3:8.2f} ms  lost {r['lost']} of {r['messages_published']} messages{counted}; "
        f"machine busy {r.get('machine_busy_percent', math.nan):.0f} %",
        flush=True,
    )


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] in ("_publish", "_receive", "_relay"):
        return {"_publish": publisher_main, "_receive": receiver_main, "_relay": relay_main}[sys.argv[1]](sys.argv[2:])
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=15.0, help="measured seconds per case (default 15)")
    ap.add_argument("--warmup", type=float, default=2.0, help="seconds at the rate before measuring")
    ap.add_argument("--rates", default="500,1000", help="per-message rates [Hz] (default 500,1000)")
    ap.add_argument("--chunk-rate", type=float, default=10000.0, help="chunked rate [Hz] (default 10000)")
    ap.add_argument("--chunk", type=int, default=100, help="samples per SpeedChunk (default 100)")
    ap.add_argument("--startup-runs", type=int, default=3, help="start-up measurements (default 3; 0 = none)")
    ap.add_argument("--only", choices=("cases", "startup"), help="run only this part")
    ap.add_argument("--cases", metavar="TEXT", help="run only the cases whose name contains TEXT (e.g. 'chunks')")
    ap.add_argument("--no-hog", action="store_true", help="leave out the rows with a CPU hog on every core")
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory (logs, MCAP files)")
    ap.add_argument(
        "--node-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a node parameter for every node case (YAML value, e.g. speed_batch_window_ms=0); repeatable",
    )
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = ap.parse_args()
    node_params = parse_node_params(ap, args.node_param)
    try:
        import rclpy  # noqa: F401
    except ImportError:
        print("bench_live: rclpy is not importable: source scripts/env.sh kilted (or jazzy) first", file=sys.stderr)
        return 2
    from ros_helpers import executable

    if not executable("gear_dynamics_node").exists():
        print(f"bench_live: {executable('gear_dynamics_node')} is missing: run bash scripts/setup.sh", file=sys.stderr)
        return 2
    ws = Workspace.create(keep=args.keep)
    results: dict = {"distro": os.environ.get("ROS_DISTRO", ""), "cpus": os.cpu_count(), "cases": [], "startup": None}
    print(f"live path benchmark, ROS 2 {results['distro'] or '?'}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")
    try:
        if args.only != "startup":
            rates = [float(r) for r in args.rates.split(",") if r.strip()]
            print(f"end to end: publisher process -> target -> receiver process, {args.seconds:g} s per case")
            for i, case in enumerate(default_cases(rates, args.chunk_rate, args.chunk)):
                if (args.cases and args.cases not in case.name) or (args.no_hog and case.hog):
                    continue
                r = run_case(ws, case, args.seconds, args.warmup, i, node_params)
                results["cases"].append(r)
                print_row(r)
            by = {(r["target"], r["rate_hz"], r["chunk"], r["hog"]): r for r in results["cases"]}
            for rate in rates:
                node, relay = by.get(("node", rate, 0, False)), by.get(("relay", rate, 0, False))
                if node and relay:
                    cpu_ratio = node["target_cpu_percent"] / max(1e-9, relay["target_cpu_percent"])
                    p99_bound = 2 * relay["latency"].get("p99_us", math.nan) + 5000
                    print(
                        f"  {rate:g} Hz, node vs relay (same run): CPU x{cpu_ratio:.2f} (target <= 1.5), "
                        f"p99 {node['latency'].get('p99_us', math.nan) / 1e3:.2f} ms vs bound {p99_bound / 1e3:.2f} ms "
                        f"(2 x relay p99 + 5 ms), lost {node['lost']} (target 0)"
                    )
        if args.only != "cases" and args.startup_runs:
            s = measure_startup(ws, args.startup_runs)
            results["startup"] = s
            runs = "; ".join(
                f"subscribed {t['subscribed_s']:.2f} s, modes {t['modes_s']:.2f} s, spectra {t['spectra_s']:.2f} s"
                for t in s["runs"]
            )
            print(
                "start-up (process start -> subscribed, modes and spectra received): "
                f"median {s['ready_median_s']:.2f} s (target <= 1.5 s); {runs}"
            )
    finally:
        ws.close()
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
