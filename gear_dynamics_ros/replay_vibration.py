"""The replay listens: a bag's vibration topics against the model (issue 12, item 6).

Which channels: the ``--vibration`` entries (``TOPIC,CHANNEL,UNIT,ANGLE_DEG,RATE[,TYPE]``,
repeatable, parsed by the node's own ``monitor.config.parse_vibration_channels``) or, without
them, the node's ``vibration_channels`` recorded in the bag; the order tracking from the
recorded ``order_block_revolutions``, ``order_overlap`` and ``order_window`` (node defaults
for a bag from elsewhere). A channel whose topic is not in the bag, or is of another message
type than its entry says, is an error before any reading.

The tacho is the speed topic the replay analyses: its accepted samples, of the measured
member, times relative to one run origin (the first speed sample; docs/listening.md).

Channels are independent: each is one task (:func:`listen_to_channel`: read the topic's
chunks in bulk with ``recording.chunk_reader``, feed them to a one-channel
``VibrationListener`` as the node would get them, identify), run on Dask distributed
(``gear_dynamics_ros.cluster``: a LocalCluster of one single-threaded worker process per
core, or ``--scheduler``), or in this process with ``--serial``. The same code runs in both,
on one BLAS thread: the results are equal, bit for bit (test_replay_vibration).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .model.gearset_model import GearSetModel
from .monitor.config import VibrationTopic, parse_vibration_channels, tracking_config
from .monitor.identify import CutCurves, MatchReport
from .monitor.listening import VibrationListener, _plain
from .monitor.orders import OrderTrackingConfig
from .monitor.vibration import ChannelConfig
from .recording.bag_reader import BagError
from .recording.chunk_reader import read_chunks

#: vibration_channels message_type -> the ROS message type of the topic
MESSAGE_TYPES = {
    "vibration_chunk": "gear_dynamics_msgs/msg/VibrationChunk",
    "float32_array": "std_msgs/msg/Float32MultiArray",
    "float64_array": "std_msgs/msg/Float64MultiArray",
}
#: the listener's process() every so many seconds of signal (the frames and blocks do not depend on it)
PROCESS_EVERY_S = 10.0


@dataclass(frozen=True)
class ChannelTask:
    """One channel to analyse: the bag, the topic as the bag names it, and its entry."""

    bag: str
    topic: str
    entry: VibrationTopic


@dataclass
class Tacho:
    """What every channel's task shares: the model, the member and its accepted speed samples."""

    model: GearSetModel
    member: str
    tracking: OrderTrackingConfig
    origin_ns: int  # the run origin: times are seconds after it
    times_s: np.ndarray
    speed_rad_s: np.ndarray


@dataclass
class ChannelResult:
    """One channel's results (plain arrays and dicts: they come back from a worker)."""

    channel: str
    topic: str
    msg_type: str
    si_unit: str
    summary: dict  # VibrationListener.summary() of the channel: sensor, order tracking, diagnostics, table
    report: MatchReport
    curves: CutCurves
    waterfall: tuple  # (mesh frequency rows [Hz], frequency columns [Hz], amplitude (rows, columns))
    pairs: list[dict]  # the model's (mode, harmonic) pairs at this sensor: the Campbell lines
    chunks: int
    damage: str | None
    timings_s: dict = field(default_factory=dict)  # wall seconds of reading and analysis in the task
    cpu_s: dict = field(default_factory=dict)


# --------------------------------------------------------------------------------------
# Which channels
# --------------------------------------------------------------------------------------


def _recorded_entries(params: dict | None) -> tuple[VibrationTopic, ...]:
    """The node's vibration_channels as recorded: entries (text) or VibrationTopics as dicts."""
    recorded = (params or {}).get("vibration_channels") or []
    if isinstance(recorded, str):
        recorded = [recorded]
    out = []
    texts = [e for e in recorded if isinstance(e, str)]
    if texts:
        out.extend(parse_vibration_channels(texts))
    for e in recorded:
        if isinstance(e, dict) and isinstance(e.get("channel"), dict):
            try:
                out.append(VibrationTopic(str(e["topic"]), ChannelConfig(**e["channel"]), str(e.get("message_type", ""))))
            except (TypeError, ValueError, KeyError) as exc:
                raise BagError(f"the recorded vibration_channels entry {e!r} cannot be used: {exc}") from None
    return tuple(out)


