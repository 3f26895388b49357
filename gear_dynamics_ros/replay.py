"""`gear-dynamics replay BAG`: resonance analysis of a recorded run, with no ROS installed.

    gear-dynamics replay BAG [--speed-topic T] [--field PATH] [--member sun|ring|carrier]
                             [--units rpm|rad/s|Hz] [--config GEARSET.yaml] [--output DIR]
                             [--vibration TOPIC,CHANNEL,UNIT,ANGLE_DEG,RATE[,TYPE]]...
                             [--scheduler ADDRESS | --workers N | --serial]

BAG is a rosbag2 folder (``metadata.yaml`` and its ``.mcap`` or ``.db3`` files, from
``ros2 bag record``), a folder of such files without metadata, or one ``.mcap`` or ``.db3``
file. The speed may come from any message type with a numeric field (``data``,
``velocity[2]``, ``velocity[name=sun_joint]``, ``request[0].float64_value``, ...).
The command's options and the command itself are in ``replay_command`` (which starts the
.rrd's rerun worker and the Campbell PNG's drawing process before this module is imported).

Which model: a bag the gear_dynamics node recorded carries the gear-set file, its hash and
the node's resolved parameters in its ``gear_dynamics`` metadata record; the replay rebuilds
exactly that model (monitor.analysis.build_analysis) and judges every sample with the node's own checks
(monitor.speed_checks.value_reject_reasons), so its statuses equal the live ones. ``--config`` replaces the
gear set, with that file's own stagger, damping and harmonics (the recorded margins, grid
and sample checks still apply); a bag from elsewhere with no --config uses the built-in
paper example and node defaults, and says so.

Time order: samples are analysed in the order of their time (header stamp, else receive
time), sorted stably; a bag whose samples are out of that order (split files that overlap,
a block written late) is sorted, and the report and summary.json say how many samples were
out of order and by how much. A bag in order is analysed as recorded, sample for sample.

Outputs in --output (default: ``<bag>-replay/``):
  timeline.csv, timeline.json   stamp [ns] and time [s], speed, mesh frequency, nearest excited
                                mode, harmonic, margin, level, predicted mesh force; one row per
                                accepted sample, or per --timeline-period seconds (the sample
                                nearest a resonance in each period)
  bands.json                    time and excitation cycles within each margin band of each mode
  summary.json                  counts (accepted, rejected by reason), time order, damage, model, inputs
  replay.mcap, metadata.yaml    the statuses as gear_dynamics_msgs/ResonanceStatus, decimated
                                like the timeline, plus the metadata: a rosbag2 bag
  replay.rrd                    the rerun recording (model, spectra, Campbell, timeline)
  campbell.png                  Campbell diagram with the recorded operating path

With vibration topics (the recorded vibration_channels, or --vibration; replay_vibration):
  identification.json           measured against predicted per channel: predicted and observed
                                frequency, error %, observed ζ, harmonic, mode type, confidence;
                                unexpected resonances (with the evidence) and pairs not observed
  order_cuts_<channel>.csv/.json  amplitude and noise floor of each mesh harmonic against mesh frequency
  waterfall_<channel>.png       the measured waterfall with the predicted Campbell lines
  summary.json "vibration"      per channel: the table, the chunk losses by reason, the order tracking
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import math
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .model.kinematics import MEMBERS, UNIT_TO_RAD_S, mesh_frequency_hz
from .monitor.analysis import build_analysis
from .monitor.config import NodeConfig, default_values, validate_config
from .monitor.speed_checks import value_reject_reasons
from .recording.bag_reader import BagError, FieldSeries, overview, read_field
from .recording.writer_stats import LogTimes

log = logging.getLogger(__name__)

#: longest wait for the drawing process's Campbell PNG (it is drawn here after that)
PNG_TIMEOUT_S = 120.0

#: node parameters that come from the gear-set file when the replay is given --config
_FILE_MODEL_PARAMETERS = (
    "stagger_rad",
    "damping_model",
    "modal_damping_ratio",
    "stiffness_damping_s",
    "mass_damping_per_s",
    "harmonics",
)


@dataclass
class TimeOrder:
    """How the samples' times were ordered as read, and what the replay did about it."""

    out_of_order: int = 0  # samples earlier than a sample read before them
    largest_step_back_ns: int = 0
    sorted: bool = False

    def as_dict(self) -> dict:
        return {
            "samples_out_of_order": self.out_of_order,
            "largest_step_back_s": self.largest_step_back_ns * 1e-9,
            "analysed": "sorted by sample time (stable)" if self.sorted else "as recorded (already in time order)",
        }


