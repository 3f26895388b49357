"""The installed gear_dynamics_node under load, MCAP recording on (issue 6.4).

Run inside a distro's environment (both are supported):

    bash -c 'source scripts/env.sh kilted && python -m pytest -q test/test_load_ros.py'
    bash -c 'source scripts/env.sh jazzy  && python -m pytest -q test/test_load_ros.py'

A longer soak is opt-in: ``GEAR_DYNAMICS_SOAK_S=600 python -m pytest -q test/test_load_ros.py``
(seconds of 1 kHz input; default 25).

* 1 kHz speed input for the soak: no crash, the node's resident memory flat after warm-up
  (the slope of VmRSS against time within a generous bound: a leak of one message per
  sample would be several times over it), and every sample that reached the node is in the
  MCAP (speed messages in the file == the node's accepted + rejected + ignored counts;
  statuses in the file == statuses it published).
* 10 kHz bursts (2000 samples each, from a reliable publisher of depth 5000): the same
  accounting. The node takes every sample waiting in one callback; should a burst still
  outrun its subscription's queue (1000, keep last), the oldest waiting samples are lost
  *before* the node sees them, and the node counts exactly those (publication sequence
  numbers): taken + counted as lost == published. What the node took is recorded, every
  one, with log times that never step back.

No assertion is about time. Isolation as in test_node_ros (ros_helpers): the installed
executable, a namespace and ROS_DOMAIN_ID of this test process, localhost discovery,
ROS_LOG_DIR / ROS_HOME under tmp_path.
"""

from __future__ import annotations

import json
import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy", reason="rclpy is not importable: source scripts/env.sh kilted|jazzy first")
pytest.importorskip("gear_dynamics_msgs", reason="gear_dynamics_msgs is not importable: source scripts/env.sh first")
pytest.importorskip("mcap")

from ros_helpers import Program, RosPeer, executable, isolated_peer, ros_env, write_params  # noqa: E402

if not executable("gear_dynamics_node").exists():
    pytest.skip(
        f"{executable('gear_dynamics_node')} is missing: run bash scripts/setup.sh (--distro jazzy) first",
        allow_module_level=True,
    )

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

NS = f"gdload{os.getpid()}"
NODE_FQ = f"/{NS}/gear_dynamics"
WARM_RPM = 600.0
START_TIMEOUT = 90.0
WAIT = 90.0
SOAK_S = float(os.environ.get("GEAR_DYNAMICS_SOAK_S") or 25.0)
WARM_UP_S = min(10.0, 0.3 * SOAK_S)  # RSS before this is start-up (allocator, caches), not growth
RSS_PERIOD_S = 0.5
#: generous: a leak of one Float64 + one ResonanceStatus message object per sample (> 500 B)
#: at 1 kHz is > 30 MB/min; allocator noise over a 15 s window is a few MB/min at most
MAX_RSS_SLOPE_MB_PER_MIN = 12.0
BURSTS, BURST_SIZE, BURST_RATE_HZ = 3, 2000, 10000.0

QOS_SPEED = QoSProfile(depth=5000, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE)
QOS_DIAG = QoSProfile(depth=500, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE)
PARAMS = {"mcap_enabled": True, "rerun_mode": "off"}


def topic(name: str) -> str:
    return f"/{NS}/{name}"


def sample_rpm(i: int) -> float:
    """Sample i carries its number: 1000 rpm + i * 1e-4 rpm (OK level throughout)."""
    return 1000.0 + i * 1e-4


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    """The in-test rclpy peer on this test process's own domain."""
    with isolated_peer(tmp_path_factory.mktemp("ros_peer"), "gear_dynamics_load_peer") as peer:
        yield peer