def _in_bag(topic: str, topics: dict) -> str | None:
    """The bag's name of ``topic`` (the node may have run in a namespace: "vib" recorded as "/ns/vib")."""
    name = topic.strip("/")
    for t in topics:
        if t.strip("/") == name:
            return t
    return next((t for t in topics if t.endswith("/" + name)), None)


def vibration_tasks(bag: str, topics: dict, params: dict | None, entries: list[str] | None) -> list[ChannelTask]:
    """The channels to analyse: from ``entries`` (--vibration) or the recorded node parameters.
    BagError (one line, naming the entry and the topic) if a topic is not in the bag or of another type."""
    if entries:
        try:
            chosen = parse_vibration_channels(entries)
        except ValueError as exc:
            raise BagError(f"--vibration: {exc}".replace("vibration_channels[", "entry [")) from None
        where = "--vibration"
    else:
        chosen = _recorded_entries(params)
        where = "the recorded vibration_channels"
    tasks = []
    listing = ", ".join(f"{t} ({info.type})" for t, info in topics.items()) or "none"
    for vt in chosen:
        name = _in_bag(vt.topic, topics)
        if name is None:
            raise BagError(
                f"vibration channel '{vt.channel.name}' ({where}): topic '{vt.topic}' is not in the bag; topics: {listing}"
            )
        wanted = MESSAGE_TYPES.get(vt.message_type, "")
        if topics[name].type != wanted:
            raise BagError(
                f"vibration channel '{vt.channel.name}' ({where}): topic '{name}' is {topics[name].type}, not {wanted}"
                f" (message_type {vt.message_type}; allowed: {', '.join(f'{k} = {v}' for k, v in MESSAGE_TYPES.items())})"
            )
        tasks.append(ChannelTask(str(bag), name, vt))
    return tasks


def tracking_from(params: dict | None, defaults: dict) -> OrderTrackingConfig:
    """The order tracking of the recorded order_* parameters (node defaults where absent)."""
    values = {k: (params or {}).get(k, defaults[k]) for k in ("order_block_revolutions", "order_overlap", "order_window")}
    try:
        return tracking_config(
            float(values["order_block_revolutions"]), float(values["order_overlap"]), str(values["order_window"])
        )
    except (TypeError, ValueError) as exc:
        raise BagError(f"the recorded order_block_revolutions, order_overlap, order_window: {exc}") from None


# --------------------------------------------------------------------------------------
# One channel (a Dask task)
# --------------------------------------------------------------------------------------


def _clock() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def listen_to_channel(task: ChannelTask, tacho: Tacho) -> ChannelResult:
    """Read one channel's chunks and listen to them (:func:`read_channel`, :func:`analyse_channel`)."""
    return analyse_channel(read_channel(task), tacho)


@dataclass
class ChannelChunks:
    """A channel's chunks as read (a Dask task's result, kept on its worker for the analysis)."""

    task: ChannelTask
    chunks: object  # recording.chunk_reader.ChunkSeries
    wall_s: float
    cpu_s: float


def read_channel(task: ChannelTask) -> ChannelChunks:
    """One channel's chunks, read in bulk (the first half of a channel's work: it needs no tacho,
    so on Dask it runs while the replay still reads the speed)."""
    from .model.blas import prefer_single_thread

    prefer_single_thread()
    c0 = _clock()
    chunks = read_chunks(task.bag, task.topic)
    c1 = _clock()
    return ChannelChunks(task, chunks, c1[0] - c0[0], c1[1] - c0[1])