@dataclass
class ReplayResult:
    """Everything the replay computed, one entry per speed message where arrays."""

    series: FieldSeries
    config: NodeConfig
    analysis: object  # monitor.analysis.Analysis
    member: str
    units: str
    rad_s: np.ndarray
    reasons: np.ndarray  # '' = accepted
    time_s: np.ndarray
    evaluation: object  # resonance.Evaluation of the accepted samples
    model_source: str
    notes: list[str] = field(default_factory=list)
    time_order: TimeOrder = field(default_factory=TimeOrder)
    timings_s: dict[str, float] = field(default_factory=dict)  # wall time of reading, model, analysis, each output
    cpu_s: dict[str, float] = field(default_factory=dict)  # the same in CPU time of this process
    vibration: list = field(default_factory=list)  # replay_vibration.ChannelResult per vibration channel
    #: replay(listen_later=True): the channels' tasks, still running (write_outputs takes their results)
    listening: object | None = None

    @property
    def accepted(self) -> np.ndarray:
        return self.reasons == ""

    def statuses(self) -> list[dict]:
        """The accepted samples as the node's ResonanceStatus fields (one dict each)."""
        monitor = self.analysis.monitor
        ev = self.evaluation
        speeds = self.speeds()
        out = []
        for i in range(ev.mesh_frequency_hz.size):
            d = monitor.describe(ev, i)
            d.update({f"{m}_speed_rad_s": float(speeds[m][i]) for m in MEMBERS})
            d["time_s"] = float(self.time_s[self.accepted][i])
            out.append(d)
        return out

    def speeds(self) -> dict:
        model = self.analysis.model
        return model.speeds(self.member, self.rad_s[self.accepted])


def _progress(mode: str):
    if mode == "off" or (mode == "auto" and not sys.stderr.isatty()):
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=1, unit="B", unit_scale=True, desc="reading bag", file=sys.stderr)

    def update(done, total):
        if bar.total != total:
            bar.total = total
        bar.n = done
        bar.refresh()

    return update, bar.close


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------


def _recorded_parameters(series: FieldSeries) -> dict | None:
    meta = series.metadata.get("gear_dynamics")
    if not meta or "parameters" not in meta:
        return None
    try:
        params = json.loads(meta["parameters"])
    except json.JSONDecodeError:
        return None
    return params if isinstance(params, dict) else None


def _choose_topic(series: FieldSeries, params: dict | None, topic: str | None, field_path: str | None):
    """(topic, field, member) from the arguments, the recorded node parameters, or the bag."""
    if topic:
        member = None
        if params:
            for m in MEMBERS:
                name = str(params.get(f"{m}_speed_topic") or "").strip("/")
                if name and (topic.strip("/") == name or topic.endswith("/" + name)):
                    member = m
        return topic, field_path, member
    if params:
        for m in MEMBERS:
            name = str(params.get(f"{m}_speed_topic") or "").strip("/")
            for t in series.topics:
                # the node may have run in a namespace: "sun_speed" was recorded as "/ns/sun_speed"
                if name and (t.strip("/") == name or t.endswith("/" + name)):
                    return t, field_path or "data", m
    floats = [t for t, info in series.topics.items() if info.type == "std_msgs/msg/Float64"]
    if len(floats) == 1:
        return floats[0], field_path or "data", None
    listing = ", ".join(f"{t.name} ({t.type}, {t.count} messages)" for t in series.topics.values()) or "none"
    raise BagError(f"which topic carries the speed? give --speed-topic; the bag has: {listing}")


def put_in_time_order(series: FieldSeries) -> TimeOrder:
    """Sort the series by sample time (stable) if it is out of order; what was found and done."""
    stamps = series.stamp_ns
    if stamps.size < 2 or bool(np.all(stamps[1:] >= stamps[:-1])):  # the usual case, in one pass
        return TimeOrder()
    times = LogTimes()
    times.add_many(stamps)
    order = TimeOrder(times.out_of_order, times.largest_step_back_ns)
    if order.out_of_order:
        index = np.argsort(series.stamp_ns, kind="stable")
        series.stamp_ns = series.stamp_ns[index]
        series.log_time_ns = series.log_time_ns[index]
        series.values = series.values[index]
        order.sorted = True
    return order


def _reading_notes(series: FieldSeries, order: TimeOrder) -> list[str]:
    notes = []
    if series.damage:
        notes.append(f"bag damaged: {series.damage}; analysed the {series.values.size} messages before it")
    if series.file_order:
        notes.append(series.file_order)
    if series.missing:
        notes.append(f"{series.missing} messages of {series.topic} have no '{series.field}' and were skipped")
    if series.type_origin and series.type_origin != "the bag":
        notes.append(f"{series.msg_type}: the bag holds no message definition; decoded with {series.type_origin}")
    if order.sorted:
        notes.append(
            f"{order.out_of_order} of {series.values.size} samples were out of time order (up to"
            f" {order.largest_step_back_ns * 1e-6:.3f} ms before a sample read earlier): analysed sorted by sample time"
        )
    return notes


