"""The node listens (issue 12, the ROS side): the installed gear_dynamics_node and
gear-dynamics-rig-sim as subprocesses, an in-test rclpy peer.

- Acceptance (issue 12, item 8) through the node: the rig simulator's 60 s run-up (sun 500 ->
  12,000 rpm, one 20 kHz housing channel, 10 dB SNR, seed 1: the run of test_listening.py),
  played at 3x real time (the stamps keep the 60 s profile; the node order-tracks by stamps),
  identifies every resonance of the true model that the excitation reaches, within 0.5 % and
  with the right harmonic and mode, and nothing else; the table is published (latched),
  the order cuts are published in their documented layout, and summary.json holds both.
- Bad chunks (NaN, wrong rate, gap, overlap) are counted by reason in the channel's
  /diagnostics status and in summary.json while the node keeps running.
- std_msgs/Float32MultiArray chunks with their rate and unit from the parameters.

Every wait is on progress (messages still arriving), never a fixed time budget, so the tests
hold under GEAR_DYNAMICS_TEST_CPU_HOG=1.
"""

from __future__ import annotations

import array
import json
import math
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy", reason="rclpy is not importable: source scripts/env.sh kilted|jazzy first")
pytest.importorskip("gear_dynamics_msgs", reason="gear_dynamics_msgs is not importable: source scripts/env.sh first")

from ros_helpers import executable  # noqa: E402

if not executable("gear-dynamics-rig-sim").exists():
    pytest.skip(f"{executable('gear-dynamics-rig-sim')} is missing: run bash scripts/setup.sh first", allow_module_level=True)

import test_node_ros  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from gear_dynamics_msgs.msg import OrderCuts, ResonanceIdentification, VibrationChunk  # noqa: E402
from std_msgs.msg import Float32MultiArray  # noqa: E402

# the node tests' fixtures and helpers (launch, ros, the namespace), and the ROS-free acceptance's
from test_listening import PLANET_OFFSET_DEG, RUN_UP, SNR_DB, true_resonances  # noqa: E402
from test_node_ros import NS, QOS_DIAG, QOS_LATCHED, QOS_SPEED, START_TIMEOUT, topic  # noqa: E402

from gear_dynamics_ros.model.gearset_model import GearSetModel  # noqa: E402
from gear_dynamics_ros.sim.rig import EXAMPLE_TRUE_OVERRIDES  # noqa: E402

ros, launch = test_node_ros.ros, test_node_ros.launch  # the node tests' fixtures: the peer, the programs
RATE = 20000.0
CHANNEL = "ring_radial"
REALTIME_FACTOR = 3.0


def listening_params(tmp_path: Path, channels: list[str], **extra) -> dict:
    return {
        "sun_speed_topic": "",
        "speed_chunk_topic": "sun_speed_chunks",
        "vibration_channels": channels,
        "vibration_period_s": 0.2,
        "output_dir": str(tmp_path / "out"),
        **extra,
    }


def channel_status(arrays: list, channel: str) -> list:
    """(level, message, values) of this test's vibration status of a channel, in arrival order."""
    name = f"gear_dynamics: vibration {channel}"
    return [(s.level, s.message, {kv.key: kv.value for kv in s.values}) for a in arrays for s in a.status if s.name == name]


def summary(tmp_path: Path) -> dict:
    return json.loads((tmp_path / "out" / "summary.json").read_text(encoding="utf-8"))


# --------------------------------------------------------------------------------------
# Acceptance: a simulated run-up through the node
# --------------------------------------------------------------------------------------


def simulated_run_through_the_node(ros, launch, tmp_path: Path, true_overrides: list[str], **node_params):
    """The rig simulator's run-up (the true gear set: the example with EXAMPLE_TRUE_OVERRIDES and
    ``true_overrides``) into the node; returns the tables and order cuts received, and /diagnostics."""
    tables = ros.collect(ResonanceIdentification, topic("gear_dynamics/resonance_identification"), QOS_LATCHED)
    cuts = ros.collect(OrderCuts, topic("gear_dynamics/order_cuts"), QOS_SPEED)
    diag = ros.collect(DiagnosticArray, "/diagnostics", QOS_DIAG)
    node = launch(params=listening_params(tmp_path, [f"ring_accel,{CHANNEL},m/s^2,0.0,{RATE}"], **node_params))
    duration, start_rpm, end_rpm = RUN_UP
    sim = launch(
        "gear-dynamics-rig-sim",
        {
            "topic": "sun_speed_chunks",
            "vibration_topic": "ring_accel",
            "channel": CHANNEL,
            "start": start_rpm,
            "end": end_rpm,
            "duration_s": duration,
            "snr_db": SNR_DB,
            "seed": 1,
            "realtime_factor": REALTIME_FACTOR,
            "wait_timeout_s": START_TIMEOUT,
            "true_overrides": true_overrides or [""],
        },
        node_name="gear_dynamics_rig_sim",
    )
    # the run: wait while it moves (the simulator's log, order cuts, tables), until the simulator has finished
    progress = lambda: (len(sim.output()), len(cuts), len(tables))  # noqa: E731
    assert ros.spin_until_progress(lambda: not sim.alive(), progress, idle_s=60.0, while_alive=node)
    assert sim.wait(30.0) == 0, sim.output()
    ros.spin_until_progress(lambda: False, progress, idle_s=3.0, while_alive=node)  # the last ones
    assert node.stop(2, timeout=60.0) == 0, node.output()
    return tables, cuts, diag