def analyse_channel(read: ChannelChunks, tacho: Tacho) -> ChannelResult:
    """Listen to one channel's chunks as the node would, in pieces of PROCESS_EVERY_S of signal:
    the speed samples up to the piece's last sample, then its chunks (checked per chunk as the
    node checks them: VibrationListener.add_chunks), process(); flush at the end. The blocks sit at
    fixed angles, whatever the pieces (docs/listening.md)."""
    # Long on purpose: one channel's analysis in order: feed, identify, report.
    from .model.blas import prefer_single_thread

    prefer_single_thread()
    task, chunks = read.task, read.chunks
    c1 = _clock()
    cfg = task.entry.channel
    listener = VibrationListener(tacho.model, [cfg], member=tacho.member, tracking=tacho.tracking)
    n = chunks.size
    start_s = (chunks.stamp_ns - tacho.origin_ns) * 1e-9
    rate = np.where(np.isfinite(chunks.sample_rate_hz), chunks.sample_rate_hz, cfg.sample_rate_hz)
    units = np.array([*chunks.units, cfg.unit], dtype=object)[chunks.unit_index]  # -1: the entry's unit
    counts = np.diff(chunks.offsets)
    with np.errstate(divide="ignore", invalid="ignore"):
        ends = start_s + np.where(rate > 0, counts / rate, 0.0)
    upto = np.searchsorted(tacho.times_s, ends, side="right")
    upto = np.maximum.accumulate(upto) if n else upto
    every = max(1, int(round(PROCESS_EVERY_S * cfg.sample_rate_hz / max(float(np.median(counts)) if n else 1.0, 1.0))))
    t, w = tacho.times_s, tacho.speed_rad_s
    samples, offsets = chunks.samples, chunks.offsets
    for a in range(0, n, every):  # pieces of PROCESS_EVERY_S: the speed up to the piece's last sample, its chunks
        b = min(n, a + every)
        listener.add_speed(t[upto[a - 1] if a else 0 : upto[b - 1]], w[upto[a - 1] if a else 0 : upto[b - 1]])
        # the chunks as the node takes them one by one (the same checks and counts), clean stretches as arrays
        listener.add_chunks(cfg.name, start_s[a:b], rate[a:b], units[a:b], samples, offsets[a : b + 1])
        listener.process()
    listener.add_speed(t[upto[-1] if n else 0 :], w[upto[-1] if n else 0 :])
    listener.flush()
    channel = listener.channels[cfg.name]
    report = listener.identify()[cfg.name]
    summary = listener.summary()["channels"][cfg.name]
    pairs = [
        {
            "mode": p.number,
            "frequency_hz": p.frequency_hz,
            "harmonic": p.harmonic,
            "mode_type": p.type,
            "reachable": bool(p.reachable),
            "expected": bool(p.expected),
        }
        for p in channel.pairs
    ]
    c2 = _clock()
    return ChannelResult(
        channel=cfg.name,
        topic=task.topic,
        msg_type=chunks.msg_type,
        si_unit=cfg.si_unit,
        summary=summary,
        report=report,
        curves=channel.cuts.curves(),
        waterfall=listener.waterfall(cfg.name),
        pairs=pairs,
        chunks=n,
        damage=chunks.damage,
        timings_s={"reading": read.wall_s, "analysis": c2[0] - c1[0]},
        cpu_s={"reading": read.cpu_s, "analysis": c2[1] - c1[1]},
    )


class Listening:
    """The channels' tasks running beside the replay's own work (docs/performance.md §12).

    Made before the speed is read: a LocalCluster starts on a thread meanwhile (its worker
    processes, ~1.5 s) and is given each channel's reading at once (:func:`read_channel`: it
    needs no tacho); ``start(tacho)`` submits each channel's analysis once the tacho is known,
    on the chunks its reading left on its worker;
    ``completed()`` yields each channel's ChannelResult as its task returns (the replay writes
    that channel's outputs while the others run), ``results()`` all of them in task order.
    ``serial``: each channel in this process when it is asked for. ``close()`` ends the
    cluster (tasks still running are cancelled); it may be called more than once."""

    def __init__(self, tasks: list[ChannelTask], scheduler: str | None = None, workers: int | None = None, serial: bool = False):
        import contextlib
        from concurrent.futures import ThreadPoolExecutor

        from .cluster import open_client

        self.tasks = list(tasks)
        self.wall_s = math.nan  # from start() to the last channel's result
        self._stack = contextlib.ExitStack()
        self._opening = None
        self._pending = None
        self._started = 0.0
        self._done: dict[int, ChannelResult] = {}
        self._reads: list = []  # the readings' futures, in task order
        if self.tasks and not serial:
            starter = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gear-dynamics-cluster-start")
            self._opening = starter.submit(self._open, open_client(scheduler, workers))
            starter.shutdown(wait=False)

    def _open(self, opening):
        from .cluster import submit_each

        client = self._stack.enter_context(opening)
        self._reads = submit_each(client, read_channel, self.tasks)
        return client

    def start(self, tacho: Tacho) -> None:
        from .cluster import map_unordered

        client = self._opening.result() if self._opening is not None else None  # a ClusterError comes here
        self._started = time.perf_counter()
        if client is None:
            self._pending = map_unordered(None, listen_to_channel, self.tasks, common=tacho)
        else:  # the analyses on the readings' results (Dask runs each where its chunks are)
            self._pending = map_unordered(client, analyse_channel, self._reads, common=tacho)
            self._reads = []

    def completed(self):
        """Each channel's ChannelResult as its task returns."""
        for i, result in self._pending:
            self._done[i] = result
            if len(self._done) == len(self.tasks):
                self.wall_s = time.perf_counter() - self._started
            yield result

    def results(self) -> list[ChannelResult]:
        """Every channel's ChannelResult (those not yet taken from completed() too), in task order."""
        for _ in self.completed():
            pass
        return [self._done[i] for i in range(len(self.tasks))]

    def close(self) -> None:
        if self._opening is not None:
            try:
                self._opening.result()  # a cluster still starting is closed once it is up
            except Exception:  # noqa: BLE001 - it failed to start: nothing to close (start() reported it)
                pass
        self._stack.close()