# --------------------------------------------------------------------------------------
# The model and the analysis
# --------------------------------------------------------------------------------------


def _build_model(series: FieldSeries, params: dict | None, config: str | None):
    """(NodeConfig, Analysis, where the model comes from): the recorded one, --config, or the built-in example."""
    source = "built-in example (the bag records no gear_dynamics parameters)"
    gearset_file = ""
    tmp = None
    meta = series.metadata.get("gear_dynamics", {})
    if config:
        gearset_file, source = str(config), f"--config {config}"
    elif params and "gearset_text" in meta:
        tmp = tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False, encoding="utf-8")
        tmp.write(meta["gearset_text"])
        tmp.close()
        gearset_file = tmp.name
        source = f"gear set recorded in the bag ({meta.get('gearset_path', '?')}, sha256 {meta.get('gearset_sha256', '?')[:12]})"
    try:
        values = default_values(gearset_file)
        if params:
            # with --config, the new file's own stagger, damping and harmonics apply
            # vibration_channels: recorded as dicts, read by replay_vibration
            skip = {"gearset_file", "vibration_channels"} | (set(_FILE_MODEL_PARAMETERS) if config else set())
            values.update({k: v for k, v in params.items() if k in values and k not in skip})
        values["gearset_file"] = gearset_file
        cfg = validate_config(values)
        return cfg, build_analysis(cfg), source
    finally:
        if tmp is not None:
            Path(tmp.name).unlink(missing_ok=True)


def _speed_units(series: FieldSeries, params: dict | None, units: str | None) -> str:
    if units is not None:
        return units
    joint_state = series.msg_type == "sensor_msgs/msg/JointState"
    if params:
        return str(params.get("joint_state_units" if joint_state else "speed_units", "rpm"))
    return "rad/s" if joint_state else "rpm"


def replay(
    bag: str | Path,
    speed_topic: str | None = None,
    field_path: str | None = None,
    member: str | None = None,
    units: str | None = None,
    config: str | None = None,
    progress=None,
    vibration: list[str] | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    serial: bool = False,
    listen_later: bool = False,
) -> ReplayResult:
    """Read the bag, rebuild the model, judge and evaluate every speed sample in time order;
    listen to the vibration channels (``vibration`` entries, else the recorded ones) on Dask
    (``scheduler``, or a LocalCluster of ``workers``), or in this process (``serial``).

    ``listen_later``: return as soon as the channels' tasks are submitted, their results not
    yet there (``result.listening``): write_outputs writes the speed's outputs while they run,
    and each channel's as it returns (docs/performance.md §12)."""
    from .replay_vibration import Listening, vibration_tasks

    clock = [(time.perf_counter(), time.process_time())]
    summary = overview(bag)
    params = _recorded_parameters(summary)
    topic, field_path, recorded_member = _choose_topic(summary, params, speed_topic, field_path)
    tasks = vibration_tasks(str(bag), summary.topics, params, vibration)  # a channel not in the bag: before any work
    # the cluster starts (on a thread) while the speed is read and analysed
    listening = Listening(tasks, scheduler, workers, serial) if tasks else None
    try:
        result = _replay_speed(bag, summary, params, topic, field_path, recorded_member, member, units, config, progress, clock)
        if listening is not None:
            listening.start(_tacho(result, params))
            if listen_later:
                result.listening = listening
                return result
            with _timed(result, "listening"):
                result.vibration = listening.results()
            _note_damage(result)
    except BaseException:
        if listening is not None:
            listening.close()
        raise
    if listening is not None:
        listening.close()
    return result


def _replay_speed(bag, summary, params, topic, field_path, recorded_member, member, units, config, progress, clock):
    """replay()'s speed part: read, order, model, judge and evaluate every sample."""
    series = read_field(bag, topic, field_path or "data", progress=progress)
    series.metadata = summary.metadata | series.metadata
    order = put_in_time_order(series)
    notes = _reading_notes(series, order)
    clock.append((time.perf_counter(), time.process_time()))

    cfg, analysis, source = _build_model(series, params, config)
    recorded_hash = series.metadata.get("gear_dynamics", {}).get("gearset_sha256")
    if recorded_hash and not config and recorded_hash != analysis.gearset.sha256:
        notes.append(f"gear-set hash {analysis.gearset.sha256[:12]} differs from the recorded {recorded_hash[:12]}")
    clock.append((time.perf_counter(), time.process_time()))

    member = member or recorded_member or analysis.model.input_member()
    units = _speed_units(series, params, units)
    rad_s = series.values * UNIT_TO_RAD_S[units.lower()]
    reasons = value_reject_reasons(cfg, analysis.model, member, rad_s)
    t = series.stamp_ns.astype(float) * 1e-9
    ok = reasons == ""
    speeds = analysis.model.speeds(member, rad_s[ok])
    f_m = mesh_frequency_hz(analysis.gearset.sun_teeth, speeds["sun"], speeds["carrier"])
    evaluation = analysis.monitor.evaluate(f_m)
    analysis.occupancy.add(t[ok], evaluation)
    clock.append((time.perf_counter(), time.process_time()))
    result = ReplayResult(series, cfg, analysis, member, units, rad_s, reasons, t, evaluation, source, notes, order)
    for name, (a, b) in zip(("reading", "model", "analysis"), zip(clock[:-1], clock[1:], strict=True), strict=True):
        result.timings_s[name], result.cpu_s[name] = b[0] - a[0], b[1] - a[1]
    return result


