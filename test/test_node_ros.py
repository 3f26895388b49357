"""gear_dynamics_node and speed_ramp on real rclpy: the installed executables as subprocesses.

Run inside a distro's environment (both are supported):

    bash -c 'source scripts/env.sh kilted && python -m pytest -q test/test_node_ros.py'
    bash -c 'source scripts/env.sh jazzy  && python -m pytest -q test/test_node_ros.py'

Each test starts install*/gear_dynamics_ros/lib/gear_dynamics_ros/<program> (as ``ros2 run``
would) with a params file, in a namespace of its own, on a ROS_DOMAIN_ID of this test
process, with localhost discovery and ROS_LOG_DIR / ROS_HOME under tmp_path. An in-test
rclpy node publishes speeds, calls the parameter services and checks what comes back
against the model computed here directly (GearSetModel + ResonanceMonitor with the same
parameters). Every wait has a deadline; no assertion is about timing.
"""

from __future__ import annotations

import json
import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy", reason="rclpy is not importable: source scripts/env.sh kilted|jazzy first")
pytest.importorskip("gear_dynamics_msgs", reason="gear_dynamics_msgs is not importable: source scripts/env.sh first")

from ros_helpers import Program, RosPeer, executable, isolated_peer, ros_env, write_params  # noqa: E402

if not executable("gear_dynamics_node").exists():
    pytest.skip(
        f"{executable('gear_dynamics_node')} is missing: run bash scripts/setup.sh (--distro jazzy) first",
        allow_module_level=True,
    )

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from gear_dynamics_msgs.msg import MeshForceSpectra, ModalFrequencies, ResonanceStatus  # noqa: E402
from rcl_interfaces.srv import SetParameters, SetParametersAtomically  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from gear_dynamics_ros.model.gearset_file import GearSetError, example_path, load_gearset  # noqa: E402
from gear_dynamics_ros.model.gearset_model import GearSetModel  # noqa: E402
from gear_dynamics_ros.model.kinematics import MEMBERS  # noqa: E402
from gear_dynamics_ros.monitor.analysis import AUTO_GRID_MARGIN  # noqa: E402
from gear_dynamics_ros.monitor.resonance import MarginBands, ResonanceMonitor  # noqa: E402

NS = f"gdtest{os.getpid()}"
NODE_FQ = f"/{NS}/gear_dynamics"
RPM = 2 * math.pi / 60
WARM_RPM = 600.0  # warm-up speed: OK level, far from every resonance
START_TIMEOUT = 90.0  # model build on a loaded 2-core machine
WAIT = 30.0

QOS_LATCHED = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
#: a subscriber that wants every status: the node publishes a take's statuses at once (docs/ros.md)
QOS_STATUS = QoSProfile(depth=10000, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE)
QOS_SPEED = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE)
QOS_DIAG = QoSProfile(depth=50, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE)

#: parameters of every node under test: recorder layers off, so that these tests see the node alone
BASE_PARAMS = {"mcap_enabled": False, "rerun_mode": "off"}


def topic(name: str) -> str:
    return f"/{NS}/{name}"


# --------------------------------------------------------------------------------------
# The model, computed here
# --------------------------------------------------------------------------------------


@dataclass
class Expected:
    model: GearSetModel
    monitor: ResonanceMonitor
    spectra: object

    def describe(self, member: str, rad_s: float) -> dict:
        f = float(self.model.mesh_frequency_hz(member, rad_s))
        return self.monitor.describe(self.monitor.evaluate(f), 0)


def expected(overrides: dict | None = None, frequency_bands: dict | None = None) -> Expected:
    """What the node must compute with its default grid (auto: just above the highest monitored
    critical mesh frequency), margins and mode limit."""
    model = GearSetModel.from_file(None, overrides=overrides)
    model.run_modal()
    monitor = ResonanceMonitor(
        model, bands=MarginBands(10.0, 3.0), max_mode_frequency_hz=20000.0, frequency_bands=frequency_bands
    )
    top = AUTO_GRID_MARGIN * monitor.band_high_hz.max()
    spectra = model.run_forced_response(np.linspace(100.0, top, 2000))
    return Expected(model, monitor, spectra)


@pytest.fixture(scope="module")
def paper() -> Expected:
    return expected()


def assert_status(st: ResonanceStatus, exp: Expected, member: str, rad_s: float) -> None:
    d = exp.describe(member, rad_s)
    assert st.mesh_frequency_hz == pytest.approx(d["mesh_frequency_hz"], rel=1e-9)
    assert st.mode_index == d["mode_index"]
    assert st.mode_frequency_hz == pytest.approx(d["mode_frequency_hz"], rel=1e-9)
    assert st.mode_type == d["mode_type"]
    assert st.harmonic == d["harmonic"]
    assert st.margin_percent == pytest.approx(d["margin_percent"], rel=1e-9, abs=1e-9)
    assert st.margin_to_nominal_percent == pytest.approx(d["margin_to_nominal_percent"], rel=1e-9, abs=1e-9)
    assert st.in_band == d["in_band"]
    assert st.level == d["level"]
    assert st.predicted_mesh_force_n == pytest.approx(d["predicted_mesh_force_n"], rel=1e-9)
    assert st.predicted_mesh == d["predicted_mesh"]
    speeds = exp.model.speeds(member, rad_s)
    for m in MEMBERS:
        assert getattr(st, f"{m}_speed_rad_s") == pytest.approx(float(speeds[m]), rel=1e-9, abs=1e-12)


# --------------------------------------------------------------------------------------
# Fixtures: the peer, the programs
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    """The in-test rclpy peer, on this test process's domain; Fast DDS leftovers removed at the end."""
    with isolated_peer(tmp_path_factory.mktemp("ros_peer"), "gear_dynamics_test_peer") as peer:
        yield peer


@pytest.fixture
def launch(ros, tmp_path):
    """launch(program, params) -> Program; every program is stopped (or killed) on teardown."""
    programs: list[Program] = []

    def start(name: str = "gear_dynamics_node", params: dict | None = None, node_name: str = "gear_dynamics") -> Program:
        params_file = write_params(
            tmp_path / f"{name}_{len(programs)}.yaml", f"/{NS}/{node_name}", {**BASE_PARAMS, **(params or {})}
        )
        args = ["--ros-args", "--params-file", str(params_file), "-r", f"__ns:=/{NS}"]
        prog = Program(name, args, ros_env(ros.domain, tmp_path), tmp_path / f"{name}_{len(programs)}.log")
        programs.append(prog)
        return prog

    yield start
    for prog in programs:
        prog.close()


