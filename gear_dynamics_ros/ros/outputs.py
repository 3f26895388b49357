"""The node's outputs: its publishers, the recorders, and the log time of everything recorded.

Every message the node publishes is serialised once (``serialize_message``, or numpy for
the statuses: :class:`cdr.StatusEncoder`) and those bytes are both published
(``Publisher.publish`` takes serialised bytes) and handed to the recorders. Every input
message is recorded as the bytes that came. Recorded log times are monotonic per topic
(:func:`monitor.live.monotonic_ns`): a time that would step back is held at the previous
one (docs/ros.md, "Stamps and log times").

Recorder interface (every method optional; an exception is caught, counted in
``recorder_errors`` and logged once per recorder and method, never reaching the node):

    on_model(model, spectra, monitor)           after each (re)build, before its messages
    on_serialized(topic, msg_type, payloads, log_times_ns, publish_times_ns, qos)
        a batch of CDR payloads of one topic: every input message and every published one
    on_statuses(statuses: StatusBatch, monitor) the statuses of a batch, as arrays
    on_metadata(name, data: dict[str, str])     a metadata record (the input accounting at close)
    on_order_cuts(channel, t_s, mesh_frequency_hz, harmonic, amplitude, unit)   measured order cuts
    on_waterfall(channel, mesh_frequency_hz, frequency_hz, amplitude, unit)     a channel's waterfall
    on_identification(rows: list[dict])         the measured-versus-predicted table (IdentifiedResonance fields)
    diagnostics() -> dict[str, str]             state and counts, shown in /diagnostics
    problem -> str | None                       why it is not working; logged once at WARN (unless
                                                the recorder has ``logs_own_problems = True``)
    close()                                     once, at shutdown, after the last message

Recorders come from :data:`RECORDER_MODULES` (``module.create_recorder(node)``, when the
switch parameter enables it and the module imports) or ``GearDynamicsNode(recorders=...)``.
"""

from __future__ import annotations

import importlib

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from gear_dynamics_msgs.msg import ElasticMode, MeshForceCurve, MeshForceSpectra, ModalFrequencies, ResonanceStatus
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import serialize_message

from ..monitor.live import StatusBatch, monotonic_ns
from . import compat as ros_compat
from .cdr import StatusEncoder

#: (module, parameter that enables it) for load_recorders
RECORDER_MODULES = (
    ("gear_dynamics_ros.ros.mcap_recorder", "mcap_enabled"),
    ("gear_dynamics_ros.ros.rerun_recorder", "rerun_mode"),
)

QOS_LATCHED = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)


def status_qos(speed_queue_depth: int) -> QoSProfile:
    """resonance_status: reliable, volatile, keep last 10 x speed_queue_depth up to 20,000 (and
    never less than one take). The node publishes a take's statuses at once (up to
    speed_queue_depth); a subscriber that acknowledges late (a loaded machine, UDP repairs)
    still gets them from the writer's history, unless it falls that far behind: then it loses
    the oldest. The node never blocks for a slow subscriber; the MCAP keeps every status."""
    depth = int(speed_queue_depth)
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_LAST,
        depth=max(100, depth, min(10 * depth, 20000)),
        reliability=QoSReliabilityPolicy.RELIABLE,
        durability=QoSDurabilityPolicy.VOLATILE,
    )


QOS_DIAGNOSTICS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)


def type_name(msg_or_cls) -> str:
    """ROS type name of a message class or instance, e.g. 'std_msgs/msg/Float64'."""
    cls = msg_or_cls if isinstance(msg_or_cls, type) else type(msg_or_cls)
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


def to_float_array(values):
    """float64[] field value (array.array works on every distro; numpy only on newer ones)."""
    import array

    out = array.array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