def _tacho(result: ReplayResult, params: dict | None):
    """What the vibration channels are listened against: the accepted speed samples, times after the first sample."""
    from .replay_vibration import Tacho, tracking_from

    ok = result.accepted
    stamps = result.series.stamp_ns
    origin = int(stamps[0]) if stamps.size else 0
    return Tacho(
        model=result.analysis.model,
        member=result.member,
        tracking=tracking_from(params, default_values()),
        origin_ns=origin,
        times_s=(stamps[ok] - origin) * 1e-9,
        speed_rad_s=result.rad_s[ok],
    )


def _note_damage(result: ReplayResult) -> None:
    for ch in result.vibration:
        if ch.damage:
            result.notes.append(f"vibration channel {ch.channel}: {ch.damage}; analysed the chunks before it")


# --------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------


def decimate(time_s: np.ndarray, margin: np.ndarray, period: float) -> np.ndarray:
    """Indices keeping, in each period, the sample nearest a resonance (smallest |margin|; the
    first of equals). Times in order (as the replay has them): O(n) with reductions per period;
    otherwise a sort."""
    if period <= 0 or time_s.size == 0:
        return np.arange(time_s.size)
    bins = np.floor((time_s - time_s[0]) / period).astype(np.int64)
    distance = np.abs(margin)
    if bins.size > 1 and np.any(bins[1:] < bins[:-1]):
        order = np.lexsort((distance, bins))
        first = np.ones(order.size, dtype=bool)
        first[1:] = bins[order][1:] != bins[order][:-1]
        return np.sort(order[first])
    starts = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
    period_of = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, bins.size]))
    nearest = np.flatnonzero(distance == np.minimum.reduceat(distance, starts)[period_of])
    return nearest[np.r_[True, period_of[nearest][1:] != period_of[nearest][:-1]]]


@dataclass
class Timeline:
    """The accepted samples kept for the timeline outputs (all, or decimated)."""

    keep: np.ndarray  # indices into the accepted samples
    columns: dict[str, np.ndarray]
    stamp_ns: np.ndarray  # int64, the exact time of each row


#: columns of small whole numbers (their text is looked up, not formatted)
_SMALL_INTEGER_COLUMNS = ("mode", "harmonic", "level", "in_band")


def _texts(values: np.ndarray, template: str) -> list[str]:
    """Each value formatted with ``template``: one ``%`` over the whole column (a C loop)."""
    n = values.size
    return ((template + "\n") * n % tuple(values.tolist())).split("\n")[:n] if n else []


def column_texts(name: str, values: np.ndarray, stamp_ns: np.ndarray) -> list[str]:
    """The timeline's text of one column: times exact, whole numbers as such, values to 9 digits."""
    if name == "stamp_ns":
        return _texts(values, "%d")
    if name == "time_s":  # from the integer stamp: nine decimals, the exact nanoseconds
        seconds, nanoseconds = np.divmod(stamp_ns, 1_000_000_000)
        n = stamp_ns.size
        pairs = np.column_stack((seconds, nanoseconds)).ravel().tolist()
        return ("%d.%09d\n" * n % tuple(pairs)).split("\n")[:n] if n else []
    if name in _SMALL_INTEGER_COLUMNS and values.size and 0 <= values.min() and values.max() < 100_000:
        table = np.array([str(k) for k in range(int(values.max()) + 1)], dtype=object)
        return table[values.astype(np.int64)].tolist()
    return _texts(values, "%d" if np.issubdtype(values.dtype, np.integer) else "%.9g")