# --------------------------------------------------------------------------------------
# The results as tables
# --------------------------------------------------------------------------------------


def identification_rows(result: ChannelResult) -> list[dict]:
    """The measured-versus-predicted rows of a channel, flat (rerun's log_identification, the report)."""
    rows = []
    for r in result.report.rows:
        o, p = r.observed, r.predicted
        rows.append(
            _plain(
                {
                    "channel": result.channel,
                    "harmonic": int(o.harmonic),
                    "predicted_hz": p.frequency_hz if p else math.nan,
                    "observed_hz": o.natural_frequency_hz,
                    "error_percent": r.error_percent if p else math.nan,
                    "observed_damping_ratio": o.damping_ratio,
                    "amplitude": o.amplitude,
                    "confidence": o.confidence,
                    "mode_type": p.type if p else "",
                    "mode_number": int(p.number) if p else -1,
                    "status": r.status,
                    "evidence": "; ".join(
                        f"mode {q.number} {q.type} {q.frequency_hz:.1f} Hz ({e:+.2f} %, k = {q.wavenumber})"
                        for q, e in r.candidates
                    ),
                }
            )
        )
    return rows


def order_cut_columns(result: ChannelResult) -> dict[str, np.ndarray]:
    """The channel's order cuts as columns: mesh frequency, blocks, then per harmonic l its
    amplitude and noise floor (root-sum-square over the tracked sidebands), SI."""
    c = result.curves
    columns = {"mesh_frequency_hz": c.mesh_frequency_hz, "blocks": c.blocks}
    for l in range(1, c.amplitude.shape[1] + 1):
        columns[f"amplitude_h{l}"] = c.amplitude[:, l - 1]
        columns[f"floor_h{l}"] = c.floor[:, l - 1]
    return columns


# --------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------


def summary_section(results: list[ChannelResult], member: str, speed_stamps_ns: np.ndarray) -> dict:
    """summary.json's "vibration": the tacho and, per channel, what the listener reports
    (sensor, order tracking, chunk and sample losses by reason, the measured-versus-predicted table)."""
    return {
        "tacho": {
            "member": member,
            "run_origin_ns": int(speed_stamps_ns[0]) if speed_stamps_ns.size else 0,
            "samples": "the accepted speed samples",
        },
        "channels": {
            r.channel: {"topic": r.topic, "type": r.msg_type, "chunks": r.chunks, "damage": r.damage, **r.summary}
            for r in results
        },
        "timings_s": {r.channel: r.timings_s for r in results},
    }


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


def _csv(columns: dict[str, np.ndarray]) -> str:
    names = list(columns)
    table = np.column_stack([np.asarray(v, float) for v in columns.values()]) if names else np.zeros((0, 0))
    if not table.size:
        return ",".join(names) + "\n"
    body = (("%.9g," * (len(names) - 1) + "%.9g\n") * table.shape[0]) % tuple(table.ravel().tolist())
    return ",".join(names) + "\n" + body


def write_identification(results: list[ChannelResult], output) -> dict[str, str]:
    """identification.json: every channel's resonances and measured-versus-predicted table."""
    import json
    from pathlib import Path

    output = Path(output)
    doc = {
        "channels": {
            r.channel: {
                "resonances": r.summary.get("resonances", []),
                "not_observed": r.summary.get("not_observed", []),
                "unexpected_hint": r.summary.get("unexpected_hint", ""),
                "table": identification_rows(r),
                "unit": r.si_unit,
            }
            for r in results
        }
    }
    ident = output / "identification.json"
    ident.write_text(json.dumps(doc, indent=2, allow_nan=False), encoding="utf-8")
    return {"identification": str(ident)}