class RecorderSet:
    """Calls every recorder; no exception from a recorder reaches the node (logged once)."""

    def __init__(self, logger):
        self._logger = logger
        self.items: list = []
        self.errors = 0
        self._logged: set = set()
        self._problems_reported: set = set()

    def add(self, recorder) -> None:
        self.items.append(recorder)

    def call(self, method: str, *args) -> None:
        for r in self.items:
            fn = getattr(r, method, None)
            if fn is None:
                continue
            try:
                fn(*args)
            except Exception as exc:  # noqa: BLE001 - a recorder must never stop the node
                self.errors += 1
                key = (id(r), method)
                if key not in self._logged:
                    self._logged.add(key)
                    self._logger.error(
                        f"recorder {type(r).__name__}.{method} failed: {type(exc).__name__}: {exc} "
                        "(the node goes on; further errors of this call are counted, not logged)"
                    )

    def diagnostics(self) -> list[tuple[str, str]]:
        """(key, value) of every recorder's diagnostics(), keys prefixed with its kind; problems logged once."""
        out = []
        for r in self.items:
            name = getattr(r, "kind", type(r).__name__)
            problem = getattr(r, "problem", None)
            # (a recorder that logs its own problem through the node's logger says so: not twice)
            if problem and problem not in self._problems_reported and not getattr(r, "logs_own_problems", False):
                self._problems_reported.add(problem)
                self._logger.warning(f"{name} recorder: {problem}")
            fn = getattr(r, "diagnostics", None)
            try:
                values = fn() if fn is not None else {}
            except Exception as exc:  # noqa: BLE001 - a recorder must never stop the node
                values = {"state": f"diagnostics failed: {type(exc).__name__}: {exc}"}
            out += [(f"{name}_{k}", str(v)) for k, v in values.items()]
            if problem:
                out.append((f"{name}_problem", str(problem)))
        return out


def load_recorders(node) -> list:
    """Recorders of the layer modules enabled by the node's parameters (see RECORDER_MODULES)."""
    out = []
    log = node.get_logger()
    for module_name, switch in RECORDER_MODULES:
        value = node.get_parameter(switch).value
        if value is False or (isinstance(value, str) and value.lower() == "off"):
            continue
        try:
            module = importlib.import_module(module_name)
            recorder = module.create_recorder(node)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                log.info(f"{switch}: {module_name} is not available in this installation; not recording with it")
            else:
                log.error(f"{switch}: {module_name} cannot be imported ({exc}); not recording with it")
            continue
        except Exception as exc:  # noqa: BLE001 - a broken layer must not stop the node
            log.error(f"{switch}: {module_name} failed ({type(exc).__name__}: {exc}); not recording with it")
            continue
        if recorder is not None:
            out.append(recorder)
    return out