def summary_of(tmp_path: Path) -> dict:
    found = sorted((tmp_path / "ros_home" / "gear_dynamics").glob("*/summary.json"))
    assert len(found) == 1, f"expected one summary.json under ROS_HOME, found {found}"
    return json.loads(found[0].read_text(encoding="utf-8"))


def wait_for_listener(ros: RosPeer, pub, node: Program) -> None:
    assert ros.spin_until(lambda: pub.get_subscription_count() >= 1, START_TIMEOUT, while_alive=node), (
        f"the node did not subscribe to {pub.topic_name}; output:\n{node.output()}"
    )


def warm_up(ros: RosPeer, publish, statuses: list, node: Program) -> None:
    """Publish a warm-up sample until a status comes back (both directions matched). More
    warm-up statuses may follow (samples sent while the first was on its way): the tests
    tell them by their speed (is_warm_up)."""
    for _ in range(int(WAIT / 0.25)):
        publish()
        if ros.spin_until(lambda: len(statuses) > 0, 0.25, while_alive=node):
            return
    raise AssertionError(f"no resonance status for the warm-up samples; output:\n{node.output()}")


def is_warm_up(status) -> bool:
    return status.sun_speed_rad_s == pytest.approx(WARM_RPM * RPM)


def after_warm_up(statuses: list, since: int) -> list:
    return [s for s in statuses[since:] if not is_warm_up(s)]


def float_publisher(ros: RosPeer, name: str):
    pub = ros.node.create_publisher(Float64, topic(name), QOS_SPEED)
    return pub, (lambda value: pub.publish(Float64(data=float(value))))


def diagnostics_of(arrays: list) -> list:
    """(level, message, {key: value}) of this test's node, in arrival order."""
    out = []
    for array in arrays:
        for s in array.status:
            values = {kv.key: kv.value for kv in s.values}
            if values.get("node") == NODE_FQ:
                out.append((s.level, s.message, values))
    return out


def stop_cleanly(node: Program, sig: int) -> None:
    """The signal ends the node with status 0 and nothing alarming in its output."""
    assert node.stop(sig, timeout=WAIT) == 0, node.output()
    out = node.output()
    assert "Traceback" not in out and "never retrieved" not in out, out


def set_parameters(ros: RosPeer, *params: Parameter, atomically: bool = False):
    service = f"{NODE_FQ}/set_parameters" + ("_atomically" if atomically else "")
    srv = SetParametersAtomically if atomically else SetParameters
    request = srv.Request(parameters=[p.to_parameter_msg() for p in params])
    response = ros.call(srv, service, request, timeout=WAIT)
    return response.result if atomically else response.results


# --------------------------------------------------------------------------------------
# gear_dynamics_node
# --------------------------------------------------------------------------------------


def test_statuses_match_the_model_and_late_subscribers_get_modes_and_spectra(ros, launch, paper, tmp_path):
    node = launch()
    pub, publish = float_publisher(ros, "sun_speed")
    statuses = ros.collect(ResonanceStatus, topic("resonance_status"), QOS_STATUS)
    wait_for_listener(ros, pub, node)
    warm_up(ros, lambda: publish(WARM_RPM), statuses, node)

    first = min((r for r in paper.monitor.resonances if r.harmonic == 1), key=lambda r: r.critical_mesh_frequency_hz)
    rpm_at_first = first.critical_mesh_frequency_hz / float(paper.model.mesh_frequency_hz("sun", RPM))
    rpms = [800.0, 1500.0, rpm_at_first * 1.001, -3000.0, 14000.0, 30000.0]
    levels = {paper.describe("sun", v * RPM)["level"] for v in rpms}
    assert levels == {0, 1, 2}, "the speeds must cover OK, WARN and ERROR"
    for v in rpms:
        publish(v)

    def mine():
        return [s for s in statuses if s.sun_speed_rad_s != pytest.approx(WARM_RPM * RPM)]

    assert ros.spin_until(lambda: len(mine()) >= len(rpms), WAIT, while_alive=node), node.output()
    got = mine()
    assert len(got) == len(rpms)
    for st, v in zip(got, rpms, strict=True):
        assert list(st.measured_members) == ["sun"]
        assert st.header.stamp.sec > 0
        assert_status(st, paper, "sun", v * RPM)

    # late joiners: transient local gives them the model published at start
    modes = ros.collect(ModalFrequencies, topic("modal_frequencies"), QOS_LATCHED)
    spectra = ros.collect(MeshForceSpectra, topic("mesh_force_spectra"), QOS_LATCHED)
    assert ros.spin_until(lambda: modes and spectra, WAIT, while_alive=node), "no modal frequencies / spectra"
    m = modes[0]
    modal = paper.model.modal
    gs = paper.model.gearset
    assert (m.gearset_name, m.gearset_sha256, m.dof, m.rigid_body_modes) == (gs.name, gs.sha256, gs.dof, modal.rigid_body_modes)
    assert len(m.modes) == len(modal.groups)
    for got_mode, g in zip(m.modes, modal.groups, strict=True):
        assert (got_mode.index, got_mode.multiplicity, got_mode.type, got_mode.sides, got_mode.dominant_motion) == (
            g.number,
            g.multiplicity,
            g.type,
            g.sides,
            g.dominant_motion,
        )
        assert got_mode.frequency_hz == pytest.approx(g.frequency_hz, rel=1e-9)
    s = spectra[0]
    assert s.gearset_sha256 == gs.sha256
    assert s.stagger_rad == gs.excitation.stagger
    assert (s.damping_model, s.harmonics) == (gs.damping.model, gs.excitation.harmonics)
    assert s.stiffness_damping_s == pytest.approx(gs.damping.stiffness_coefficient)
    np.testing.assert_allclose(np.array(s.mesh_frequency_hz), paper.spectra.mesh_frequency_hz, rtol=1e-12)
    assert [c.name for c in s.meshes] == paper.spectra.mesh_names
    for i, curve in enumerate(s.meshes):
        np.testing.assert_allclose(np.array(curve.amplitude_n), paper.spectra.peak[:, i], rtol=1e-9)

    # SIGINT: exit 0, summary.json with the counts, the band occupancy and the resonances passed
    stop_cleanly(node, signal.SIGINT)
    summary = summary_of(tmp_path)
    counts = summary["counts"]
    assert counts["accepted"] == counts["statuses_published"] >= len(statuses)
    assert counts["rejected_total"] == 0 and counts["internal_errors"] == 0
    assert summary["gearset"]["sha256"] == gs.sha256
    rows = {(r["mode"], r["harmonic"]): r for r in summary["band_occupancy"]}
    assert rows[(first.number, 1)]["seconds_within_error_band"] > 0.0
    fs = [paper.describe("sun", v * RPM)["mesh_frequency_hz"] for v in [WARM_RPM, *rpms]]
    crossings = []
    for a, b in zip(fs, fs[1:], strict=False):
        lo, hi = sorted((a, b))
        for r in paper.monitor.resonances:
            if lo < r.critical_mesh_frequency_hz <= hi:
                crossings.append((r.number, r.harmonic, "up" if b > a else "down"))
    passed = [(p["mode"], p["harmonic"], p["direction"]) for p in summary["resonances_passed"]]
    assert sorted(passed) == sorted(crossings) and crossings
    assert "summary.json" in node.output()


