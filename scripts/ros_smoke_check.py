#!/usr/bin/env python3
"""Smoke check of the ROS 2 environment made by scripts/setup.sh.

Run it inside the environment:

    source scripts/env.sh kilted   # or jazzy
    python scripts/ros_smoke_check.py

1. In one process: an rclpy node publishes a gear_dynamics_msgs/msg/ResonanceStatus
   and a diagnostic_msgs/msg/DiagnosticArray and receives both through its own
   subscriptions (middleware, the generated typesupport of gear_dynamics_msgs and
   the wheels' message packages).
2. Across processes: a child process (this script with --child) publishes the
   same two messages and this process receives them (discovery on localhost).

Prints OK and exits 0 on success; prints FAIL and exits 1 otherwise.
It isolates itself: a ROS_DOMAIN_ID of its own (unless one is set), discovery
limited to localhost and a temporary ROS_LOG_DIR.
"""

import os
import shutil
import subprocess
import sys
import tempfile
import time

TIMEOUT_S = 20.0


def isolate() -> str | None:
    """Own domain, localhost discovery, temporary log dir (unless already set).

    Must run before rclpy is imported: rcl reads these at init. Returns the
    log dir it created, if any, for removal at the end.
    """
    os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # Jazzy+
    if "ROS_LOG_DIR" in os.environ:
        return None
    log_dir = tempfile.mkdtemp(prefix="ros_smoke_log_")
    os.environ["ROS_LOG_DIR"] = log_dir
    return log_dir


def sample_messages(stamp):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from gear_dynamics_msgs.msg import ResonanceStatus

    status = ResonanceStatus()
    status.header.stamp = stamp
    status.header.frame_id = "gearbox"
    status.mesh_frequency_hz = 1234.5
    status.measured_members = ["sun", "carrier"]
    status.mode_index = 7
    status.mode_type = "sequentially-phased"
    status.level = ResonanceStatus.LEVEL_WARN

    diag = DiagnosticArray()
    diag.header.stamp = stamp
    diag.status = [
        DiagnosticStatus(
            level=DiagnosticStatus.WARN,
            name="gear_dynamics/resonance",
            message="smoke",
            values=[KeyValue(key="margin_percent", value="-3.0")],
        )
    ]
    return status, diag


def messages_ok(status, diag) -> bool:
    from diagnostic_msgs.msg import DiagnosticStatus
    from gear_dynamics_msgs.msg import ResonanceStatus

    return (
        status.mesh_frequency_hz == 1234.5
        and list(status.measured_members) == ["sun", "carrier"]
        and status.mode_type == "sequentially-phased"
        and status.level == ResonanceStatus.LEVEL_WARN
        and diag.status[0].level == DiagnosticStatus.WARN  # bytes in rclpy
        and diag.status[0].values[0].key == "margin_percent"
    )


def qos():
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

    return QoSProfile(
        depth=10,
        reliability=QoSReliabilityPolicy.RELIABLE,
        durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
    )


def run_child() -> int:
    """Publish the sample messages on smoke/remote/* until heard, then exit."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from gear_dynamics_msgs.msg import ResonanceStatus

    rclpy.init()
    node = rclpy.create_node("gear_dynamics_smoke_child")
    try:
        pub_status = node.create_publisher(ResonanceStatus, "smoke/remote/resonance", qos())
        pub_diag = node.create_publisher(DiagnosticArray, "smoke/remote/diagnostics", qos())
        status, diag = sample_messages(node.get_clock().now().to_msg())
        deadline = time.monotonic() + TIMEOUT_S
        matched_at = None
        while time.monotonic() < deadline:
            pub_status.publish(status)
            pub_diag.publish(diag)
            if pub_status.get_subscription_count() and pub_diag.get_subscription_count():
                matched_at = matched_at or time.monotonic()
                if time.monotonic() - matched_at > 1.0:  # keep publishing 1 s after match
                    return 0
            time.sleep(0.05)
        return 1
    finally:
        node.destroy_node()
        rclpy.shutdown()


def receive(node, executor, topics, until):
    """Spin until a message arrived on every (type, topic) or until the deadline."""
    received = {}
    for msg_type, topic in topics:
        node.create_subscription(msg_type, topic, lambda m, t=topic: received.setdefault(t, m), qos())
    while len(received) < len(topics) and time.monotonic() < until:
        executor.spin_once(timeout_sec=0.1)
    return received


def main() -> int:
    if "--child" in sys.argv[1:]:
        return run_child()

    created_log_dir = isolate()
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from gear_dynamics_msgs.msg import ResonanceStatus
    from rclpy.executors import SingleThreadedExecutor

    failures = []
    child = None
    rclpy.init()
    node = rclpy.create_node("gear_dynamics_smoke_check")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        # 1. in-process round trip (TRANSIENT_LOCAL: the late subscription still gets them)
        status, diag = sample_messages(node.get_clock().now().to_msg())
        node.create_publisher(ResonanceStatus, "smoke/resonance", qos()).publish(status)
        node.create_publisher(DiagnosticArray, "smoke/diagnostics", qos()).publish(diag)
        local = receive(
            node,
            executor,
            [
                (ResonanceStatus, "smoke/resonance"),
                (DiagnosticArray, "smoke/diagnostics"),
            ],
            time.monotonic() + TIMEOUT_S,
        )
        if len(local) < 2:
            failures.append(f"in-process: received only {sorted(local)}")
        elif not messages_ok(local["smoke/resonance"], local["smoke/diagnostics"]):
            failures.append("in-process: round-tripped messages differ")

        # 2. from a second process, same domain, localhost discovery
        child = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--child"])
        remote = receive(
            node,
            executor,
            [
                (ResonanceStatus, "smoke/remote/resonance"),
                (DiagnosticArray, "smoke/remote/diagnostics"),
            ],
            time.monotonic() + TIMEOUT_S,
        )
        if len(remote) < 2:
            failures.append(f"cross-process: received only {sorted(remote)}")
        elif not messages_ok(remote["smoke/remote/resonance"], remote["smoke/remote/diagnostics"]):
            failures.append("cross-process: received messages differ")
        # Keep spinning while the child finishes, so it sees this subscriber.
        end = time.monotonic() + TIMEOUT_S
        while child.poll() is None and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        if child.poll() is None:
            child.terminate()
            failures.append("cross-process: child did not finish")
        elif child.returncode != 0:
            failures.append(f"cross-process: child exited {child.returncode}")
    finally:
        if child is not None and child.poll() is None:
            child.kill()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
        if created_log_dir:
            shutil.rmtree(created_log_dir, ignore_errors=True)

    domain = os.environ["ROS_DOMAIN_ID"]
    if failures:
        print(f"FAIL (ROS_DOMAIN_ID={domain}): " + "; ".join(failures), file=sys.stderr)
        return 1
    print(
        f"OK: ResonanceStatus + DiagnosticArray in-process and cross-process "
        f"(rmw={os.environ.get('RMW_IMPLEMENTATION', '?')}, "
        f"ROS_DISTRO={os.environ.get('ROS_DISTRO', '?')}, ROS_DOMAIN_ID={domain})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
