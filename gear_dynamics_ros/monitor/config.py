"""The node's parameters without ROS: their specs, defaults and validation.

Shared by the ROS node (ros/node.py declares these as ROS parameters) and the bag replay
(replay.py re-creates a recorded node's configuration from the parameters in the bag).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..model.gearset_file import load_gearset
from ..model.kinematics import MEMBERS
from .orders import WINDOWS, OrderTrackingConfig
from .resonance import MarginBands
from .vibration import ChannelConfig

UNITS = {"rpm": "rpm", "rad/s": "rad/s", "hz": "Hz"}
DAMPING_MODELS = ("file", "modal", "proportional")
RERUN_MODES = ("save", "spawn", "connect", "off")
RELIABILITIES = ("reliable", "best_effort")
EXECUTORS = ("auto", "events", "single_threaded")


#: placeholder file-dependent defaults, for listing the parameters without reading a file
_ZERO_D = {"modal_damping_ratio": 0.0, "stiffness_damping_s": 0.0, "mass_damping_per_s": 0.0}


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any
    description: str
    read_only: bool = False
    model: bool = False  # a change rebuilds the model and monitor
    constraints: str = ""


def parameter_specs(stagger_default: float, damping_defaults: dict) -> list[ParamSpec]:
    """Every parameter of the node, in declaration order (defaults that depend on the file passed in)."""
    # Long on purpose: a declarative table, one entry per node parameter.
    P = ParamSpec
    return [
        P(
            "gearset_file",
            "",
            'Gear-set YAML file; "" = the built-in paper example (gearset.example_path()).',
            model=True,
        ),
        # ---- speed inputs
        P("sun_speed_topic", "sun_speed", 'std_msgs/Float64 sun speed topic; "" disables it.', read_only=True),
        P("ring_speed_topic", "", 'std_msgs/Float64 ring speed topic; "" disables it.', read_only=True),
        P("carrier_speed_topic", "", 'std_msgs/Float64 carrier speed topic; "" disables it.', read_only=True),
        P("joint_state_topic", "", 'sensor_msgs/JointState topic (velocity field); "" disables it.', read_only=True),
        P(
            "speed_chunk_topic",
            "",
            'gear_dynamics_msgs/SpeedChunk topic (stamped chunks of one member; rate and unit in the message); "" disables it.',
            read_only=True,
        ),
        P(
            "array_topic",
            "",
            'std_msgs/Float64MultiArray or Float32MultiArray chunk topic (array_member at array_rate_hz); "" disables it.',
            read_only=True,
        ),
        P("array_type", "float64", "Element type of array_topic.", read_only=True, constraints="float64 | float32"),
        P("array_member", "sun", "Member whose speed array_topic carries.", read_only=True, constraints="sun | ring | carrier"),
        P("array_rate_hz", 10000.0, "Sample rate of array_topic [Hz].", read_only=True, constraints="> 0"),
        P("array_units", "rpm", "Units of array_topic samples.", read_only=True, constraints="rpm | rad/s | Hz"),
        P("sun_joint", "sun_joint", 'JointState joint name of the sun; "" = not in the JointState.', read_only=True),
        P("ring_joint", "ring_joint", 'JointState joint name of the ring; "" = not in the JointState.', read_only=True),
        P(
            "carrier_joint",
            "carrier_joint",
            'JointState joint name of the carrier; "" = not in the JointState.',
            read_only=True,
        ),
        P("speed_units", "rpm", "Units of the Float64 speed topics.", constraints="rpm | rad/s | Hz"),
        P(
            "joint_state_units",
            "rad/s",
            "Units of JointState velocities (ROS convention, REP 103: rad/s).",
            constraints="rpm | rad/s | Hz",
        ),
        P(
            "speed_qos_reliability",
            "reliable",
            "Reliability of the speed subscriptions (best_effort also hears best-effort sensor publishers).",
            read_only=True,
            constraints="reliable | best_effort",
        ),
        P(
            "speed_queue_depth",
            5000,
            "Depth of the speed subscriptions' queue: messages that arrive while the node is busy wait here (5 s at 1 kHz); "
            "the node takes all that wait at once, what overflows is lost before it and counted.",
            read_only=True,
            constraints="1 to 100000",
        ),
        P(
            "speed_batch_window_ms",
            2.0,
            "Coalescing window of the speed and vibration inputs [ms]: the node takes a topic's messages once the "
            "first has waited this long, all at once (fewer, larger batches: less CPU per sample at 0.5-1 kHz, at "
            "most this much more latency); 0 takes each message as soon as it comes.",
            read_only=True,
            constraints="0 to 100",
        ),
        P(
            "executor",
            "auto",
            'rclpy executor of the node: "events" (rclpy.experimental.EventsExecutor, Jazzy and Kilted: its '
            "wake-up and dispatch in C++, a third of the per-message cost of the Python executors), "
            '"single_threaded" (SingleThreadedExecutor, every distribution), "auto" = events where rclpy has it.',
            read_only=True,
            constraints="auto | events | single_threaded",
        ),
        P(
            "speed_consistency_tolerance",
            0.02,
            "Relative tolerance of Willis' relation when two non-held members are measured [-].",
            constraints="0 < x <= 1",
        ),
        P(
            "stale_timeout_s",
            1.0,
            "No valid speed for this long [s]: diagnostics STALE; also the age limit for combining two members.",
            constraints="> 0",
        ),
        P(
            "reversible_members",
            ["sun", "ring", "carrier"],
            "Members allowed to run at a negative speed; a negative speed of any other member is rejected.",
            constraints="subset of sun, ring, carrier",
        ),
        P("max_speed_rpm", 100000.0, "Absurd-speed limit: samples faster than this are rejected [rpm].", constraints="> 0"),
        # ---- vibration inputs (docs/ros.md, "Vibration inputs")
        P(
            "vibration_channels",
            [""],
            'Vibration channels, one entry each: "topic,channel,unit,angle_deg,sample_rate_hz[,message_type]" '
            "(message_type vibration_chunk (default) | float32_array | float64_array; angle_deg: the sensor's "
            'position on the ring housing, radial); [""] = none (ROS cannot type an empty list).',
            read_only=True,
        ),
        P(
            "vibration_period_s",
            0.25,
            "Vibration chunks are order-tracked on a timer of this period [s] (not per message).",
            read_only=True,
            constraints="0.01 to 10",
        ),
        P("order_cuts_rate_hz", 1.0, "Highest rate of the order_cuts messages [Hz].", read_only=True, constraints="0.01 to 50"),
        P(
            "order_block_revolutions",
            0.0,
            "Order-tracking block length in revolutions of the reference; 0 = 4 of the measured member (2 of a turning carrier).",
            read_only=True,
            constraints="0 to 1024",
        ),
        P("order_overlap", 0.75, "Overlap of consecutive order-tracking blocks [-].", read_only=True, constraints="0 to 0.95"),
        P(
            "order_window",
            "hann",
            "Window of the order-tracking blocks.",
            read_only=True,
            constraints=" | ".join(WINDOWS),
        ),
        # ---- model
        P("grid_min_hz", 100.0, "Lowest mesh frequency of the published force spectra [Hz].", model=True, constraints="> 0"),
        P(
            "grid_max_hz",
            0.0,
            "Highest mesh frequency of the published force spectra [Hz]; 0 = auto: 1.1 x the highest critical mesh "
            "frequency of the monitored resonances, so that the spectra show every resonance the node watches.",
            model=True,
            constraints="0 (auto) or > grid_min_hz",
        ),
        P("grid_points", 2000, "Points of the spectra grid (linear spacing).", model=True, constraints="2 to 20000"),
        P(
            "harmonics",
            0,
            "Transmission-error harmonics summed: 0 = all in the file, else 1..L.",
            model=True,
            constraints="0 to L",
        ),
        P(
            "stagger_rad",
            stagger_default,
            "Right-to-left stagger gamma_stg [rad]; default: the gear-set file's transmission_error.stagger.",
            model=True,
        ),
        P(
            "damping_model",
            "file",
            'Damping: "file" (as the gear-set file says), "modal" (constant zeta) or "proportional" (C = eps K + eta M).',
            model=True,
            constraints="file | modal | proportional",
        ),
        P(
            "modal_damping_ratio",
            damping_defaults["modal_damping_ratio"],
            'zeta [-] for damping_model "modal" (default: the file\'s, else 0.02).',
            model=True,
            constraints="0 < zeta < 1",
        ),
        P(
            "stiffness_damping_s",
            damping_defaults["stiffness_damping_s"],
            'epsilon [s] for damping_model "proportional" (default: the file\'s, else 0).',
            model=True,
            constraints="0 to 1 s",
        ),
        P(
            "mass_damping_per_s",
            damping_defaults["mass_damping_per_s"],
            'eta [1/s] for damping_model "proportional" (default: the file\'s, else 0).',
            model=True,
            constraints="0 to 1e6 1/s",
        ),
        P("warn_margin_percent", 10.0, "|margin| within this: WARN [%].", model=True, constraints="error <= warn <= 100"),
        P("error_margin_percent", 3.0, "|margin| within this: ERROR [%].", model=True, constraints="0 < error <= warn"),
        P(
            "uncertainty_bands_file",
            "",
            "Bands of the natural frequencies (p5..p95, the JSON of gear-dynamics uncertainty --output): the margin is then "
            'measured to the nearer band edge; "" = none, margins to the nominal frequencies.',
            model=True,
        ),
        P(
            "max_mode_frequency_hz",
            20000.0,
            "Modes above this natural frequency are not monitored [Hz].",
            model=True,
            constraints="> 0",
        ),
        # ---- outputs
        P(
            "output_dir",
            "",
            'Output directory (summary.json, recordings); "" = $ROS_HOME (or ~/.ros)/gear_dynamics/<YYYYmmdd-HHMMSS>.',
            read_only=True,
        ),
        P("mcap_enabled", True, "Record an MCAP file into output_dir (the MCAP recorder layer).", read_only=True),
        P(
            "rerun_mode",
            "save",
            'rerun stream: "save" (.rrd in output_dir), "spawn" (a viewer), "connect" (rerun_url), "off".',
            read_only=True,
            constraints="save | spawn | connect | off",
        ),
        P("rerun_url", "", 'rerun viewer URL for rerun_mode "connect" ("" = the rerun default).', read_only=True),
        P(
            "rerun_python",
            "",
            'Python interpreter of the rerun worker process, with its own rerun-sdk and numpy ("" = the node\'s own; '
            'Humble: a small venv, README "On a rig PC").',
            read_only=True,
        ),
    ]


@dataclass(frozen=True)
class NodeConfig:
    """Validated parameter values."""

    gearset_file: str
    sun_speed_topic: str
    ring_speed_topic: str
    carrier_speed_topic: str
    joint_state_topic: str
    speed_chunk_topic: str
    array_topic: str
    array_type: str
    array_member: str
    array_rate_hz: float
    array_units: str
    sun_joint: str
    ring_joint: str
    carrier_joint: str
    speed_units: str
    joint_state_units: str
    speed_qos_reliability: str
    speed_queue_depth: int
    speed_batch_window_ms: float
    executor: str
    speed_consistency_tolerance: float
    stale_timeout_s: float
    reversible_members: tuple
    max_speed_rpm: float
    vibration_channels: tuple  # VibrationTopic
    vibration_period_s: float
    order_cuts_rate_hz: float
    order_block_revolutions: float
    order_overlap: float
    order_window: str
    grid_min_hz: float
    grid_max_hz: float
    grid_points: int
    harmonics: int
    stagger_rad: float
    damping_model: str
    modal_damping_ratio: float
    stiffness_damping_s: float
    mass_damping_per_s: float
    warn_margin_percent: float
    error_margin_percent: float
    uncertainty_bands_file: str
    max_mode_frequency_hz: float
    output_dir: str
    mcap_enabled: bool
    rerun_mode: str
    rerun_url: str
    rerun_python: str

    def speed_topic(self, member: str) -> str:
        return getattr(self, f"{member}_speed_topic")

    def joint(self, member: str) -> str:
        return getattr(self, f"{member}_joint")

    def model_key(self) -> tuple:
        """The values the model depends on (damping values the damping model does not use left out)."""
        unused = {
            "file": ("modal_damping_ratio", "stiffness_damping_s", "mass_damping_per_s"),
            "modal": ("stiffness_damping_s", "mass_damping_per_s"),
            "proportional": ("modal_damping_ratio",),
        }[self.damping_model]
        return tuple(getattr(self, s) for s in MODEL_PARAMETERS if s not in unused)


MODEL_PARAMETERS = tuple(s.name for s in parameter_specs(0.0, _ZERO_D) if s.model)
GEARSET_FILE_HELP = parameter_specs(0.0, _ZERO_D)[0].description


def _finite(name: str, value: float, *, low: float | None = None, high: float | None = None, low_open=True) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name}: {value!r} is not a finite number")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"{name}: {value:g} is not allowed: must be {'>' if low_open else '>='} {low:g}")
    if high is not None and value > high:
        raise ValueError(f"{name}: {value:g} is out of range: must be <= {high:g}")
    return value


def _choice(name: str, value: str, options) -> str:
    text = str(value).strip().lower()
    allowed = {o.lower(): o for o in options}
    if text not in allowed:
        raise ValueError(f"{name}: {value!r} is not allowed (allowed: {', '.join(options)})")
    return text


def validate_config(values: dict) -> NodeConfig:
    """NodeConfig from raw parameter values; ValueError naming the parameter if one is unusable.

    The gear-set file and the damping values are checked by the loader when the model is
    built (build_analysis), with the loader's own messages.
    """
    # Long on purpose: one check per parameter, in the table's order, each naming its field.
    v = dict(values)
    for member in MEMBERS:
        v[f"{member}_speed_topic"] = str(v[f"{member}_speed_topic"]).strip()
        v[f"{member}_joint"] = str(v[f"{member}_joint"]).strip()
    for name in ("joint_state_topic", "speed_chunk_topic", "array_topic"):
        v[name] = str(v[name]).strip()
    topics = [(f"{m}_speed_topic", v[f"{m}_speed_topic"]) for m in MEMBERS] + [
        (name, v[name]) for name in ("joint_state_topic", "speed_chunk_topic", "array_topic")
    ]
    seen: dict[str, str] = {}
    for name, topic in topics:
        if topic and topic in seen:
            raise ValueError(f"{name}: {topic!r} is also {seen[topic]}: give each input its own topic")
        if topic:
            seen[topic] = name
    if v["joint_state_topic"]:
        joints = [v[f"{m}_joint"] for m in MEMBERS if v[f"{m}_joint"]]
        if not joints:
            raise ValueError("sun_joint, ring_joint, carrier_joint: all empty, but joint_state_topic is set")
        if len(set(joints)) != len(joints):
            raise ValueError(f"sun_joint, ring_joint, carrier_joint: a joint name is given twice ({', '.join(joints)})")
    v["speed_units"] = UNITS[_choice("speed_units", v["speed_units"], tuple(UNITS.values()))]
    v["joint_state_units"] = UNITS[_choice("joint_state_units", v["joint_state_units"], tuple(UNITS.values()))]
    v["array_type"] = _choice("array_type", v["array_type"], ("float64", "float32"))
    v["array_member"] = _choice("array_member", v["array_member"], MEMBERS)
    v["array_rate_hz"] = _finite("array_rate_hz", v["array_rate_hz"], low=0.0, high=1e7)
    v["array_units"] = UNITS[_choice("array_units", v["array_units"], tuple(UNITS.values()))]
    v["speed_qos_reliability"] = _choice("speed_qos_reliability", v["speed_qos_reliability"], RELIABILITIES)
    if not 1 <= int(v["speed_queue_depth"]) <= 100000:
        raise ValueError(f"speed_queue_depth: {v['speed_queue_depth']} is out of range (allowed: 1 to 100000)")
    v["speed_queue_depth"] = int(v["speed_queue_depth"])
    v["speed_batch_window_ms"] = _finite("speed_batch_window_ms", v["speed_batch_window_ms"], low=0.0, high=100.0, low_open=False)
    v["executor"] = _choice("executor", v["executor"], EXECUTORS)
    v["speed_consistency_tolerance"] = _finite("speed_consistency_tolerance", v["speed_consistency_tolerance"], low=0.0, high=1.0)
    v["stale_timeout_s"] = _finite("stale_timeout_s", v["stale_timeout_s"], low=0.0, high=3600.0)
    reversible = []
    for m in v["reversible_members"]:
        text = str(m).strip().lower()
        if text in ("", "none"):
            continue
        if text not in MEMBERS:
            raise ValueError(f"reversible_members: {m!r} is not one of {', '.join(MEMBERS)}")
        reversible.append(text)
    v["reversible_members"] = tuple(sorted(set(reversible), key=MEMBERS.index))
    v["max_speed_rpm"] = _finite("max_speed_rpm", v["max_speed_rpm"], low=0.0)
    v["vibration_channels"] = parse_vibration_channels(v["vibration_channels"], seen)
    v["vibration_period_s"] = _finite("vibration_period_s", v["vibration_period_s"], low=0.01, high=10.0, low_open=False)
    v["order_cuts_rate_hz"] = _finite("order_cuts_rate_hz", v["order_cuts_rate_hz"], low=0.01, high=50.0, low_open=False)
    v["order_block_revolutions"] = _finite(
        "order_block_revolutions", v["order_block_revolutions"], low=0.0, high=1024.0, low_open=False
    )
    v["order_overlap"] = _finite("order_overlap", v["order_overlap"], low=0.0, high=0.95, low_open=False)
    v["order_window"] = str(v["order_window"]).strip()
    try:  # the tracker's own checks, with their messages
        tracking_config(v["order_block_revolutions"], v["order_overlap"], v["order_window"])
    except ValueError as exc:
        raise ValueError(f"order_block_revolutions, order_overlap, order_window: {exc}") from None
    v["grid_min_hz"] = _finite("grid_min_hz", v["grid_min_hz"], low=0.0)
    v["grid_max_hz"] = _finite("grid_max_hz", v["grid_max_hz"], low=0.0, low_open=False)
    if v["grid_max_hz"] and v["grid_max_hz"] <= v["grid_min_hz"]:
        raise ValueError(
            f"grid_max_hz: {v['grid_max_hz']:g} Hz must be 0 (auto) or greater than grid_min_hz {v['grid_min_hz']:g} Hz"
        )
    if not 2 <= int(v["grid_points"]) <= 20000:
        raise ValueError(f"grid_points: {v['grid_points']} is out of range (allowed: 2 to 20000)")
    if int(v["harmonics"]) < 0:
        raise ValueError(f"harmonics: {v['harmonics']} is not allowed: 0 (all in the file) or 1 to L")
    v["stagger_rad"] = _finite("stagger_rad", v["stagger_rad"])
    v["damping_model"] = _choice("damping_model", v["damping_model"], DAMPING_MODELS)
    # the loader's ranges (gearset.parse_damping), checked whether or not the model in use needs them
    ratio = _finite("modal_damping_ratio", v["modal_damping_ratio"])
    if not 0.0 < ratio < 1.0:
        raise ValueError(f"modal_damping_ratio: {ratio:g} is not allowed: a damping ratio between 0 and 1 (e.g. 0.02)")
    v["modal_damping_ratio"] = ratio
    v["stiffness_damping_s"] = _finite("stiffness_damping_s", v["stiffness_damping_s"], low=0.0, high=1.0, low_open=False)
    v["mass_damping_per_s"] = _finite("mass_damping_per_s", v["mass_damping_per_s"], low=0.0, high=1e6, low_open=False)
    if v["damping_model"] == "proportional" and v["stiffness_damping_s"] == 0.0 and v["mass_damping_per_s"] == 0.0:
        raise ValueError('stiffness_damping_s, mass_damping_per_s: damping_model "proportional" needs one of them > 0')
    v["warn_margin_percent"] = _finite("warn_margin_percent", v["warn_margin_percent"])
    v["error_margin_percent"] = _finite("error_margin_percent", v["error_margin_percent"])
    MarginBands(v["warn_margin_percent"], v["error_margin_percent"])  # ValueError with both values
    v["max_mode_frequency_hz"] = _finite("max_mode_frequency_hz", v["max_mode_frequency_hz"], low=0.0)
    v["rerun_mode"] = _choice("rerun_mode", v["rerun_mode"], RERUN_MODES)
    v["gearset_file"] = str(v["gearset_file"]).strip()
    return NodeConfig(**{k: v[k] for k in NodeConfig.__dataclass_fields__})


VIBRATION_MESSAGE_TYPES = ("vibration_chunk", "float32_array", "float64_array")


@dataclass(frozen=True)
class VibrationTopic:
    """One entry of the vibration_channels parameter: a topic and the channel it carries."""

    topic: str
    channel: ChannelConfig
    message_type: str  # one of VIBRATION_MESSAGE_TYPES

    @property
    def entry(self) -> str:
        c = self.channel
        return f"{self.topic},{c.name},{c.unit},{math.degrees(c.angle_rad):g},{c.sample_rate_hz:g},{self.message_type}"


def parse_vibration_channels(entries, topics_taken: dict | None = None) -> tuple:
    """VibrationTopics from the vibration_channels entries ("topic,channel,unit,angle_deg,sample_rate_hz[,type]");
    ValueError naming the entry, the field and what is allowed. Blank entries are skipped."""
    out: list[VibrationTopic] = []
    taken = dict(topics_taken or {})
    form = '"topic,channel,unit,angle_deg,sample_rate_hz[,message_type]"'
    for i, raw in enumerate(entries):
        text = str(raw).strip()
        if not text:
            continue
        where = f"vibration_channels[{i}] {text!r}"
        fields = [f.strip() for f in text.split(",")]
        if len(fields) not in (5, 6) or not fields[0]:
            raise ValueError(f"{where}: {len(fields)} fields (allowed: {form})")
        topic, name, unit, angle, rate = fields[:5]
        message_type = _choice(
            f"{where} message_type", fields[5] if len(fields) == 6 else "vibration_chunk", VIBRATION_MESSAGE_TYPES
        )
        numbers = {}
        for field_name, value in (("angle_deg", angle), ("sample_rate_hz", rate)):
            try:
                numbers[field_name] = float(value)
            except ValueError:
                raise ValueError(f"{where} {field_name}: {value!r} is not a number") from None
        if not -360.0 <= numbers["angle_deg"] <= 360.0:
            raise ValueError(f"{where} angle_deg: {numbers['angle_deg']:g} is out of range (allowed: -360 to 360)")
        try:
            channel = ChannelConfig(name, unit, numbers["sample_rate_hz"], angle_rad=math.radians(numbers["angle_deg"]))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        if topic in taken:
            raise ValueError(f"{where}: topic {topic!r} is also {taken[topic]}: give each input its own topic")
        taken[topic] = f"vibration_channels[{i}]"
        if any(t.channel.name == name for t in out):
            raise ValueError(f"{where}: channel name {name!r} is given twice")
        out.append(VibrationTopic(topic, channel, message_type))
    return tuple(out)


def tracking_config(block_revolutions: float, overlap: float, window: str) -> OrderTrackingConfig:
    """The order tracking the node's order_* parameters ask for (ValueError from its checks)."""
    return OrderTrackingConfig(block_revolutions=block_revolutions, overlap=overlap, window=window)


def file_defaults(path: str) -> tuple[float, dict]:
    """The gear-set file's stagger and damping values: the defaults of those parameters."""
    gs = load_gearset(path or None)
    d = gs.damping
    damping = {
        "modal_damping_ratio": d.modal_ratio if d.model == "modal" else 0.02,
        "stiffness_damping_s": d.stiffness_coefficient if d.model == "proportional" else 0.0,
        "mass_damping_per_s": d.mass_coefficient if d.model == "proportional" else 0.0,
    }
    return float(gs.excitation.stagger), damping


def default_values(gearset_file: str = "") -> dict:
    """Every parameter's default, with the stagger and damping of this gear-set file."""
    stagger, damping = file_defaults(gearset_file)
    values = {s.name: s.default for s in parameter_specs(stagger, damping)}
    values["gearset_file"] = gearset_file
    return values