def test_parameter_change_republishes_and_a_refused_change_keeps_the_model(ros, launch, paper):
    node = launch()
    pub, publish = float_publisher(ros, "sun_speed")
    statuses = ros.collect(ResonanceStatus, topic("resonance_status"), QOS_STATUS)
    modes = ros.collect(ModalFrequencies, topic("modal_frequencies"), QOS_LATCHED)
    spectra = ros.collect(MeshForceSpectra, topic("mesh_force_spectra"), QOS_LATCHED)
    turned = expected({"transmission_error.stagger": f"{math.pi!r} rad"})  # computed while the node starts
    wait_for_listener(ros, pub, node)
    assert ros.spin_until(lambda: modes and spectra, WAIT, while_alive=node)
    warm_up(ros, lambda: publish(WARM_RPM), statuses, node)
    assert spectra[0].stagger_rad == 0.0

    # a stagger of pi changes the excitation: the status at 2000 rpm differs
    assert turned.describe("sun", 2000 * RPM) != paper.describe("sun", 2000 * RPM)
    results = set_parameters(ros, Parameter("stagger_rad", Parameter.Type.DOUBLE, math.pi))
    assert results[0].successful, results[0].reason
    assert ros.spin_until(lambda: len(modes) >= 2 and len(spectra) >= 2, WAIT, while_alive=node), "not republished"
    assert spectra[1].stagger_rad == pytest.approx(math.pi, rel=1e-15)
    for i, curve in enumerate(spectra[1].meshes):
        np.testing.assert_allclose(np.array(curve.amplitude_n), turned.spectra.peak[:, i], rtol=1e-9)
    assert [m.frequency_hz for m in modes[1].modes] == pytest.approx([g.frequency_hz for g in turned.model.modal.groups])

    n = len(statuses)
    publish(2000.0)
    assert ros.spin_until(lambda: len(statuses) > n, WAIT, while_alive=node)
    assert_status(statuses[-1], turned, "sun", 2000 * RPM)

    # refused changes: the reason comes back, the model in service stays
    refused = [
        set_parameters(ros, Parameter("gearset_file", Parameter.Type.STRING, "/nonexistent/gear set.yaml"))[0],
        set_parameters(ros, Parameter("modal_damping_ratio", Parameter.Type.DOUBLE, 1.5))[0],
        set_parameters(
            ros,
            Parameter("damping_model", Parameter.Type.STRING, "modal"),
            Parameter("modal_damping_ratio", Parameter.Type.DOUBLE, -0.1),
            atomically=True,
        ),
        set_parameters(ros, Parameter("warn_margin_percent", Parameter.Type.DOUBLE, 1.0))[0],  # below the error band
    ]
    assert [r.successful for r in refused] == [False] * 4
    assert "cannot read gear-set file" in refused[0].reason and "/nonexistent/gear set.yaml" in refused[0].reason
    assert "damping ratio between 0 and 1" in refused[1].reason
    assert "damping ratio between 0 and 1" in refused[2].reason
    assert "margins must satisfy" in refused[3].reason

    n = len(statuses)
    publish(2500.0)
    assert ros.spin_until(lambda: len(statuses) > n, WAIT, while_alive=node)
    assert_status(statuses[-1], turned, "sun", 2500 * RPM)
    assert len(spectra) == 2 and len(modes) == 2, "a refused change must not republish"
    stop_cleanly(node, signal.SIGINT)


def test_rejected_samples_give_no_status_are_counted_and_diagnostics_go_stale(ros, launch, paper):
    node = launch(params={"reversible_members": ["ring", "carrier"], "stale_timeout_s": 0.5})
    pub, publish = float_publisher(ros, "sun_speed")
    statuses = ros.collect(ResonanceStatus, topic("resonance_status"), QOS_STATUS)
    arrays = ros.collect(DiagnosticArray, "/diagnostics", QOS_DIAG)
    wait_for_listener(ros, pub, node)
    assert ros.spin_until(lambda: diagnostics_of(arrays), WAIT, while_alive=node), "no diagnostics"
    level, message, values = diagnostics_of(arrays)[0]
    assert level == DiagnosticStatus.STALE and "no valid speed sample yet" in message
    assert values["gearset_sha256"] == paper.model.gearset.sha256

    warm_up(ros, lambda: publish(WARM_RPM), statuses, node)
    bad = {"nan": [math.nan], "infinite": [math.inf, -math.inf], "negative": [-1000.0], "zero": [0.0, 0.5], "too_fast": [2e5]}
    for values_ in bad.values():
        for v in values_:
            publish(v)
    publish(2000.0)  # the one valid sample after the bad ones

    def done(entry):
        return all(int(entry[2][f"rejected_{k}"]) == len(v) for k, v in bad.items())

    assert ros.spin_until(lambda: any(done(d) for d in diagnostics_of(arrays)), WAIT, while_alive=node), diagnostics_of(arrays)[
        -1
    ]
    assert ros.spin_until(lambda: any(s.sun_speed_rad_s == pytest.approx(2000 * RPM) for s in statuses), WAIT)
    after_warm_up = [s for s in statuses if s.sun_speed_rad_s != pytest.approx(WARM_RPM * RPM)]
    assert len(after_warm_up) == 1, "only the valid sample may give a status"
    assert_status(after_warm_up[0], paper, "sun", 2000 * RPM)

    level, message, values = next(d for d in diagnostics_of(arrays) if done(d))
    assert int(values["rejected_samples"]) == sum(len(v) for v in bad.values())
    for reason in ("inconsistent", "held_member_moving", "stamp_backwards", "missing_joint", "missing_velocity"):
        assert values[f"rejected_{reason}"] == "0"
    assert values["accepted_samples"] == values["statuses_published"]
    assert values["internal_errors"] == "0"

    # speeds stop: STALE (after stale_timeout_s), and the message says so
    assert ros.spin_until(
        lambda: any(
            d[0] == DiagnosticStatus.STALE and "no valid speed for more than 0.5 s" in d[1] for d in diagnostics_of(arrays)
        ),
        WAIT,
        while_alive=node,
    )
    stop_cleanly(node, signal.SIGTERM)