def test_a_simulated_run_up_through_the_node_identifies_the_true_resonances(ros, launch, tmp_path):
    tables, cuts, _ = simulated_run_through_the_node(ros, launch, tmp_path, [], mcap_enabled=True)
    duration = RUN_UP[0]
    true = GearSetModel.from_file(None, overrides=EXAMPLE_TRUE_OVERRIDES)
    wanted = true_resonances(true)
    assert len(wanted) == 4
    s = summary(tmp_path)
    rows = s["vibration"]["identification"]
    for source, table in (("summary.json", rows), ("the last published table", [_row(r) for r in tables[-1].rows])):
        assert all(r["status"] == "matched" and r["channel"] == CHANNEL for r in table), (source, table)
        for pair in wanted:
            found = [r for r in table if r["harmonic"] == pair.harmonic and r["mode_number"] == pair.number]
            assert found, (source, pair, table)
            assert abs(found[0]["observed_hz"] / pair.frequency_hz - 1) <= 0.005, (source, pair, found)
        assert len(table) == len(wanted), (source, table)
    assert tables[-1].gearset_sha256 == GearSetModel.from_file().gearset.sha256
    assert s["inputs"]["/" + NS + "/ring_accel"]["lost_messages"] == 0
    d = s["vibration"]["channels"][CHANNEL]["diagnostics"]
    assert d["samples_used"] == int(duration * RATE) and not any(d["chunks_by_reason"].values())

    # the order cuts: harmonic-major amplitude, the resonances' peaks in them
    last = cuts[-1]
    n_h, n_f = len(last.harmonic), len(last.mesh_frequency_hz)
    assert list(last.harmonic) == list(range(1, n_h + 1)) and n_f > 100
    assert len(last.amplitude) == len(last.floor) == n_h * n_f and last.unit == "m/s^2"
    amp = np.array(last.amplitude).reshape(n_h, n_f)
    f = np.array(last.mesh_frequency_hz)
    for pair in wanted:  # within ±3 % of each resonance, the raw cut peaks at it (to 1 %: noisy 0.1 % bins)
        l_f = f * pair.harmonic / pair.frequency_hz
        around = np.flatnonzero(np.abs(l_f - 1) < 0.03)
        top = around[np.nanargmax(amp[pair.harmonic - 1, around])]
        assert abs(l_f[top] - 1) <= 0.01, (pair, f[top])
    # recorded: the vibration input and both outputs are in the MCAP
    from gear_dynamics_ros.recording.bag_reader import list_topics

    topics = set(list_topics(next((tmp_path / "out").glob("*.mcap"))))
    for name in ("ring_accel", "gear_dynamics/order_cuts", "gear_dynamics/resonance_identification"):
        assert f"/{NS}/{name}" in topics, topics


def test_one_planet_out_of_place_makes_the_node_report_an_unexpected_resonance(ros, launch, tmp_path):
    """Planet 2 off by test_listening.PLANET_OFFSET_DEG in the simulator's true gear set: the node
    (nominal model) reports the second-harmonic resonance it cannot explain as unexpected, with
    the unreachable sequentially phased modes as the evidence, and its channel status says so (WARN).
    With the true spacing it stays silent (the test above: every row matched)."""
    angles = ", ".join(f"{a} deg" for a in (0.0, 90.0 + PLANET_OFFSET_DEG, 180.0, 270.0))
    tables, _, diag = simulated_run_through_the_node(
        ros, launch, tmp_path, [f"planets.angles={angles}", "planets.check_assembly=false"]
    )
    rows = summary(tmp_path)["vibration"]["identification"]
    unexpected = [r for r in rows if r["status"] == "unexpected"]
    assert unexpected, rows
    assert all(r["harmonic"] == 2 and "sequentially-phased" in r["evidence"] for r in unexpected), unexpected
    assert sum(r["status"] == "matched" for r in rows) >= 4
    assert any(r.status == "unexpected" for r in tables[-1].rows)
    warned = [m for level, m, _ in channel_status(diag, CHANNEL) if level == DiagnosticStatus.WARN and "unexpected" in m]
    assert warned, channel_status(diag, CHANNEL)[-3:]