def timeline(result: ReplayResult, period: float) -> Timeline:
    ev = result.evaluation
    t = result.time_s[result.accepted]
    keep = decimate(t, ev.margin_percent, period)
    res = result.analysis.monitor.resonances
    idx = ev.resonance_index[keep]
    number = np.array([r.number for r in res])
    frequency = np.array([r.frequency_hz for r in res])
    harmonic = np.array([r.harmonic for r in res])
    stamp_ns = result.series.stamp_ns[result.accepted][keep]
    columns = {
        "time_s": t[keep],
        "speed_rad_s": result.rad_s[result.accepted][keep],
        "mesh_frequency_hz": ev.mesh_frequency_hz[keep],
        "mode": number[idx],
        "mode_frequency_hz": frequency[idx],
        "harmonic": harmonic[idx],
        "margin_percent": ev.margin_percent[keep],
        "margin_to_nominal_percent": ev.margin_to_nominal_percent[keep],
        "in_band": ev.in_band[keep].astype(int),
        "level": ev.level[keep].astype(int),
        "predicted_mesh_force_n": ev.force_n[keep],
    }
    return Timeline(keep, columns, stamp_ns)


def write_timeline(line: Timeline, output: Path) -> dict[str, str]:
    """timeline.csv and timeline.json, the same numbers in both: the exact stamp [ns] first,
    the time in seconds with nine decimals (the exact stamp, every epoch time distinct), whole
    numbers as such, the other values to nine significant digits.

    Each column is formatted once, by one ``%`` over the column, and both files are joined
    from those texts: no write or format call per row.
    """
    columns = {"stamp_ns": line.stamp_ns, **line.columns}
    texts = {k: column_texts(k, v, line.stamp_ns) for k, v in columns.items()}
    n, m = line.stamp_ns.size, len(columns)
    cells: list = [None] * (2 * n * m)  # value, separator, value, separator, ... row-major
    for j, t in enumerate(texts.values()):
        cells[2 * j :: 2 * m] = t
    cells[1::2] = ([","] * (m - 1) + ["\n"]) * n
    csv = output / "timeline.csv"
    csv.write_text(",".join(columns) + "\n" + "".join(cells), encoding="utf-8")
    arrays = {k: ", ".join(t) for k, t in texts.items()}
    if not all(np.isfinite(v).all() for v in columns.values() if np.issubdtype(v.dtype, np.floating)):
        # %g spells them nan, inf, -inf; Python's json (what reads these files back) NaN, Infinity
        arrays = {k: a.replace("-inf", "-Infinity").replace("inf", "Infinity").replace("nan", "NaN") for k, a in arrays.items()}
    js = output / "timeline.json"
    js.write_text("{" + ", ".join(f'"{k}": [{a}]' for k, a in arrays.items()) + "}", encoding="utf-8")
    return {"timeline_csv": str(csv), "timeline_json": str(js)}


def write_bands(result: ReplayResult, output: Path) -> dict[str, str]:
    bands = output / "bands.json"
    doc = {
        "bands": {"warn_percent": result.config.warn_margin_percent, "error_percent": result.config.error_margin_percent},
        "uncertainty_bands_file": result.config.uncertainty_bands_file or None,
        "modes": result.analysis.occupancy.table(),
    }
    bands.write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return {"bands": str(bands)}