def test_an_incompatible_speed_publisher_is_reported_and_the_publishers_carry_no_event_handlers(ros, launch):
    """The speed subscription keeps rclpy's incompatible-QoS warning; the node's publishers are
    created without theirs (docs/ros.md, "QoS events": a subscriber reports the mismatch itself),
    so a peer that asks resonance_status for more than it offers gets no warning from the node."""
    node = launch()
    best_effort = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.BEST_EFFORT)
    transient = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    ros.node.create_publisher(Float64, topic("sun_speed"), best_effort)  # the node's subscription is reliable
    ros.collect(ResonanceStatus, topic("resonance_status"), transient)  # the node publishes volatile
    assert ros.spin_until(lambda: "offering incompatible QoS" in node.output(), WAIT, while_alive=node), node.output()
    assert "sun_speed" in next(line for line in node.output().splitlines() if "offering incompatible QoS" in line)
    assert "requesting incompatible QoS" not in node.output()
    stop_cleanly(node, signal.SIGTERM)


def test_joint_state_and_two_measured_members(ros, launch, paper):
    node = launch(
        params={"joint_state_topic": "joint_states", "ring_speed_topic": "ring_speed", "stale_timeout_s": 20.0},
    )
    gs = paper.model.gearset
    assert gs.held_member == "carrier"
    joints = ros.node.create_publisher(JointState, topic("joint_states"), QOS_SPEED)
    ring_pub, publish_ring = float_publisher(ros, "ring_speed")
    statuses = ros.collect(ResonanceStatus, topic("resonance_status"), QOS_STATUS)
    arrays = ros.collect(DiagnosticArray, "/diagnostics", QOS_DIAG)
    wait_for_listener(ros, joints, node)
    wait_for_listener(ros, ring_pub, node)
    stamp = [1_000]

    def joint_state(names, velocities, sec=None):
        msg = JointState()
        stamp[0] += 1
        msg.header.stamp.sec = stamp[0] if sec is None else sec
        msg.name = list(names)
        msg.velocity = [float(v) for v in velocities]
        joints.publish(msg)
        return msg.header.stamp.sec

    warm = WARM_RPM * RPM
    warm_up(ros, lambda: joint_state(["sun_joint"], [warm]), statuses, node)
    assert list(statuses[0].measured_members) == ["sun"]

    ws = 2000 * RPM
    wr = -gs.sun_teeth / gs.ring_teeth * ws
    n = len(statuses)
    t_ok = joint_state(["sun_joint", "ring_joint", "other"], [ws, wr * 1.005, 3.0])  # within 2 %
    joint_state(["ring_joint", "sun_joint"], [wr * 1.10, ws])  # inconsistent
    joint_state(["carrier_joint"], [5.0])  # held member moving
    joint_state(["carrier_joint"], [0.0])  # held member at rest: ignored
    joint_state(["wheel"], [1.0])  # missing joint
    joint_state(["sun_joint"], [])  # missing velocity
    joint_state(["sun_joint"], [ws], sec=5)  # stamp backwards
    joint_state(["ring_joint"], [wr * 0.997])  # ring alone + the latest sun: consistent
    expected_counts = {
        "inconsistent": 1,
        "held_member_moving": 1,
        "missing_joint": 1,
        "missing_velocity": 1,
        "stamp_backwards": 1,
    }

    def done(entry):
        values = entry[2]
        return (
            all(int(values[f"rejected_{k}"]) == c for k, c in expected_counts.items()) and values["ignored_held_at_rest"] == "1"
        )

    assert ros.spin_until(lambda: any(done(d) for d in diagnostics_of(arrays)), WAIT, while_alive=node), diagnostics_of(arrays)[
        -1:
    ]
    assert ros.spin_until(lambda: len(after_warm_up(statuses, n)) >= 2, WAIT, while_alive=node)
    ros.spin_for(0.3)
    got = after_warm_up(statuses, n)
    assert len(got) == 2, [list(s.measured_members) for s in got]
    first, second = got
    # both measured: the measured ring value is reported, f_m from sun and (held) carrier
    assert list(first.measured_members) == ["sun", "ring"]
    assert (first.header.stamp.sec, first.header.stamp.nanosec) == (t_ok, 0)
    assert first.ring_speed_rad_s == pytest.approx(wr * 1.005, rel=1e-12)
    assert first.carrier_speed_rad_s == 0.0
    d = paper.describe("sun", ws)
    assert first.mesh_frequency_hz == pytest.approx(d["mesh_frequency_hz"], rel=1e-9)
    assert first.predicted_mesh_force_n == pytest.approx(d["predicted_mesh_force_n"], rel=1e-9)
    assert (first.mode_index, first.level) == (d["mode_index"], d["level"])
    # the ring sample alone is combined with the latest sun sample
    assert list(second.measured_members) == ["sun", "ring"]
    assert second.sun_speed_rad_s == pytest.approx(ws, rel=1e-12)
    assert second.ring_speed_rad_s == pytest.approx(wr * 0.997, rel=1e-12)
    assert second.mesh_frequency_hz == pytest.approx(d["mesh_frequency_hz"], rel=1e-9)

    # a Float64 ring sample: the latest sun sample (from the JointState) is combined with it
    n = len(statuses)
    ring_rpm = wr * 0.999 / RPM
    publish_ring(ring_rpm)
    assert ros.spin_until(lambda: len(statuses) > n, WAIT, while_alive=node)
    st = statuses[-1]
    assert list(st.measured_members) == ["sun", "ring"]
    assert st.ring_speed_rad_s == pytest.approx(ring_rpm * RPM, rel=1e-12)
    assert st.sun_speed_rad_s == pytest.approx(ws, rel=1e-12)
    n = len(statuses)
    publish_ring(-ring_rpm)  # a reversed ring disagrees with the sun's direction
    assert ros.spin_until(
        lambda: any(d[2]["rejected_inconsistent"] == "2" for d in diagnostics_of(arrays)), WAIT, while_alive=node
    )
    assert len(statuses) == n
    stop_cleanly(node, signal.SIGINT)