def _row(msg) -> dict:
    return {k: getattr(msg, k) for k in ("channel", "harmonic", "observed_hz", "mode_number", "status")}


# --------------------------------------------------------------------------------------
# Bad chunks, and plain arrays
# --------------------------------------------------------------------------------------


def _chunk(seq: int, start_s: float, samples, rate: float = RATE, unit: str = "m/s^2") -> VibrationChunk:
    msg = VibrationChunk()
    ns = int(round((1000.0 + start_s) * 1e9))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    msg.sequence = seq
    msg.channel = CHANNEL
    msg.unit = unit
    msg.sample_rate_hz = rate
    msg.samples = array.array("f", np.asarray(samples, dtype=np.float32).tobytes())
    return msg


def test_bad_chunks_are_counted_by_reason_and_plain_arrays_are_taken(ros, launch, tmp_path):
    diag = ros.collect(DiagnosticArray, "/diagnostics", QOS_DIAG)
    node = launch(
        params=listening_params(
            tmp_path,
            [f"ring_accel,{CHANNEL},m/s^2,0.0,{RATE}", "bearing_accel,bearing,g,90.0,10000.0,float32_array"],
            # shorter than the 1 s diagnostics period: the burst below is followed by silence before the next status,
            # which must still report the bad chunks as WARN (not only STALE)
            stale_timeout_s=0.05,
        )
    )
    chunk_pub = ros.node.create_publisher(VibrationChunk, topic("ring_accel"), QOS_SPEED)
    array_pub = ros.node.create_publisher(Float32MultiArray, topic("bearing_accel"), QOS_SPEED)
    assert ros.spin_until(
        lambda: chunk_pub.get_subscription_count() >= 1 and array_pub.get_subscription_count() >= 1,
        START_TIMEOUT,
        while_alive=node,
    ), node.output()
    n = 1000
    good = np.sin(np.arange(n) * 0.3)
    sent = [
        _chunk(0, 0.00, good),
        _chunk(1, 0.05, good),
        _chunk(2, 0.10, np.full(n, np.nan)),  # nan: dropped
        _chunk(3, 0.15, good, rate=10000.0),  # wrong_rate: dropped (its samples counted as due at the channel rate)
        _chunk(4, 0.20, good),  # after dropped ones: a new run, not gapped
        _chunk(5, 0.30, good),  # 0.25 .. 0.30 missing: gapped
        _chunk(6, 0.33, good),  # starts 0.02 s before the run's next sample: overlapping
        _chunk(7, 0.38, good),  # continues the run
    ]
    for msg in sent:
        chunk_pub.publish(msg)
    arrays_sent = 12
    for _ in range(arrays_sent):
        array_pub.publish(Float32MultiArray(data=array.array("f", np.asarray(good * 0.1, np.float32).tobytes())))

    def counts():
        ring, bearing = channel_status(diag, CHANNEL), channel_status(diag, "bearing")
        return (ring[-1][2] if ring else {}), (bearing[-1][2] if bearing else {})

    def done():
        ring, bearing = counts()
        return ring.get("chunks") == str(len(sent)) and bearing.get("chunks") == str(arrays_sent)

    assert ros.spin_until_progress(done, lambda: len(diag), idle_s=30.0, while_alive=node), counts()
    ring, bearing = counts()
    for reason, expected in (("nan", 1), ("wrong_rate", 1), ("gapped", 1), ("overlapping", 1), ("late", 0)):
        assert ring[f"chunks_{reason}"] == str(expected), (reason, ring)
    assert bearing["samples_used"] == str(arrays_sent * n) and bearing["bad_chunks"] == "0", bearing
    assert bearing[f"input /{NS}/bearing_accel messages"] == str(arrays_sent)
    # WARN while bad chunks come, though silence followed them; the node is still running and publishing diagnostics
    assert any(level == DiagnosticStatus.WARN and "bad chunks" in text for level, text, _ in channel_status(diag, CHANNEL))
    before = len(diag)
    assert ros.spin_until_progress(lambda: len(diag) > before + 2, lambda: len(diag), idle_s=30.0, while_alive=node)
    assert node.stop(2, timeout=60.0) == 0, node.output()
    s = summary(tmp_path)["vibration"]
    by_reason = s["channels"][CHANNEL]["diagnostics"]["chunks_by_reason"]
    assert (by_reason["nan"], by_reason["wrong_rate"], by_reason["gapped"], by_reason["overlapping"]) == (1, 1, 1, 1)
    assert s["channels"]["bearing"]["sensor"]["angle_rad"] == pytest.approx(math.pi / 2)
    assert s["counts"]["listen_errors"] == 0
    assert "Traceback" not in node.output()