def _iso(ns: int) -> str:
    return _dt.datetime.fromtimestamp(ns // 1_000_000_000, _dt.timezone.utc).isoformat().replace("+00:00", f".{ns % 10**9:09d}Z")


def write_summary(result: ReplayResult, output: Path, paths: dict[str, str]) -> dict[str, str]:
    summary = output / "summary.json"
    reasons, counts = np.unique(result.reasons[~result.accepted], return_counts=True)
    stamps = result.series.stamp_ns
    span = {}
    if stamps.size:
        first, last = int(stamps.min()), int(stamps.max())
        span = {"first_stamp_ns": first, "last_stamp_ns": last, "first_stamp": _iso(first), "last_stamp": _iso(last)}
    doc = {
        "bag": result.series.files,
        "topic": result.series.topic,
        "type": result.series.msg_type,
        "field": result.series.field,
        "member": result.member,
        "units": result.units,
        "model": result.model_source,
        "gearset": result.analysis.gearset.name,
        "gearset_sha256": result.analysis.gearset.sha256,
        "messages": int(result.reasons.size),
        "accepted": int(result.accepted.sum()),
        "rejected": {str(r): int(c) for r, c in zip(reasons, counts, strict=True)},
        "without_the_field": result.series.missing,
        **span,
        "time_order": result.time_order.as_dict(),
        "damage": result.series.damage,
        "notes": result.notes,
        "outputs": paths,
    }
    if result.vibration:
        from .replay_vibration import summary_section

        doc["vibration"] = summary_section(result.vibration, result.member, result.series.stamp_ns)
    summary.write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return {"summary": str(summary)}


def campbell_figure(result: ReplayResult) -> dict:
    """The Campbell PNG's data, for viz.plotting.campbell_png: the excited modes' lines and the
    recorded operating path (thinned to at most ~20,000 points), as plain data (viz.png_process sends it to its child)."""
    from .viz.plotting import CampbellLines

    model = result.analysis.model
    member = model.input_member()
    speeds = result.speeds()
    path_rpm = np.abs(speeds[member]) * 60 / (2 * math.pi)
    f_m = result.evaluation.mesh_frequency_hz
    top_rpm = max(float(path_rpm.max()) * 1.1 if path_rpm.size else 0.0, 1.0)
    per_rpm = float(model.mesh_frequency_hz(member, 2 * math.pi / 60))
    campbell = model.run_campbell(speed_rpm=np.linspace(0.0, top_rpm, 200), member=member, stagger=result.config.stagger_rad)
    if f_m.size > 20000:
        step = f_m.size // 20000
        path_rpm, f_m = path_rpm[::step], f_m[::step]
    return {
        "campbell": CampbellLines.of(campbell, result.analysis.monitor.resonances),
        "path_rpm": path_rpm,
        "path_hz": f_m,
        "ylim": (0, max(per_rpm * top_rpm * result.analysis.gearset.excitation.harmonics, 1.0)),
    }


def _campbell_png(result: ReplayResult, path: Path) -> None:
    from .viz.plotting import campbell_png

    campbell_png(path, **campbell_figure(result))


def status_columns(result: ReplayResult, line: Timeline) -> dict:
    """The ResonanceStatus fields of the timeline's rows, as columns (recording.cdr_encode)."""
    res = result.analysis.monitor.resonances
    ev = result.evaluation
    j = line.keep
    r = ev.resonance_index[j]
    types = sorted({x.type for x in res})
    speeds = result.speeds()
    stamp = line.stamp_ns
    return {
        "header.stamp.sec": stamp // 1_000_000_000,
        "header.stamp.nanosec": stamp % 1_000_000_000,
        "sun_speed_rad_s": speeds["sun"][j],
        "ring_speed_rad_s": speeds["ring"][j],
        "carrier_speed_rad_s": speeds["carrier"][j],
        "measured_members": [result.member],
        "mesh_frequency_hz": ev.mesh_frequency_hz[j],
        "mode_index": np.array([x.number for x in res])[r],
        "mode_frequency_hz": np.array([x.frequency_hz for x in res])[r],
        "mode_type": (np.array([types.index(x.type) for x in res])[r], types),
        "harmonic": np.array([x.harmonic for x in res])[r],
        "margin_percent": ev.margin_percent[j],
        "margin_to_nominal_percent": ev.margin_to_nominal_percent[j],
        "in_band": ev.in_band[j],
        "predicted_mesh_force_n": ev.force_n[j],
        "predicted_mesh": (ev.mesh_index[j], list(result.analysis.monitor.mesh_names)),
        "level": ev.level[j],
    }


def _write_mcap(result: ReplayResult, line: Timeline, path: Path) -> None:
    """replay.mcap (and metadata.yaml): the timeline's statuses, serialised in bulk."""
    from .recording.cdr_encode import ColumnEncoder
    from .recording.mcap_log import Rosbag2McapWriter
    from .recording.rosbags_types import PACKAGE, definition, message_store

    msg_type = f"{PACKAGE}/msg/ResonanceStatus"
    payloads = ColumnEncoder(message_store(), msg_type).encode(status_columns(result, line), line.keep.size)
    writer = Rosbag2McapWriter(str(path))
    try:
        writer.add_topic("/resonance_status", msg_type, None, definition=definition(msg_type))
        meta = dict(result.series.metadata.get("gear_dynamics", {}))
        meta.update({"replayed_from": ",".join(result.series.files), "model": result.model_source})
        writer.add_metadata("gear_dynamics", {k: str(v) for k, v in meta.items()})
        writer.write_many("/resonance_status", payloads, line.stamp_ns)
    finally:
        writer.close()
    if not writer.healthy:
        raise OSError(writer.error)


def rrd_stream(path: Path):
    """The stream _write_rrd writes with. Made before the analysis, it hides the worker's
    start (importing rerun: ~2 s) behind it; its queue takes a whole replay at once."""
    from .viz.rerun_stream import replay_recording

    return replay_recording(path)


def _write_rrd(result: ReplayResult, line: Timeline, path: Path, timeout_s: float = 600.0, stream=None) -> str:
    """The timeline as a rerun recording: the model, then every row in one bulk call.

    The rerun worker writes it straight to the file, in chunks of a few thousand rows, with
    rerun's footer (a recording this size keeps its index small); ``timeout_s`` only bounds
    a worker that hangs. ``stream``: one from :func:`rrd_stream`, started earlier, maybe
    writing under another name (the command's ``replay.partial.rrd``): what it wrote is moved
    to ``path`` (and ``<stem>.1.rrd``, ... after a worker restart) once it is closed, failed or not."""
    stream, n, accepted = _begin_rrd(result, line, path, stream)
    return _end_rrd(stream, path, n, accepted, _log_vibration(stream, result), timeout_s)


def _begin_rrd(result: ReplayResult, line: Timeline, path: Path, stream=None) -> tuple[object, int, int]:
    """_write_rrd's first part: the model and the timeline's rows queued to the stream (the
    rerun worker writes them meanwhile); returns (stream, rows, rows accepted)."""
    cols = line.columns
    n = int(cols["time_s"].size)
    stream = stream or rrd_stream(path)
    a = result.analysis
    stream.log_model(a.model, a.spectra, a.monitor)
    ev = result.evaluation
    types = np.array([r.type for r in a.monitor.resonances], dtype=object)
    meshes = np.array(a.monitor.mesh_names, dtype=object)
    statuses = {
        "mesh_frequency_hz": cols["mesh_frequency_hz"],
        "margin_percent": cols["margin_percent"],
        "level": cols["level"],
        "predicted_mesh_force_n": cols["predicted_mesh_force_n"],
        "mode_frequency_hz": cols["mode_frequency_hz"],
        "harmonic": cols["harmonic"],
        "mode_index": cols["mode"],
        "mode_type": types[ev.resonance_index[line.keep]] if n else [],
        "predicted_mesh": meshes[ev.mesh_index[line.keep]] if n else [],
    }
    speeds = {m: v[line.keep] for m, v in result.speeds().items()}
    accepted = stream.log_statuses(cols["time_s"], speeds, statuses) if n else 0
    return stream, n, accepted


def _end_rrd(stream, path: Path, n: int, accepted: int, vibration_items: int, timeout_s: float = 600.0) -> str:
    """_write_rrd's last part, after the vibration items were queued: close, move, check."""
    clean = stream.close(timeout=timeout_s)
    _move_rrd(stream, path)
    if stream.problem or accepted != n or stream.logged != n + 1 + vibration_items:
        raise OSError(stream.problem or stream.last_error or f"{stream.logged - 1} of {n} rows written")
    if not clean:
        raise OSError(f"the .rrd was not finished within {timeout_s:g} s ({stream.last_error or 'no error reported'})")
    return str(path)


def _move_rrd(stream, path: Path) -> None:
    """The stream's files (``stream.files``: its path, then one per restarted worker) renamed
    from the stream's stem to ``path``'s (a file still being finished keeps its inode)."""
    source, target = str(Path(stream.path).with_suffix("")), str(Path(path).with_suffix(""))
    if source == target:
        return
    for name in stream.files:
        if name.startswith(source) and Path(name).exists():
            Path(name).replace(target + name[len(source) :])


def _log_vibration(stream, result: ReplayResult) -> int:
    """The vibration channels into the rerun stream; returns the items queued (order cuts,
    waterfalls, the identification), which the stream counts as logged like the rows."""
    if not result.vibration:
        return 0
    from .replay_vibration import log_to_rerun

    return log_to_rerun(stream, result.vibration)


@contextmanager
def _timed(result: ReplayResult, name: str):
    """Wall and CPU time of a part, into result.timings_s and result.cpu_s."""
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        yield
    finally:
        result.timings_s[name] = time.perf_counter() - wall
        result.cpu_s[name] = time.process_time() - cpu


def write_outputs(result: ReplayResult, output: Path, period: float, rrd: bool = True, stream=None, png=None) -> dict[str, str]:
    """Every output into ``output``; each one's time goes to ``result.timings_s``. An output
    that cannot be written (MCAP, .rrd) is reported in the paths and the summary; the rest stands.

    Started before the analysis by the command (replay_command), so that their start-up
    overlaps it: ``stream``, the .rrd's (:func:`rrd_stream`); ``png``, a
    viz.png_process.PngProcess that draws the Campbell PNG while the rest is written (if it
    fails, the PNG is drawn here, as without it).

    With ``result.listening`` (replay(listen_later=True)) the channels' tasks are still
    running: the speed's outputs are written first, then each channel's as its task returns
    (docs/performance.md §12), and the cluster is closed here, whatever happens."""
    try:
        return _write_outputs(result, output, period, rrd, stream, png)
    finally:
        if result.listening is not None:
            result.listening.close()
            result.listening = None


def _write_outputs(result: ReplayResult, output: Path, period: float, rrd: bool, stream, png) -> dict[str, str]:
    # Long on purpose: every output in the order that lets the speed's overlap the listening.
    output.mkdir(parents=True, exist_ok=True)
    with _timed(result, "timeline"):
        line = timeline(result, period)
        paths = write_timeline(line, output)
    with _timed(result, "bands"):
        paths.update(write_bands(result, output))
    with _timed(result, "campbell"):
        if png is not None:
            png.draw("campbell_png", output / "campbell.png", **campbell_figure(result))
        else:
            _campbell_png(result, output / "campbell.png")
        paths["campbell"] = str(output / "campbell.png")
    with _timed(result, "mcap"):
        try:
            _write_mcap(result, line, output / "replay.mcap")
            paths["mcap"] = str(output / "replay.mcap")
        except Exception as exc:  # noqa: BLE001 - an output that cannot be written is reported, the rest stands
            paths["mcap_error"] = f"{type(exc).__name__}: {exc}"
    rrd_state = None
    if rrd:
        with _timed(result, "rrd"):
            try:
                rrd_state = _begin_rrd(result, line, output / "replay.rrd", stream=stream)
            except Exception as exc:  # noqa: BLE001
                paths["rrd_error"] = f"{type(exc).__name__}: {exc}"
    vibration_items = 0
    if result.listening is not None or result.vibration:
        from .replay_vibration import log_channel_to_rerun, write_channel_outputs, write_identification

        listening, result.timings_s["vibration_outputs"] = result.listening, 0.0
        if listening is not None:
            result.vibration = []
        arrived = listening.completed() if listening is not None else iter(result.vibration)
        waited = time.perf_counter()
        for channel in arrived:  # each channel's outputs as its task returns
            start = time.perf_counter()
            result.timings_s["listening_wait"] = result.timings_s.get("listening_wait", 0.0) + start - waited
            paths.update(write_channel_outputs(channel, output))
            if rrd_state is not None:
                vibration_items += _logged(paths, lambda channel=channel: log_channel_to_rerun(rrd_state[0], channel))
            waited = time.perf_counter()
            result.timings_s["vibration_outputs"] += waited - start
        if listening is not None:
            result.timings_s["listening"] = listening.wall_s
            result.vibration = listening.results()  # in task order
            listening.close()
            result.listening = None
            _note_damage(result)
        tail = time.perf_counter()
        with _timed(result, "identification"):
            paths.update(write_identification(result.vibration, output))
    if rrd_state is not None:
        with _timed(result, "rrd_close"):
            try:
                if result.vibration:
                    from .replay_vibration import log_identification_to_rerun

                    vibration_items += log_identification_to_rerun(rrd_state[0], result.vibration)
                paths["rrd"] = _end_rrd(rrd_state[0], output / "replay.rrd", rrd_state[1], rrd_state[2], vibration_items)
            except Exception as exc:  # noqa: BLE001
                paths.setdefault("rrd_error", f"{type(exc).__name__}: {exc}")  # the first error, if logging failed
    if png is not None:
        with _timed(result, "campbell_wait"):
            if not png.wait(timeout=PNG_TIMEOUT_S):
                log.warning("campbell.png: %s; drawing it in this process", png.problem)
                _campbell_png(result, output / "campbell.png")
    if result.vibration:
        result.timings_s["after_listening"] = time.perf_counter() - tail  # the outputs not overlapped
    with _timed(result, "summary"):
        paths.update(write_summary(result, output, paths))
    return paths


def _logged(paths: dict, log_items) -> int:
    """log_items() (items queued to the .rrd's stream), or 0 with the error in paths["rrd_error"]."""
    try:
        return log_items()
    except Exception as exc:  # noqa: BLE001 - the .rrd is reported as failed, the other outputs stand
        paths.setdefault("rrd_error", f"{type(exc).__name__}: {exc}")
        return 0


def _print_report(result: ReplayResult, paths: dict[str, str], seconds: float) -> None:
    n = result.reasons.size
    s = result.series
    print(
        f"replayed {n} speed messages of {s.topic} ({s.msg_type}, {s.field}, {result.member}, {result.units})"
        f" in {seconds:.1f} s; model: {result.model_source}"
    )
    print(f"accepted {int(result.accepted.sum())}, rejected {n - int(result.accepted.sum())}")
    for note in result.notes:
        print(f"note: {note}")
    rows = result.analysis.occupancy.table()
    if rows:
        print(f"{'mode':>4} {'freq [Hz]':>10} {'l':>2} {'s in error band':>16} {'s in warn band':>15} {'cycles (warn)':>14}")
        for r in rows:
            print(
                f"{r['mode']:>4} {r['frequency_hz']:>10.1f} {r['harmonic']:>2} {r['seconds_within_error_band']:>16.3f} "
                f"{r['seconds_within_warning_band']:>15.3f} {r['cycles_within_warning_band']:>14.0f}"
            )
    if result.vibration:
        from .replay_vibration import report_lines

        for line in report_lines(result.vibration):
            print(line)
    for key, value in paths.items():
        print(f"{key}: {value}")