def _broken_gearset(tmp_path: Path) -> tuple[Path, str]:
    text = example_path().read_text(encoding="utf-8").replace("helix_angle: 21.5 deg", "helix_angle: 21.5")
    path = tmp_path / "broken.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(GearSetError) as info:
        load_gearset(path)
    return path, str(info.value)


@pytest.mark.parametrize("case", ["gearset_file", "speed_units", "integer_for_double", "damping"])
def test_bad_configuration_refuses_to_start_with_status_2(ros, launch, tmp_path, case):
    if case == "gearset_file":
        path, message = _broken_gearset(tmp_path)
        params = {"gearset_file": str(path)}
        assert "helix_angle" in message and "has no unit" in message
    elif case == "speed_units":
        params, message = {"speed_units": "furlongs"}, "speed_units: 'furlongs' is not allowed (allowed: rpm, rad/s, Hz)"
    elif case == "integer_for_double":
        params, message = {"grid_min_hz": 100}, "grid_min_hz"
    else:
        params = {"damping_model": "proportional", "stiffness_damping_s": 0.0, "mass_damping_per_s": 0.0}
        message = 'damping_model "proportional" needs one of them > 0'
    node = launch(params=params)
    assert node.wait(timeout=START_TIMEOUT) == 2
    out = node.output()
    assert message in out
    assert "FATAL" in out and "Traceback" not in out


# --------------------------------------------------------------------------------------
# speed_ramp
# --------------------------------------------------------------------------------------


def test_speed_ramp_sweeps_on_both_topics_and_exits(ros, launch):
    floats = ros.collect(Float64, topic("ramp_speed"), QOS_SPEED)
    joints = ros.collect(JointState, topic("ramp_joints"), QOS_SPEED)
    params = {
        "topic": "ramp_speed",
        "joint_state_topic": "ramp_joints",
        "member": "ring",
        "units": "rpm",
        "start": 100.0,
        "end": 700.0,
        "duration_s": 1.0,
        "rate_hz": 50.0,
        "hold_s": 0.5,
        "profile": "linear",
        "wait_for_subscribers": 1,
        "wait_timeout_s": 60.0,
    }
    ramp = launch("speed_ramp", params, node_name="speed_ramp")
    assert ros.spin_until(lambda: not ramp.alive(), START_TIMEOUT)
    assert ramp.wait(timeout=5) == 0, ramp.output()
    ros.spin_for(0.3)
    values = [m.data for m in floats]
    assert len(values) > 20
    assert values[-1] == 700.0 and 100.0 in values
    assert all(b >= a for a, b in zip(values, values[1:], strict=False)), "a linear up-ramp never goes down"
    assert all(list(m.name) == ["ring_joint"] for m in joints)
    assert joints[-1].velocity[0] == pytest.approx(700.0 * RPM, rel=1e-12)


@pytest.mark.parametrize(
    "params, message",
    [
        ({"profile": "sine"}, "profile: 'sine' is not allowed (allowed: linear, triangle, steps)"),
        ({"duration_s": 0.0}, "duration_s: 0 is not allowed: must be > 0"),
        ({"topic": "", "joint_state_topic": ""}, "nothing to publish on"),
        ({"member": "planet"}, "member: 'planet' is not allowed"),
    ],
)
def test_speed_ramp_refuses_bad_parameters(ros, launch, params, message):
    ramp = launch("speed_ramp", params, node_name="speed_ramp")
    assert ramp.wait(timeout=START_TIMEOUT) == 2
    out = ramp.output()
    assert message in out and "Traceback" not in out


# --------------------------------------------------------------------------------------
# The node's pure parts (no process): profile and sample checks
# --------------------------------------------------------------------------------------


def test_ramp_profiles():
    from gear_dynamics_ros.ros.speed_ramp import profile_value, validate

    base = {
        "topic": "t",
        "joint_state_topic": "",
        "joint_name": "",
        "member": "sun",
        "units": "rpm",
        "start": 100.0,
        "end": 500.0,
        "duration_s": 4.0,
        "rate_hz": 10.0,
        "hold_s": 1.0,
        "profile": "linear",
        "steps": 5,
        "exit_when_done": True,
        "wait_for_subscribers": 0,
        "wait_timeout_s": 1.0,
    }
    linear = validate(base)
    assert [profile_value(linear, t)[0] for t in (0.0, 1.0, 3.0, 5.0, 5.5)] == [100.0, 100.0, 300.0, 500.0, 500.0]
    assert profile_value(linear, 6.0) == (500.0, True) and not profile_value(linear, 5.99)[1]
    tri = validate({**base, "profile": "triangle"})
    assert [profile_value(tri, t)[0] for t in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)] == [100.0, 300.0, 500.0, 300.0, 100.0, 100.0]
    steps = validate({**base, "profile": "steps"})
    assert [profile_value(steps, t)[0] for t in (1.0, 1.7, 1.9, 4.9, 5.5)] == [100.0, 100.0, 200.0, 500.0, 500.0]
    assert validate({**base, "joint_state_topic": "j"}).joint_name == "sun_joint"
    with pytest.raises(ValueError, match="hold_s: -1 is not allowed"):
        validate({**base, "hold_s": -1.0})


def test_sample_checks_follow_the_gear_set(paper):
    from gear_dynamics_ros.monitor.config import parameter_specs, validate_config
    from gear_dynamics_ros.monitor.speed_checks import IGNORED_HELD_AT_REST, SpeedFusion

    specs = parameter_specs(0.0, {"modal_damping_ratio": 0.02, "stiffness_damping_s": 0.0, "mass_damping_per_s": 0.0})
    values = {s.name: s.default for s in specs}
    cfg = validate_config({**values, "reversible_members": ["ring"], "max_speed_rpm": 5000.0})
    fusion = SpeedFusion(cfg, paper.model)
    assert fusion.check_value("sun", math.nan) == "nan"
    assert fusion.check_value("sun", -math.inf) == "infinite"
    assert fusion.check_value("sun", 6000 * RPM) == "too_fast"
    assert fusion.check_value("sun", -100 * RPM) == "negative"
    assert fusion.check_value("ring", -100 * RPM) == ""
    assert fusion.check_value("sun", 1.0 * RPM) == "zero"  # 0.78 Hz mesh frequency
    assert fusion.check_value("sun", 2.0 * RPM) == ""  # 1.57 Hz
    assert fusion.check_value("carrier", 0.5 * RPM) == ""  # held, at rest
    assert fusion.check_value("carrier", 5.0 * RPM) == "held_member_moving"
    assert fusion.evaluate({"carrier": 0.0}, 0.0).reason == IGNORED_HELD_AT_REST
    ok = fusion.evaluate({"sun": 1000 * RPM}, 0.0)
    assert ok.accepted and ok.mesh_frequency_hz == pytest.approx(47 * 1000 / 60, rel=1e-12)
    with pytest.raises(ValueError, match="reversible_members: 'planet'"):
        validate_config({**values, "reversible_members": ["planet"]})