class Run:
    """One node under test, the in-test publisher and a /diagnostics listener."""

    def __init__(self, ros: RosPeer, tmp_path: Path):
        self.ros = ros
        self.out = tmp_path / "out"
        params = write_params(tmp_path / "node.yaml", NODE_FQ, {**PARAMS, "output_dir": str(self.out)})
        args = ["--ros-args", "--params-file", str(params), "-r", f"__ns:=/{NS}"]
        self.node = Program("gear_dynamics_node", args, ros_env(ros.domain, tmp_path), tmp_path / "node.log")
        self.pub = ros.node.create_publisher(Float64, topic("sun_speed"), QOS_SPEED)
        self.arrays: list = []
        self.sub = ros.node.create_subscription(DiagnosticArray, "/diagnostics", self.arrays.append, QOS_DIAG)
        self.rss: list[tuple[float, int]] = []  # (monotonic s, VmRSS kB)

    def close(self) -> None:
        self.node.close()
        self.ros.node.destroy_subscription(self.sub)
        self.ros.node.destroy_publisher(self.pub)

    def publish(self, rpm: float) -> None:
        self.pub.publish(Float64(data=float(rpm)))

    def handled(self) -> int:
        """accepted + rejected + ignored, per the node's latest diagnostics."""
        for array in reversed(self.arrays):
            for s in array.status:
                v = {kv.key: kv.value for kv in s.values}
                if v.get("node") == NODE_FQ:
                    return int(v["accepted_samples"]) + int(v["rejected_samples"]) + int(v["ignored_held_at_rest"])
        return 0

    def wait_for_node(self) -> None:
        assert self.ros.spin_until(lambda: self.pub.get_subscription_count() >= 1, START_TIMEOUT, while_alive=self.node), (
            self.node.output()
        )
        for _ in range(int(WAIT / 0.2)):
            self.publish(WARM_RPM)
            if self.ros.spin_until(lambda: self.handled() >= 1, 0.2, while_alive=self.node):
                return
        raise AssertionError(f"no warm-up sample taken; output:\n{self.node.output()}")

    def sample_rss(self) -> None:
        with open(f"/proc/{self.node.pid}/status", encoding="ascii") as f:
            kb = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
        self.rss.append((time.monotonic(), kb))

    def paced(self, values, rate_hz: float, busy: bool = False) -> None:
        """Publish at rate_hz on absolute deadlines (busy-waiting for rates above what sleep resolves);
        the peer spins, and the node's RSS is sampled, while waiting."""
        start = time.monotonic()
        next_rss = start
        for i, v in enumerate(values):
            deadline = start + i / rate_hz
            now = time.monotonic()
            if now >= next_rss:
                self.sample_rss()
                next_rss = now + RSS_PERIOD_S
            if not busy:
                while (delay := deadline - time.monotonic()) > 0:
                    self.ros.executor.spin_once(timeout_sec=delay)
            else:
                while time.monotonic() < deadline:
                    pass
            self.publish(v)

    def wait_settled(self, quiet_s: float = 3.0) -> int:
        """Until the node's count has not changed for quiet_s (it has taken all it will); the count.

        No time budget: as long as the count moves, the node is still working through its queue."""
        self.ros.spin_until_progress(lambda: False, self.handled, idle_s=quiet_s, while_alive=self.node)
        return self.handled()

    def stop(self) -> dict:
        assert self.node.stop(signal.SIGINT, timeout=WAIT) == 0, self.node.output()
        out = self.node.output()
        assert "Traceback" not in out, out
        return json.loads((self.out / "summary.json").read_text(encoding="utf-8"))["counts"]

    def recorded(self) -> tuple[dict[str, int], list[float], int]:
        """Per-topic message counts from the finalised MCAP's summary, the recorded speeds in file
        (= processing) order, and how often their log time (the reception stamp) goes backwards."""
        (path,) = sorted(self.out.glob("*.mcap"))
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            assert summary is not None, "the MCAP was not finalised"
            per_topic = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
            # file order, not log-time order: under bursts the middleware's reception stamps are
            # not always monotonic in delivery order, and a log-time-ordered read would reorder
            messages = [m for _, _, m in reader.iter_messages(topics=[topic("sun_speed")], log_time_order=False)]
        speeds = [deserialize_message(m.data, Float64).data for m in messages]
        backwards = int(np.count_nonzero(np.diff([m.log_time for m in messages]) < 0))
        assert len(speeds) == per_topic[topic("sun_speed")]
        return per_topic, speeds, backwards


@pytest.fixture
def run(ros, tmp_path):
    r = Run(ros, tmp_path)
    yield r
    r.close()


def assert_all_taken_are_recorded(counts: dict, per_topic: dict) -> None:
    assert counts["internal_errors"] == 0 and counts["recorder_errors"] == 0
    taken = counts["accepted"] + counts["rejected_total"] + counts["ignored_held_at_rest"]
    assert per_topic[topic("sun_speed")] == taken, "a speed sample the node took is missing from the MCAP"
    assert per_topic[topic("resonance_status")] == counts["statuses_published"] == counts["accepted"]