def write_channel_outputs(r: ChannelResult, output) -> dict[str, str]:
    """One channel's order_cuts_<channel>.csv and .json and waterfall_<channel>.png."""
    import json
    from pathlib import Path

    from .viz.plotting import plot_waterfall, save_figure

    output = Path(output)
    name = _safe(r.channel)
    columns = order_cut_columns(r)
    csv = output / f"order_cuts_{name}.csv"
    csv.write_text(_csv(columns), encoding="utf-8")
    js = output / f"order_cuts_{name}.json"
    js.write_text(
        json.dumps(
            {"channel": r.channel, "unit": r.si_unit, **_plain({k: v.tolist() for k, v in columns.items()})},
            allow_nan=False,
        ),
        encoding="utf-8",
    )
    png = output / f"waterfall_{name}.png"
    mesh_hz, frequency_hz, amplitude = r.waterfall
    harmonics = int(r.curves.amplitude.shape[1])
    ax = plot_waterfall(
        mesh_hz,
        frequency_hz,
        amplitude,
        r.si_unit,
        r.pairs,
        harmonics,
        title=f"{r.channel}: measured waterfall, predicted lines",
    )
    save_figure(ax, png)
    return {f"order_cuts_{name}_csv": str(csv), f"order_cuts_{name}_json": str(js), f"waterfall_{name}": str(png)}


def log_to_rerun(stream, results: list[ChannelResult]) -> int:
    """Order cuts, waterfall and identification into the rerun stream (viz.rerun_stream's
    log_order_cuts / log_waterfall / log_identification); returns the number of items queued."""
    items = sum(log_channel_to_rerun(stream, r) for r in results)
    return items + log_identification_to_rerun(stream, results)


def log_channel_to_rerun(stream, r: ChannelResult) -> int:
    """One channel's order cuts and waterfall into the rerun stream; returns the items queued."""
    items = 0
    c = r.curves
    if c.mesh_frequency_hz.size:
        harmonic = np.arange(1, c.amplitude.shape[1] + 1)
        items += bool(stream.log_order_cuts(r.channel, 0.0, c.mesh_frequency_hz, harmonic, c.amplitude, r.si_unit))
    mesh_hz, frequency_hz, amplitude = r.waterfall
    if mesh_hz.size:
        items += bool(stream.log_waterfall(r.channel, mesh_hz, frequency_hz, amplitude, r.si_unit))
    return items


def log_identification_to_rerun(stream, results: list[ChannelResult]) -> int:
    """Every channel's measured-versus-predicted rows into the rerun stream (one item)."""
    return int(bool(stream.log_identification([row for r in results for row in identification_rows(r)])))


def _number(value, template: str) -> str:
    return "-" if value is None or (isinstance(value, float) and not math.isfinite(value)) else template % value


def report_lines(results: list[ChannelResult]) -> list[str]:
    """The printed report's vibration part: per channel, the losses and the measured-versus-predicted table."""
    lines = []
    for r in results:
        d = r.summary.get("diagnostics", {})
        losses = {k: v for k, v in d.get("chunks_by_reason", {}).items() if v}
        lost = ", ".join(f"{k} {v}" for k, v in losses.items()) or "none"
        lines.append(
            f"vibration {r.channel} ({r.topic}, {r.msg_type}): {r.chunks} chunks, {d.get('samples_used', 0)} samples used,"
            f" {d.get('blocks', 0)} blocks; chunks lost or flagged by reason: {lost}"
        )
        rows = identification_rows(r)
        if not rows:
            lines.append("  no resonance identified")
        else:
            lines.append(
                f"  {'status':<10} {'l':>2} {'predicted [Hz]':>14} {'observed [Hz]':>13} {'error %':>8} {'ζ':>7}"
                f" {'confidence':>10} {'mode':>4}  type"
            )
            for row in rows:
                lines.append(
                    f"  {row['status']:<10} {row['harmonic']:>2} {_number(row['predicted_hz'], '%.1f'):>14}"
                    f" {_number(row['observed_hz'], '%.1f'):>13} {_number(row['error_percent'], '%+.2f'):>8}"
                    f" {_number(row['observed_damping_ratio'], '%.4f'):>7} {_number(row['confidence'], '%.2f'):>10}"
                    f" {row['mode_number'] if row['mode_number'] >= 0 else '-':>4}  {row['mode_type'] or '-'}"
                    + (f"  evidence: {row['evidence']}" if row["evidence"] else "")
                )
        for p in r.summary.get("not_observed", []):
            lines.append(
                f"  not observed: mode {p['number']} ({p['type']}) {p['frequency_hz']:.1f} Hz on harmonic {p['harmonic']}"
            )
        if r.summary.get("unexpected_hint"):
            lines.append(f"  {r.summary['unexpected_hint']}")
    return lines