# --------------------------------------------------------------------------------------
# Recording and replay
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("executor", ["single_threaded", "events"])
def test_replay_of_the_recorded_run_equals_the_live_statuses(ros, launch, paper, tmp_path, executor):
    """The node records its run to MCAP; `gear-dynamics replay` of that file, with no
    arguments but the file, rebuilds the model from the recorded metadata and gives the
    same statuses, sample for sample, as the node published. With either executor (the
    EventsExecutor calls the subscriptions' callbacks its own way: ros/compat.py)."""
    from gear_dynamics_ros.replay import replay
    from gear_dynamics_ros.ros.compat import events_executor_class

    if executor == "events" and events_executor_class() is None:
        pytest.skip("this rclpy has no rclpy.experimental.EventsExecutor (Humble)")
    out = tmp_path / "run"
    node = launch(params={"mcap_enabled": True, "output_dir": str(out), "executor": executor})
    statuses = ros.collect(ResonanceStatus, topic("resonance_status"), QOS_STATUS)
    pub, publish = float_publisher(ros, "sun_speed")
    wait_for_listener(ros, pub, node)
    warm_up(ros, lambda: publish(WARM_RPM), statuses, node)
    sweep = list(np.linspace(300.0, 12000.0, 120)) + [float("nan"), 0.0, 5000.0]
    for value in sweep:
        publish(value)
        ros.spin_for(0.01)
    last = 5000.0 * RPM  # the last sample: its status comes last

    def done():
        return any(s.sun_speed_rad_s == pytest.approx(last, rel=1e-12) for s in statuses)

    assert ros.spin_until_progress(done, lambda: len(statuses), while_alive=node), node.output()
    ros.spin_for(0.3)
    stop_cleanly(node, signal.SIGINT)
    files = sorted(out.glob("*.mcap"))
    assert len(files) == 1, files
    result = replay(files[0])
    assert result.model_source.startswith("gear set recorded in the bag")
    replayed = result.statuses()
    # sample for sample, by the sample's time (the status stamp is the recorded log time)
    times = np.array([r["time_s"] for r in replayed])
    live_t = np.array([s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in statuses])
    k = np.clip(np.searchsorted(times, live_t), 0, times.size - 1)
    k = np.where(np.abs(times[np.maximum(k - 1, 0)] - live_t) < np.abs(times[k] - live_t), np.maximum(k - 1, 0), k)
    assert np.all(np.abs(times[k] - live_t) < 1e-6), "a live status whose sample is not in the recording"
    # samples received together (a loaded machine) share their time: such live statuses, in their
    # order, take the recorded ones of that time in order, not all the first of them
    for i in range(1, k.size):
        if k[i] <= k[i - 1] and k[i - 1] + 1 < times.size and abs(times[k[i - 1] + 1] - live_t[i]) < 1e-6:
            k[i] = k[i - 1] + 1
    assert np.unique(k).size == k.size
    for live, i in zip(statuses, k.tolist(), strict=True):
        rep = replayed[i]
        assert rep["sun_speed_rad_s"] == pytest.approx(live.sun_speed_rad_s, rel=1e-12)
        assert rep["mesh_frequency_hz"] == pytest.approx(live.mesh_frequency_hz, rel=1e-12)
        assert rep["mode_index"] == live.mode_index and rep["harmonic"] == live.harmonic
        assert rep["margin_percent"] == pytest.approx(live.margin_percent, rel=1e-12, abs=1e-12)
        assert rep["level"] == live.level
        assert rep["predicted_mesh_force_n"] == pytest.approx(live.predicted_mesh_force_n, rel=1e-12)
        assert rep["predicted_mesh"] == live.predicted_mesh
    # what this peer did not get: warm-up statuses published before its subscription matched (volatile)
    warm_f = float(paper.model.mesh_frequency_hz("sun", WARM_RPM * RPM))
    unseen = [replayed[i]["mesh_frequency_hz"] for i in sorted(set(range(len(replayed))) - set(k.tolist()))]
    assert all(f == pytest.approx(warm_f) for f in unseen), f"statuses the peer never got: {unseen}"
    reasons = dict(zip(*np.unique(result.reasons, return_counts=True), strict=True))
    assert reasons.get("nan") == 1 and reasons.get("zero") == 1
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["executor"] == executor
    assert summary["counts"]["accepted"] == len(replayed) and summary["counts"]["lost_before_node"] == 0


# --------------------------------------------------------------------------------------
# Chunked input, lost samples, the status bytes
# --------------------------------------------------------------------------------------