class Outputs:
    """The node's publishers and recorders; see the module docstring."""

    def __init__(self, node, recorders: RecorderSet, speed_queue_depth: int = 5000):
        self._node = node
        self.recorders = recorders
        self._status_qos = status_qos(speed_queue_depth)
        self._pub_modes = ros_compat.create_quiet_publisher(node, ModalFrequencies, "modal_frequencies", QOS_LATCHED)
        self._pub_spectra = ros_compat.create_quiet_publisher(node, MeshForceSpectra, "mesh_force_spectra", QOS_LATCHED)
        self._pub_status = ros_compat.create_quiet_publisher(node, ResonanceStatus, "resonance_status", self._status_qos)
        self._pub_diag = ros_compat.create_quiet_publisher(node, DiagnosticArray, "/diagnostics", QOS_DIAGNOSTICS)
        self._topics = {id(p): ros_compat.topic_name(p, "") for p in (self._pub_modes, self._pub_spectra, self._pub_status)}
        self._topics[id(self._pub_diag)] = ros_compat.topic_name(self._pub_diag, "/diagnostics")
        self._qos = {
            id(self._pub_modes): QOS_LATCHED,
            id(self._pub_spectra): QOS_LATCHED,
            id(self._pub_status): self._status_qos,
            id(self._pub_diag): QOS_DIAGNOSTICS,
        }
        self._status_type = type_name(ResonanceStatus)
        self._last_log_ns: dict[str, int] = {}
        self._encoder: StatusEncoder | None = None
        self._monitor = None
        self.statuses_published = 0

    def add_publisher(self, msg_cls, topic: str, qos):
        """One more publisher whose messages go through publish() (serialised once, recorded)."""
        pub = ros_compat.create_quiet_publisher(self._node, msg_cls, topic, qos)
        self._topics[id(pub)] = ros_compat.topic_name(pub, topic)
        self._qos[id(pub)] = qos
        return pub

    # ------------------------------------------------------------------ model

    def use_model(self, analysis) -> None:
        """Hand a new model to the recorders and publish its modal frequencies and spectra."""
        self._monitor = analysis.monitor
        self._encoder = StatusEncoder(analysis.monitor.resonances, analysis.monitor.mesh_names)
        self.recorders.call("on_model", analysis.model, analysis.spectra, analysis.monitor)
        self.publish(self._pub_modes, modes_msg(analysis, self._node.get_clock().now().to_msg()))
        self.publish(self._pub_spectra, spectra_msg(analysis, self._node.get_clock().now().to_msg()))

    # ------------------------------------------------------------------ publishing

    def publish(self, publisher, msg) -> None:
        """Serialise once, publish those bytes, record them (log time: the header stamp, else now)."""
        data = serialize_message(msg)
        publisher.publish(data)
        header = getattr(msg, "header", None)
        stamp = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec) if header is not None else None
        now = stamp if stamp else self._node.get_clock().now().nanoseconds
        self.record(self._topics[id(publisher)], type_name(msg), [data], np.array([now]), None, self._qos[id(publisher)])

    def publish_diagnostics(self, msg) -> None:
        self.publish(self._pub_diag, msg)

    def publish_statuses(self, statuses: StatusBatch) -> None:
        """One ResonanceStatus per entry: encoded together, published and recorded as the same bytes."""
        if statuses.size == 0:
            return
        payloads = self._encoder.encode(statuses)
        publish = self._pub_status.publish
        for data in payloads:  # one rclpy call per message: what publishing costs
            publish(data)
        self.statuses_published += len(payloads)
        topic = self._topics[id(self._pub_status)]
        self.record(topic, self._status_type, payloads, statuses.stamp_ns, statuses.stamp_ns, self._status_qos)
        self.recorders.call("on_statuses", statuses, self._monitor)

    # ------------------------------------------------------------------ recording

    def record(self, topic: str, msg_type: str, payloads: list[bytes], log_ns, publish_ns, qos) -> None:
        """Hand payloads to the recorders with log times made monotonic on this topic."""
        if not self.recorders.items or not payloads:
            return
        log = monotonic_ns(np.asarray(log_ns, dtype=np.int64), self._last_log_ns.get(topic))
        self._last_log_ns[topic] = int(log[-1])
        publish = None if publish_ns is None else np.where(np.asarray(publish_ns) > 0, publish_ns, log)
        self.recorders.call("on_serialized", topic, msg_type, payloads, log, publish, qos)


def modes_msg(analysis, stamp) -> ModalFrequencies:
    modal = analysis.model.modal
    msg = ModalFrequencies()
    msg.header.stamp = stamp
    msg.gearset_name = analysis.gearset.name
    msg.gearset_sha256 = analysis.gearset.sha256
    msg.dof = analysis.gearset.dof
    msg.rigid_body_modes = modal.rigid_body_modes
    bands = analysis.frequency_percentiles
    nan = (float("nan"),) * 3
    msg.modes = [
        ElasticMode(
            index=g.number,
            frequency_hz=float(g.frequency_hz),
            multiplicity=g.multiplicity,
            type=g.type,
            sides=g.sides,
            dominant_motion=g.dominant_motion,
            frequency_p5_hz=bands.get(g.number, nan)[0],
            frequency_p50_hz=bands.get(g.number, nan)[1],
            frequency_p95_hz=bands.get(g.number, nan)[2],
        )
        for g in modal.groups
    ]
    return msg


def spectra_msg(analysis, stamp) -> MeshForceSpectra:
    r = analysis.spectra
    d = r.damping
    msg = MeshForceSpectra()
    msg.header.stamp = stamp
    msg.gearset_sha256 = r.gearset.sha256
    msg.stagger_rad = float(r.excitation.stagger)
    msg.damping_model = d.model
    msg.modal_damping_ratio = float(d.modal_ratio)
    msg.stiffness_damping_s = float(d.stiffness_coefficient)
    msg.mass_damping_per_s = float(d.mass_coefficient)
    msg.harmonics = r.excitation.harmonics
    msg.mesh_frequency_hz = to_float_array(r.mesh_frequency_hz)
    msg.meshes = [MeshForceCurve(name=n, amplitude_n=to_float_array(r.peak[:, i])) for i, n in enumerate(r.mesh_names)]
    return msg