def rss_slope_mb_per_min(rss: list[tuple[float, int]], warm_up_s: float) -> tuple[float, float, float]:
    """Theil-Sen slope of VmRSS after the warm-up [MB/min], and the RSS at the start and end of that window [MB].

    Theil-Sen (the median of the pairwise slopes), not least squares: a leak grows the RSS all
    along and gives its rate either way, but one step of a few MB (a queue or allocator arena
    grown once while a loaded node caught up, then flat) gave least squares 15.9 MB/min over the
    15 s window in a CI run with every core busy, and a leak-free node failed the bound."""
    from scipy.stats import theilslopes

    t = np.array([s for s, _ in rss]) - rss[0][0]
    mb = np.array([kb for _, kb in rss]) / 1024.0
    keep = t >= warm_up_s
    assert keep.sum() >= 10, f"only {int(keep.sum())} RSS samples after the warm-up"
    slope = float(theilslopes(mb[keep], t[keep])[0]) * 60.0
    return slope, float(mb[keep][0]), float(mb[keep][-1])


def test_1khz_soak_memory_flat_and_every_sample_taken_is_recorded(run, record_property):
    run.wait_for_node()
    n = int(SOAK_S * 1000)
    values = [sample_rpm(i) for i in range(n)]
    for i in range(499, n, 997):
        values[i] = math.nan  # the rejected path too
    run.paced(values, 1000.0)
    run.sample_rss()
    run.wait_settled()
    run.sample_rss()
    counts = run.stop()
    per_topic, speeds, backwards = run.recorded()
    assert_all_taken_are_recorded(counts, per_topic)
    measured = [v for v in speeds if v != WARM_RPM]
    assert counts["rejected"]["nan"] == sum(math.isnan(v) for v in measured)
    finite = np.array([v for v in measured if math.isfinite(v)])
    assert np.all(np.diff(finite) > 0), "recorded out of order"
    assert backwards == 0, "recorded log times step back"
    if sequence_numbers_known(run):
        assert counts["lost_before_node"] == n - len(measured), "every sample lost before the node is counted"

    slope, first, last = rss_slope_mb_per_min(run.rss, WARM_UP_S)
    lost = n - len(measured)
    print(
        f"\n1 kHz soak {SOAK_S:g} s: {n} published, {len(measured)} taken and recorded, {lost} lost before the node; "
        f"RSS {first:.1f} -> {last:.1f} MB after {WARM_UP_S:g} s warm-up, slope {slope:+.2f} MB/min "
        f"(bound {MAX_RSS_SLOPE_MB_PER_MIN} MB/min)"
    )
    record_property("soak_lost_samples", lost)
    record_property("soak_rss_slope_mb_per_min", round(slope, 3))
    assert slope < MAX_RSS_SLOPE_MB_PER_MIN, f"RSS grows {slope:.2f} MB/min after warm-up: {run.rss}"


def sequence_numbers_known(run: Run) -> bool:
    """Whether the rmw gives publication sequence numbers here (Iron and newer with Fast DDS), per summary.json."""
    summary = json.loads((run.out / "summary.json").read_text(encoding="utf-8"))
    return all(v["detection"] == "publication sequence numbers" for v in summary["inputs"].values())


def test_10khz_bursts_every_sample_taken_is_recorded(run, record_property):
    run.wait_for_node()
    taken_before = run.wait_settled(quiet_s=1.0)
    per_burst = []
    for b in range(BURSTS):
        values = [sample_rpm(b * BURST_SIZE + i) for i in range(BURST_SIZE)]
        run.paced(values, BURST_RATE_HZ, busy=True)
        now = run.wait_settled(quiet_s=2.0)
        per_burst.append(now - taken_before)
        taken_before = now
    counts = run.stop()
    per_topic, speeds, backwards = run.recorded()
    assert_all_taken_are_recorded(counts, per_topic)
    measured = [v for v in speeds if v != WARM_RPM]
    assert np.all(np.diff(measured) > 0), "recorded out of order"
    assert len(measured) == sum(per_burst)
    index = np.rint((np.array(measured) - 1000.0) / 1e-4).astype(int)
    lost = BURSTS * BURST_SIZE - len(measured)
    assert backwards == 0, "recorded log times step back"
    if counts.get("lost_before_node") is not None and sequence_numbers_known(run):
        assert counts["lost_before_node"] == lost, "every sample lost before the node is counted"
    print(
        f"\n10 kHz bursts: {BURSTS} x {BURST_SIZE} published, taken per burst {per_burst}, {lost} lost before the node "
        f"(its subscription keeps the last speed_queue_depth); first gap after sample "
        f"{int(index[np.argmax(np.diff(index) > 1)]) if lost else '-'}; reception stamps going backwards: {backwards}"
    )
    record_property("burst_taken", per_burst)
    record_property("burst_lost_samples", lost)
    # keep-last drops the oldest waiting samples, never the newest: each burst's last one is there
    taken = set(index.tolist())
    assert all((b + 1) * BURST_SIZE - 1 in taken for b in range(BURSTS))