def test_speed_chunks_give_one_status_each_and_gaps_are_counted_as_lost(ros, launch, paper, tmp_path):
    from gear_dynamics_msgs.msg import SpeedChunk

    out = tmp_path / "chunks"
    node = launch(
        params={"sun_speed_topic": "", "speed_chunk_topic": "speed_chunks", "mcap_enabled": True, "output_dir": str(out)}
    )
    pub = ros.node.create_publisher(SpeedChunk, topic("speed_chunks"), QOS_SPEED)
    statuses = ros.collect(ResonanceStatus, topic("resonance_status"), QOS_STATUS)
    arrays = ros.collect(DiagnosticArray, "/diagnostics", QOS_DIAG)
    wait_for_listener(ros, pub, node)
    rate, n = 10000.0, 500  # 10 kHz, 50 ms chunks
    t0 = 1_700_000_000_000_000_000
    first = min((r for r in paper.monitor.resonances if r.harmonic == 1), key=lambda r: r.critical_mesh_frequency_hz)
    rpm_at_first = first.critical_mesh_frequency_hz / float(paper.model.mesh_frequency_hz("sun", RPM))
    sent = []

    def chunk(k: int, rpm: np.ndarray, unit: str = "rpm", member: str = "sun"):
        msg = SpeedChunk(sequence=k, sample_rate_hz=rate, member=member, unit=unit, samples=rpm.tolist())
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0 + int(k * n * 1e9 / rate), 1_000_000_000)
        pub.publish(msg)
        sent.append(msg)

    warm_up(ros, lambda: chunk(len(sent), np.full(n, WARM_RPM)), statuses, node)
    k0 = len(sent)
    ramp = np.linspace(0.99 * rpm_at_first, 1.01 * rpm_at_first, n)  # through the resonance inside the chunk
    chunk(k0, np.full(n, 0.5 * rpm_at_first))
    chunk(k0 + 1, ramp)
    chunk(k0 + 3, np.full(n, 0.5 * rpm_at_first))  # chunk k0 + 2 never sent: n samples lost
    chunk(k0 + 4, np.full(n, 1e6), unit="furlongs")  # a chunk the node cannot use: rejected, counted
    assert ros.spin_until(lambda: len(after_warm_up(statuses, 0)) >= 3, WAIT, while_alive=node), node.output()
    ros.spin_for(0.3)
    got = after_warm_up(statuses, 0)
    assert len(got) == 3, "one status per usable chunk"
    margins = paper.monitor.evaluate(paper.model.mesh_frequency_hz("sun", ramp * RPM)).margin_percent
    assert [s.level for s in got] == [0, 2, 0]  # the chunk's nearest sample: its excursion into the error band
    assert_status(got[1], paper, "sun", float(ramp[np.argmin(np.abs(margins))]) * RPM)

    def counted(entry):
        return entry[2].get("lost_samples") == str(n) and entry[2].get("rejected_bad_chunk") == str(n)

    assert ros.spin_until(lambda: any(counted(e) for e in diagnostics_of(arrays)), WAIT, while_alive=node), diagnostics_of(
        arrays
    )[-1]
    stop_cleanly(node, signal.SIGINT)
    summary = json.loads((out / "summary.json").read_text())
    (inp,) = summary["inputs"].values()
    assert inp["kind"] == "speed_chunk" and inp["lost_samples"] == n and inp["lost_messages"] == 1
    # (warm-up chunks sent before the subscription matched never reach it: not a loss)
    assert 5 <= inp["messages"] <= len(sent) and inp["samples"] == n * inp["messages"]
    assert summary["counts"]["accepted"] == inp["samples"] - n and summary["counts"]["lost_before_node"] == n
    from mcap.reader import make_reader

    (path,) = out.glob("*.mcap")
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        per_topic = {
            reader.get_summary().channels[c].topic: k for c, k in reader.get_summary().statistics.channel_message_counts.items()
        }
    assert per_topic[topic("speed_chunks")] == inp["messages"]  # every chunk taken is recorded, the bad one too
    assert json.loads(meta["gear_dynamics_inputs"][topic("speed_chunks")])["lost_samples"] == n


def test_status_payloads_are_what_rclpy_decodes(paper):
    """The numpy-built ResonanceStatus bytes decode with rclpy to the statuses' fields; Float64 decoding likewise."""
    from rclpy.serialization import deserialize_message, serialize_message

    from gear_dynamics_ros.monitor.live import SampleBatch, SamplePath
    from gear_dynamics_ros.monitor.speed_checks import SpeedFusion
    from gear_dynamics_ros.ros.cdr import StatusEncoder, float64_values

    values = np.array([1.5, -2.0, math.nan, math.inf, 1e300])
    np.testing.assert_array_equal(float64_values([serialize_message(Float64(data=float(v))) for v in values]), values)
    from gear_dynamics_ros.monitor.config import default_values, validate_config

    cfg = validate_config({**default_values(""), "ring_speed_topic": "ring"})
    fusion = SpeedFusion(cfg, paper.model)
    path = SamplePath(paper_analysis(paper), fusion)
    rad_s = np.linspace(300.0, 14000.0, 700) * RPM
    s = path.take(
        SampleBatch("/s", {"sun": rad_s}, 1_700_000_000_123_456_789 + np.arange(700, dtype=np.int64) * 997), 0.0
    ).statuses
    payloads = StatusEncoder(paper.monitor.resonances, paper.monitor.mesh_names).encode(s)
    assert len(payloads) == 700
    for i, data in enumerate(payloads):
        st = deserialize_message(data, ResonanceStatus)
        assert st.header.stamp.sec * 1_000_000_000 + st.header.stamp.nanosec == s.stamp_ns[i]
        assert list(st.measured_members) == ["sun"]
        assert_status(st, paper, "sun", float(rad_s[i]))


def paper_analysis(exp: Expected):
    from gear_dynamics_ros.monitor.analysis import Analysis
    from gear_dynamics_ros.monitor.config import default_values, validate_config
    from gear_dynamics_ros.monitor.resonance import BandOccupancy

    return Analysis(validate_config(default_values("")), exp.model, exp.spectra, exp.monitor, BandOccupancy(exp.monitor), "")


def test_multiarray_chunks_at_the_parameter_rate(ros, launch, paper):
    from std_msgs.msg import Float32MultiArray

    node = launch(
        params={
            "sun_speed_topic": "",
            "array_topic": "encoder",
            "array_type": "float32",
            "array_rate_hz": 5000.0,
            "array_units": "rad/s",
        }
    )
    pub = ros.node.create_publisher(Float32MultiArray, topic("encoder"), QOS_SPEED)
    statuses = ros.collect(ResonanceStatus, topic("resonance_status"), QOS_STATUS)
    arrays = ros.collect(DiagnosticArray, "/diagnostics", QOS_DIAG)
    wait_for_listener(ros, pub, node)
    n = 250  # 50 ms at 5 kHz
    warm = np.full(n, WARM_RPM * RPM, dtype=np.float32)
    warm_up(ros, lambda: pub.publish(Float32MultiArray(data=warm.tolist())), statuses, node)
    k = len(statuses)
    values = np.float32(2000 * RPM) * np.ones(n, dtype=np.float32)
    values[7] = np.nan  # one bad sample: rejected, the chunk still gives its status
    for _ in range(3):
        pub.publish(Float32MultiArray(data=values.tolist()))
    assert ros.spin_until(lambda: len(after_warm_up(statuses, k)) >= 3, WAIT, while_alive=node), node.output()
    ros.spin_for(0.3)
    got = after_warm_up(statuses, k)
    assert len(got) == 3, "one status per chunk"
    for st in got:
        assert_status(st, paper, "sun", float(np.float32(2000 * RPM)))
    # sample times continue at the rate: consecutive chunks n / rate apart
    t = [s.header.stamp.sec * 1_000_000_000 + s.header.stamp.nanosec for s in got]
    assert all(b > a for a, b in zip(t, t[1:], strict=False))

    def counted(entry):
        return entry[2].get("rejected_nan") == "3" and int(entry[2]["accepted_samples"]) >= n * 3 - 3

    assert ros.spin_until(lambda: any(counted(e) for e in diagnostics_of(arrays)), WAIT, while_alive=node)
    stop_cleanly(node, signal.SIGINT)


def test_uncertainty_bands_widen_the_resonances_and_ride_on_the_messages(ros, launch, tmp_path):
    """uncertainty_bands_file: ModalFrequencies carries p5/p50/p95, and a speed inside a band is
    at 0 % margin (ERROR, in_band) while its margin to the nominal frequency is kept."""
    model = GearSetModel.from_file(None)
    groups = model.modal.groups
    rows = [
        {
            "number": g.number,
            "nominal_hz": g.frequency_hz,
            "p5_hz": 0.96 * g.frequency_hz,
            "p50_hz": g.frequency_hz,
            "p95_hz": 1.03 * g.frequency_hz,
        }
        for g in groups
    ]
    bands_file = tmp_path / "bands.json"
    bands_file.write_text(json.dumps({"gearset_sha256": model.gearset.sha256, "modes": rows}))
    banded = expected(frequency_bands={r["number"]: (r["p5_hz"], r["p50_hz"], r["p95_hz"]) for r in rows})
    node = launch(params={"uncertainty_bands_file": str(bands_file)})
    pub, publish = float_publisher(ros, "sun_speed")
    statuses = ros.collect(ResonanceStatus, topic("resonance_status"), QOS_STATUS)
    modes = ros.collect(ModalFrequencies, topic("modal_frequencies"), QOS_LATCHED)
    wait_for_listener(ros, pub, node)
    warm_up(ros, lambda: publish(WARM_RPM), statuses, node)
    k = len(statuses)
    first = min((r for r in banded.monitor.resonances if r.harmonic == 1), key=lambda r: r.critical_mesh_frequency_hz)
    per_rpm = float(banded.model.mesh_frequency_hz("sun", RPM))
    below = next(
        x
        for x in np.linspace(0.95, 0.5, 46)
        if not banded.describe("sun", first.critical_mesh_frequency_hz * x / per_rpm * RPM)["in_band"]
    )
    rpms = [first.critical_mesh_frequency_hz * 0.98 / per_rpm, first.critical_mesh_frequency_hz * below / per_rpm]
    for v in rpms:
        publish(v)
    assert ros.spin_until(lambda: len(after_warm_up(statuses, k)) >= len(rpms) and modes, WAIT, while_alive=node), node.output()
    inside, outside = after_warm_up(statuses, k)[: len(rpms)]
    for st, v in zip((inside, outside), rpms, strict=True):
        assert_status(st, banded, "sun", v * RPM)
    assert inside.in_band and inside.margin_percent == 0.0 and inside.level == 2
    assert 0.0 < abs(inside.margin_to_nominal_percent) <= 2.0 + 1e-9, "in band: the nearest nominal, 2 % away or nearer"
    assert not outside.in_band and outside.margin_to_nominal_percent < outside.margin_percent < 0.0
    got = {m.index: m for m in modes[0].modes}
    for r in rows:
        m = got[r["number"]]
        assert (m.frequency_p5_hz, m.frequency_p50_hz, m.frequency_p95_hz) == pytest.approx(
            (r["p5_hz"], r["p50_hz"], r["p95_hz"])
        )
    stop_cleanly(node, signal.SIGINT)
    summary = summary_of(tmp_path)
    bands_used = summary["models"][-1]["uncertainty_bands"]
    assert bands_used["file"] == str(bands_file) and len(bands_used["modes"]) == len(rows)


def test_the_rest_of_a_queue_is_taken_once_the_first_message_is_a_window_old():
    """compat.coalescing_wait_s: the callback waits until its first message has waited the
    window since its reception, not longer; without a reception time (Humble) the window
    counts from the callback; a window of 0 never waits."""
    from gear_dynamics_ros.ros.compat import coalescing_wait_s

    now = 1_800_000_000_000_000_000
    assert coalescing_wait_s({"received_timestamp": now - 1_000_000}, now, 0.004) == pytest.approx(0.003)
    assert coalescing_wait_s({"received_timestamp": now - 4_000_000}, now, 0.004) == 0.0
    assert coalescing_wait_s({"received_timestamp": now - 50_000_000}, now, 0.004) == 0.0
    assert coalescing_wait_s({}, now, 0.004) == coalescing_wait_s({"received_timestamp": 0}, now, 0.004) == 0.004
    assert coalescing_wait_s({"received_timestamp": now}, now, 0.0) == 0.0


@pytest.mark.parametrize("kind", ["single_threaded", "events"])
def test_batched_subscriptions_get_payloads_and_message_info_from_either_executor(ros, kind):
    """compat.subscribe_batches under compat.create_executor: every message once, in order, as
    (CDR bytes, MessageInfo dict) whichever way the executor calls back (the EventsExecutor
    passes one (message, info) tuple where the Python executors pass two arguments)."""
    import struct

    import rclpy

    from gear_dynamics_ros.ros import compat

    if kind == "events" and compat.events_executor_class() is None:
        pytest.skip("this rclpy has no rclpy.experimental.EventsExecutor (Humble)")
    node = rclpy.create_node(f"batch_probe_{kind}", context=ros.context)
    batches: list = []
    name = topic(f"batch_probe_{kind}")
    compat.subscribe_batches(node, Float64, name, batches.append, QOS_SPEED, limit=100, window_s=0.002)
    executor, made, why = compat.create_executor(kind, context=ros.context)
    assert (made, why) == (kind, "")
    executor.add_node(node)
    pub = ros.node.create_publisher(Float64, name, QOS_SPEED)
    try:

        def spin_until(predicate) -> bool:  # progress, not a time: gives up after 30 s without any
            last, since = None, time.monotonic()
            while not predicate():
                executor.spin_once(timeout_sec=0.05)
                count = (pub.get_subscription_count(), sum(len(b) for b in batches))
                if count != last:
                    last, since = count, time.monotonic()
                elif time.monotonic() - since > 30.0:
                    return False
            return True

        assert spin_until(lambda: pub.get_subscription_count() >= 1)
        for k in range(40):
            pub.publish(Float64(data=float(k)))
        assert spin_until(lambda: sum(len(b) for b in batches) >= 40)
        taken = [item for b in batches for item in b]
        assert [struct.unpack_from("<d", p, 4)[0] for p, _ in taken] == [float(k) for k in range(40)]
        assert all(isinstance(p, bytes) and isinstance(i, dict) for p, i in taken)
        if compat.supports_message_info():
            assert all(int(i.get("received_timestamp") or 0) > 0 for _, i in taken)
    finally:
        executor.shutdown(timeout_sec=5.0)
        node.destroy_node()
