"""`gear_dynamics_node`: live resonance monitoring of a double-helical planetary gear set.

    gear_dynamics_node --ros-args --params-file config/node_params.yaml

(node name ``gear_dynamics``; in a namespace the params file names it ``/ns/gear_dynamics``
or ``/**``). Parameters: monitor/config.py and config/node_params.yaml; docs/ros.md has the
topics, the status contract, the stamps and what is counted.

The node is three parts, each testable without the others:

- parameters (:mod:`.params`): declared from ``monitor.config``, validated, run-time changes;
- the sample path: the inputs (:mod:`.inputs`: every message waiting on a speed topic taken
  in one callback, decoded to arrays, losses before the node counted) and
  :class:`monitor.live.SamplePath` (ROS-free: judged, evaluated, counted in bulk, with the
  functions the bag replay uses);
- the outputs (:mod:`.outputs`): the publishers and the recorders, every message serialised
  once, published and recorded as the same bytes, log times monotonic per topic.

This module wires them together: start-up (the model is built before anything is
subscribed), /diagnostics (:mod:`.diagnostics`), the model rebuild on a parameter change,
summary.json at shutdown, and ``main()``. On start it publishes ``modal_frequencies`` and
``mesh_force_spectra`` (reliable, transient local), then subscribes the speed inputs; a gear
set or parameter that cannot be used makes it refuse to start (FATAL, exit status 2);
SIGINT / SIGTERM end it with status 0 after ``summary.json``.

State is guarded by a lock and the speed callbacks and timers are in a callback group of
their own, so the node is also safe in a MultiThreadedExecutor (a rebuild in the parameter
callback does not stop the monitoring); main() spins one executor thread (the
EventsExecutor where rclpy has it, else a SingleThreadedExecutor: parameter ``executor``).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import sys
import threading
import time
import traceback
from dataclasses import asdict
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy

from ..model.blas import prefer_single_thread
from ..model.gearset_file import GearSetError
from ..monitor.analysis import Analysis, build_analysis
from ..monitor.config import NodeConfig
from ..monitor.live import SamplePath, StatusBatch, monotonic_ns
from ..monitor.resonance import LEVELS
from ..monitor.speed_checks import IGNORED_HELD_AT_REST, REJECT_REASONS, SpeedFusion
from . import compat as ros_compat
from .diagnostics import DiagnosticStatusBuilder, DiagnosticUpdater
from .inputs import LossCounter, SpeedChunkInput, SpeedInput, Taken, node_inputs
from .outputs import Outputs, RecorderSet, load_recorders
from .params import NodeParameters
from .vibration import Listening, VibrationChunkInput, identification_msg, order_cuts_msg, vibration_inputs

NODE_NAME = "gear_dynamics"
DIAGNOSTIC_TASK = "resonance margin"  # the status is named "<node name>: resonance margin"
DIAG_LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR)  # by ResonanceStatus level
EXIT_OK = 0
EXIT_BAD_CONFIG = 2
INPUTS_METADATA = "gear_dynamics_inputs"  # MCAP metadata record written at close: the input accounting
LOSS_QUIET_S = 10.0  # a loss after this long without one is reported (WARN) again
GIL_SWITCH_INTERVAL_S = 0.001  # sys.setswitchinterval in main(): see there
VIBRATION_DIAGNOSTIC_TASK = "vibration"  # one status per channel: "<node name>: vibration <channel>"
WATERFALL_EVERY = 10  # the waterfall goes to rerun with every this many order-cut publications (and at close)


#: order_cuts: the latest cuts matter, not every one (a late subscriber waits for the next, at most 1 / order_cuts_rate_hz)
ORDER_CUTS_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=4,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)


def speed_qos(reliability: str, depth: int = 5000) -> QoSProfile:
    """Speed inputs: a deep queue (parameter speed_queue_depth) so that a burst waits rather than being dropped."""
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=QoSReliabilityPolicy.RELIABLE if reliability == "reliable" else QoSReliabilityPolicy.BEST_EFFORT,
        durability=QoSDurabilityPolicy.VOLATILE,
    )


def process_age_s() -> float | None:
    """Seconds since this process started (Linux /proc; None elsewhere): the start-up figure."""
    try:
        with open("/proc/self/stat", encoding="ascii") as f:
            start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime", encoding="ascii") as f:
            uptime = float(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return uptime - start_ticks / os.sysconf("SC_CLK_TCK")


def default_output_dir(now: _dt.datetime | None = None) -> Path:
    base = Path(os.environ.get("ROS_HOME") or Path.home() / ".ros")
    stamp = (now or _dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    path = base / "gear_dynamics" / stamp
    n = 1
    while path.exists():
        n += 1
        path = base / "gear_dynamics" / f"{stamp}-{n}"
    return path


class _Input:
    """One subscribed speed input: its decoder, its loss counter, its last reception time."""

    def __init__(self, decoder: SpeedInput, topic: str):
        self.decoder = decoder
        self.topic = topic  # fully resolved
        self.loss = LossCounter(topic, chunked=isinstance(decoder, (SpeedChunkInput, VibrationChunkInput)))
        self.last_received_ns: int | None = None
        self.last_loss_mono: float | None = None


class GearDynamicsNode(Node):
    """The ROS layer; see the module docstring. Check ``startup_error`` after constructing."""

    def __init__(self, *, recorders=(), start: bool = True, node_name: str = NODE_NAME, **node_kwargs):
        t0 = time.perf_counter()
        super().__init__(node_name, **node_kwargs)
        self.startup_timings_s = {"node": time.perf_counter() - t0}  # what starting cost [s], see log_startup
        self.startup_error: str | None = None
        self._lock = threading.RLock()
        self._io_group = MutuallyExclusiveCallbackGroup()
        self.recorders = RecorderSet(self.get_logger())
        for r in recorders:
            self.recorders.add(r)
        self.analysis: Analysis | None = None
        self.epochs: list[dict] = []  # finished models: summaries
        self.model_builds = 0
        self.executor_kind = ""  # the executor main() spins this node in (summary.json)
        self.internal_errors = 0
        self.last_accept_mono: float | None = None
        self._published_level: bytes | None = None
        self._started = False
        self._finished = False
        self._wall_start = _dt.datetime.now().astimezone()
        self.output_dir: Path | None = None
        self.inputs: list[_Input] = []
        self.vibration: list[_Input] = []  # the vibration topics
        self.listening: Listening | None = None
        self.listen_errors = 0  # exceptions while listening (counted; the speed path goes on)
        self.order_cuts_published = 0
        self.identifications_published = 0
        self.identification_rows: list[dict] = []  # the latest measured-versus-predicted table
        self._last_cuts_mono: float | None = None
        self._vibration_seen: dict[str, dict] = {}  # channel -> counts at the last /diagnostics, last chunk time
        try:
            t0 = time.perf_counter()
            self.parameters = NodeParameters(self)  # (reads the gear-set file for its defaults)
            self.config = self.parameters.config()
            self.startup_timings_s["parameters"] = time.perf_counter() - t0
            self.analysis = build_analysis(self.config)
            self.model_builds = 1
            self.output_dir = Path(self.config.output_dir).expanduser() if self.config.output_dir else default_output_dir()
            try:
                self.output_dir.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ValueError(f"output_dir: cannot create {str(self.output_dir)!r}: {exc.strerror or exc}") from None
        except (GearSetError, ValueError, ParameterException, FileNotFoundError) as exc:
            self.startup_error = " ".join(str(exc).split()) or type(exc).__name__
            if isinstance(exc, ParameterException) and "'BOOL', expecting type 'STRING'" in self.startup_error:
                self.startup_error += ' (quote the value: YAML reads a bare on/off/yes/no as a boolean, e.g. rerun_mode: "off")'
            return
        self.fusion = SpeedFusion(self.config, self.analysis.model)
        self.path = SamplePath(self.analysis, self.fusion)
        if start:
            self.start()

    # ------------------------------------------------------------------ counts (summary, diagnostics, tests)

    @property
    def accepted(self) -> int:
        return self.path.counts.accepted

    @property
    def rejected(self) -> dict:
        return self.path.counts.rejected

    @property
    def ignored(self) -> int:
        return self.path.counts.ignored

    @property
    def statuses_published(self) -> int:
        return self.outputs.statuses_published if self._started else 0

    # ------------------------------------------------------------------ start

    def add_recorder(self, recorder) -> None:
        self.recorders.add(recorder)

    def start(self) -> None:
        """Publish the model, then subscribe the speed inputs (the model is ready before any sample)."""
        if self._started or self.startup_error:
            return
        self._started = True
        self.outputs = Outputs(self, self.recorders, speed_queue_depth=self.config.speed_queue_depth)
        self.diagnostics = DiagnosticUpdater(
            self, self.outputs.publish_diagnostics, period_s=1.0, lock=self._lock, callback_group=self._io_group
        )
        self.diagnostics.add(f"{self.get_name()}: {DIAGNOSTIC_TASK}", self._diagnose)
        self.diagnostics.hardware_id = self.analysis.gearset.name
        self.outputs.use_model(self.analysis)
        self._speed_qos = speed_qos(self.config.speed_qos_reliability, self.config.speed_queue_depth)
        self.inputs = [self._subscribe(decoder, self._guarded) for decoder in node_inputs(self.config)]
        if not self.inputs:
            self.get_logger().warning("no speed input configured: publishing the model only")
        if self.config.vibration_channels:
            self._start_listening()
        self._watch = self.create_timer(0.1, self._watch_level_locked, callback_group=self._io_group)
        self.parameters.on_change(self._apply_parameters)
        gs = self.analysis.gearset
        names = ", ".join(f"{i.topic} ({i.decoder.kind})" for i in self.inputs) or "none"
        vib = ", ".join(f"{i.topic} ({i.decoder.vt.channel.name}, {i.decoder.kind})" for i in self.vibration) or "none"
        self.get_logger().info(
            f"{gs.name} ({gs.sha256[:12]}): {len(self.analysis.model.modal.groups)} elastic mode groups, "
            f"{len(self.analysis.monitor.resonances)} excited resonances; speed inputs: {names}; "
            f"vibration inputs: {vib}; outputs: {self.output_dir}"
        )
        self.diagnostics.force_update()

    def _subscribe(self, decoder, guarded) -> _Input:
        """One raw input subscription (every waiting message taken at once); ``guarded(entry)`` its callback."""
        entry = _Input(decoder, decoder.topic)
        sub = ros_compat.subscribe_batches(
            self,
            decoder.message_class(),
            decoder.topic,
            guarded(entry),
            self._speed_qos,
            limit=self.config.speed_queue_depth,
            callback_group=self._io_group,
            window_s=self.config.speed_batch_window_ms * 1e-3,
        )
        entry.topic = ros_compat.topic_name(sub, decoder.topic)
        entry.loss.topic = entry.topic
        return entry

    # ------------------------------------------------------------------ parameters

    def _apply_parameters(self, cfg: NodeConfig, changed: set[str]) -> str | None:
        """A validated run-time change: rebuild the model when a model parameter changed. None = accepted."""
        if cfg.model_key() == self.config.model_key():
            with self._lock:
                self._use_config(cfg)
            return None
        self.get_logger().info(f"rebuilding the model for {', '.join(sorted(changed))}")
        try:  # outside the lock: the old model keeps serving the speed samples meanwhile
            analysis = build_analysis(cfg)
        except (GearSetError, ValueError, FileNotFoundError) as exc:
            return str(exc)
        with self._lock:
            self.epochs.append(self._epoch_summary(self.analysis, len(self.epochs)))
            self.analysis = analysis
            self.model_builds += 1
            self._use_config(cfg)
            self.path.use(analysis)
            if self.listening is not None and not self.listening.use_model(analysis.model):
                self.get_logger().warning(
                    "the new gear set changes the order tracking (tooth counts or held member): listening starts again"
                )
                self.listening = Listening(analysis.model, self.config, self.listening.member)
            self.diagnostics.hardware_id = analysis.gearset.name
            self.outputs.use_model(analysis)
        gs = analysis.gearset
        self.get_logger().info(
            f"model in service: {gs.name} ({gs.sha256[:12]}), stagger {analysis.monitor.stagger:g} rad, "
            f"damping {analysis.monitor.damping.model}, {len(analysis.monitor.resonances)} excited resonances"
        )
        return None

    def _use_config(self, cfg: NodeConfig) -> None:
        self.config = cfg
        self.fusion.reconfigure(cfg, self.analysis.model)
        for entry in self.inputs:
            entry.decoder.config = cfg

    # ------------------------------------------------------------------ the sample path

    def _guarded(self, entry: _Input):
        def callback(raw: list) -> None:
            try:
                with self._lock:
                    self._take(entry, raw)
            except Exception:  # noqa: BLE001 - one bad batch must not stop the monitoring
                self.internal_errors += 1
                if self.internal_errors == 1:
                    self.get_logger().error(f"internal error while processing speed samples:\n{traceback.format_exc()}")

        return callback

    def _received_ns(self, entry: _Input, received: list[int]) -> np.ndarray:
        """Reception times [ns]: the middleware's (node clock if zero or with sim time), monotonic per input."""
        rx = np.array(received, dtype=np.int64)
        if self.parameters.sim_time or not rx.all():
            now = self.get_clock().now().nanoseconds
            rx = np.full(rx.size, now, dtype=np.int64) if self.parameters.sim_time else np.where(rx > 0, rx, now)
        rx = monotonic_ns(rx, entry.last_received_ns)
        entry.last_received_ns = int(rx[-1])
        return rx

    def _take(self, entry: _Input, raw: list) -> None:
        """Everything that was waiting on one input: record, count losses, judge, publish."""
        payloads = [p for p, _ in raw]
        received, sequence, publishers = ros_compat.message_info_arrays([i for _, i in raw])
        taken = Taken(payloads, self._received_ns(entry, received), None if sequence is None else np.array(sequence), publishers)
        decoder = entry.decoder
        decoded = None
        try:
            decoded = decoder.decode(taken)
        finally:  # recorded as received, also what the node cannot decode (publish time: the header stamp)
            publish_ns = None if decoded is None else decoded.publish_ns
            self.outputs.record(entry.topic, decoder.type_name, payloads, taken.received_ns, publish_ns, self._speed_qos)
        lost = entry.loss.add(taken, decoded, decoded.samples / max(1, len(payloads)))
        if lost:
            self._note_loss(entry, lost)
        for reason, n in decoded.rejected.items():
            self.path.reject(reason, n)
        now = time.monotonic()
        for batch in decoded.batches:
            result = self.path.take(batch, now)
            if self.listening is not None:
                self._listen_safely(self.listening.add_speed, result.accepted_stamp_ns, result.accepted_speeds)
            self.outputs.publish_statuses(result.statuses)
            if result.statuses.size:
                self.last_accept_mono = now
            self._log_level_changes(result.statuses)
        self._watch_level()

    def _note_loss(self, entry: _Input, lost: int, what: str = "speed samples") -> None:
        now = time.monotonic()
        if entry.last_loss_mono is None or now - entry.last_loss_mono > LOSS_QUIET_S:
            self.get_logger().warning(
                f"{entry.topic}: {lost} {what} lost before the node (middleware queue or a slow link); "
                f"{entry.loss.lost_samples} so far, counted in /diagnostics and summary.json"
            )
        entry.last_loss_mono = now

    def _log_level_changes(self, s: StatusBatch) -> None:
        if not s.level_changed.any():  # (nearly every batch)
            return
        for i in s.level_changed.nonzero()[0].tolist():  # level changes only: rare
            d = self.analysis.monitor.describe(s.evaluation, i)
            text = (
                f"{LEVELS[d['level']]}: mesh frequency {d['mesh_frequency_hz']:.1f} Hz, nearest resonance mode "
                f"{d['mode_index']} ({d['mode_frequency_hz']:.1f} Hz, {d['mode_type']}, harmonic {d['harmonic']}) "
                f"at {d['margin_percent']:+.2f} %"
            )
            # (rclpy ties a severity to each logging call site: one call per severity)
            if d["level"]:
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)

    # ------------------------------------------------------------------ listening (vibration)

    def _start_listening(self) -> None:
        """Subscribe the vibration topics, the order-tracking timer, the order_cuts and identification publishers."""
        from gear_dynamics_msgs.msg import OrderCuts, ResonanceIdentification

        from .outputs import QOS_LATCHED

        held = self.analysis.gearset.held_member
        member = next(m for m in ("sun", "ring", "carrier") if m != held)
        self.listening = Listening(self.analysis.model, self.config, member)
        self._pub_cuts = self.outputs.add_publisher(OrderCuts, "~/order_cuts", ORDER_CUTS_QOS)
        self._pub_ident = self.outputs.add_publisher(ResonanceIdentification, "~/resonance_identification", QOS_LATCHED)
        for decoder in vibration_inputs(self.config):
            self.vibration.append(self._subscribe(decoder, self._guarded_vibration))
            name = decoder.vt.channel.name
            self._vibration_seen[name] = {"bad": 0, "last_chunk_mono": None}
            self.diagnostics.add(
                f"{self.get_name()}: {VIBRATION_DIAGNOSTIC_TASK} {name}", lambda stat, n=name: self._diagnose_channel(n, stat)
            )
        self._listen_timer = self.create_timer(self.config.vibration_period_s, self._listen_locked, callback_group=self._io_group)

    def _listen_safely(self, fn, *args):
        """Listening must never stop the speed path: an exception is counted and logged once."""
        try:
            return fn(*args)
        except Exception:  # noqa: BLE001 - see the docstring
            self.listen_errors += 1
            if self.listen_errors == 1:
                self.get_logger().error(f"internal error while listening (counted, the node goes on):\n{traceback.format_exc()}")
            return None

    def _guarded_vibration(self, entry: _Input):
        def callback(raw: list) -> None:
            with self._lock:
                self._listen_safely(self._take_vibration, entry, raw)

        return callback

    def _take_vibration(self, entry: _Input, raw: list) -> None:
        """Everything waiting on one vibration topic: record, count losses, hand the chunks to the listener."""
        payloads = [p for p, _ in raw]
        received, sequence, publishers = ros_compat.message_info_arrays([i for _, i in raw])
        taken = Taken(payloads, self._received_ns(entry, received), None if sequence is None else np.array(sequence), publishers)
        decoded = None
        try:
            decoded = entry.decoder.decode(taken)
        finally:  # recorded as received, also what cannot be decoded
            publish_ns = None if decoded is None else decoded.publish_ns
            self.outputs.record(entry.topic, entry.decoder.type_name, payloads, taken.received_ns, publish_ns, self._speed_qos)
        lost = entry.loss.add(taken, decoded, decoded.samples / max(1, len(payloads)))
        if lost:
            self._note_loss(entry, lost, "vibration samples")
        now = time.monotonic()
        for chunk in decoded.chunks:
            self.listening.add_chunk(chunk)
            seen = self._vibration_seen.get(chunk.channel)
            if seen is not None:
                seen["last_chunk_mono"] = now

    def _listen_locked(self) -> None:
        with self._lock:
            self._listen_safely(self._listen)

    def _listen(self, final: bool = False) -> None:
        """The timer: order-track what came; at the order_cuts rate publish the cuts and, on change, the identification."""
        listening = self.listening
        blocks = listening.process(flush=final)
        now = time.monotonic()
        due = self._last_cuts_mono is None or now - self._last_cuts_mono >= 1.0 / self.config.order_cuts_rate_hz
        if not final and not (due and any(b.size for b in blocks.values())):
            return
        self._last_cuts_mono = now
        stamp = self.get_clock().now().to_msg()
        self.order_cuts_published += 1
        for name in listening.topics:
            cuts = listening.order_cuts(name)
            if final or blocks[name].size:
                if self.context.ok():
                    self.outputs.publish(self._pub_cuts, order_cuts_msg(cuts, stamp))
                self.recorders.call(
                    "on_order_cuts",
                    name,
                    cuts["t_s"],
                    cuts["mesh_frequency_hz"],
                    cuts["harmonic"],
                    cuts["amplitude"],
                    cuts["unit"],
                )
            if final or self.order_cuts_published % WATERFALL_EVERY == 1:
                rows_hz, cols_hz, image = listening.listener.waterfall(name)
                self.recorders.call("on_waterfall", name, rows_hz, cols_hz, image, cuts["unit"])
        rows, changed = listening.identification()
        if changed or final:
            self.identification_rows = rows
            if self.context.ok():
                msg = identification_msg(rows, stamp, self.analysis.gearset.sha256, listening.mesh_frequency_range())
                self.outputs.publish(self._pub_ident, msg)
                self.identifications_published += 1
            self.recorders.call("on_identification", rows)

    def _diagnose_channel(self, name: str, stat: DiagnosticStatusBuilder) -> None:
        """One status per vibration channel: chunk counts by reason, losses, blocks, the identification."""
        d = self.listening.listener.diagnostics().get(name, {})
        seen = self._vibration_seen[name]
        by_reason = d.get("chunks_by_reason", {})
        bad = sum(by_reason.values())
        new_bad = bad - seen["bad"]
        seen["bad"] = bad
        rows = [r for r in self.identification_rows if r["channel"] == name]
        matched = sum(r["status"] == "matched" for r in rows)
        unexpected = sum(r["status"] == "unexpected" for r in rows)
        last = seen["last_chunk_mono"]
        stale = last is not None and time.monotonic() - last > self.config.stale_timeout_s
        if new_bad:
            # before staleness: this status is the only one that reports these chunks (the count is taken above),
            # and a burst of bad chunks is often followed by silence longer than the stale timeout
            reasons = ", ".join(f"{k} {v}" for k, v in by_reason.items() if v)
            level, text = DiagnosticStatus.WARN, f"{new_bad} bad chunks since the last status (so far: {reasons})"
            if stale:
                text += f"; no vibration chunk since, for more than {self.config.stale_timeout_s:g} s"
        elif last is None:
            level, text = DiagnosticStatus.STALE, "no vibration chunk yet"
        elif stale:
            level, text = DiagnosticStatus.STALE, f"no vibration chunk for more than {self.config.stale_timeout_s:g} s"
        elif unexpected:
            level, text = DiagnosticStatus.WARN, f"{unexpected} unexpected resonances (a planet-position or assembly hint)"
        else:
            level, text = DiagnosticStatus.OK, f"{d.get('blocks', 0)} blocks order-tracked"
        stat.summary(level, f"{text}; {matched} resonances matched, {unexpected} unexpected")
        stat.add("channel", name)
        stat.add("chunks", d.get("chunks", 0))
        stat.add("samples_used", d.get("samples_used", 0))
        stat.add("runs", d.get("runs", 0))
        stat.add("bad_chunks", bad)
        for reason, n in by_reason.items():
            stat.add(f"chunks_{reason}", n)
        for reason, n in d.get("samples_not_resampled_by_reason", {}).items():
            stat.add(f"samples_not_resampled_{reason}", n)
        stat.add("blocks", d.get("blocks", 0))
        stat.add("blocks_skipped", d.get("blocks_skipped", 0))
        for e in self.vibration:
            if e.decoder.vt.channel.name == name:
                for key, value in e.loss.as_dict().items():
                    stat.add(f"input {e.topic} {key}", value)
        stat.add("resonances_matched", matched)
        stat.add("resonances_unexpected", unexpected)
        stat.add("listen_errors", self.listen_errors)

    # ------------------------------------------------------------------ diagnostics

    def is_stale(self) -> bool:
        return self.last_accept_mono is None or time.monotonic() - self.last_accept_mono > self.config.stale_timeout_s

    def _current_level(self) -> bytes:
        if self.is_stale() or self.path.last_level is None:
            return DiagnosticStatus.STALE
        return DIAG_LEVELS[self.path.last_level]

    def _watch_level_locked(self) -> None:
        with self._lock:
            self._watch_level()

    def _watch_level(self) -> None:
        if self._current_level() != self._published_level:
            self.diagnostics.force_update()

    def _diagnose(self, stat: DiagnosticStatusBuilder) -> None:
        level = self._current_level()
        s = self.path.last_status
        if s is None:
            stat.summary(level, "no valid speed sample yet")
        else:
            text = (
                f"nearest resonance: mode {s['mode_index']} ({s['mode_frequency_hz']:.1f} Hz, harmonic {s['harmonic']}) "
                f"at {s['margin_percent']:+.2f} % margin, mesh frequency {s['mesh_frequency_hz']:.1f} Hz"
            )
            if level == DiagnosticStatus.STALE:
                text = f"no valid speed for more than {self.config.stale_timeout_s:g} s; last: {text}"
            lossy = [
                e for e in self.inputs if e.last_loss_mono is not None and time.monotonic() - e.last_loss_mono < LOSS_QUIET_S
            ]
            if lossy:
                text += "; samples lost before the node on " + ", ".join(e.topic for e in lossy)
            stat.summary(level, text)
        self._published_level = level
        gs = self.analysis.gearset
        counts = self.path.counts
        stat.add("node", self._fq_name())
        stat.add("accepted_samples", counts.accepted)
        stat.add("rejected_samples", counts.rejected_total)
        for reason in REJECT_REASONS:
            stat.add(f"rejected_{reason}", counts.rejected[reason])
        stat.add(IGNORED_HELD_AT_REST, counts.ignored)
        stat.add("statuses_published", self.outputs.statuses_published)
        stat.add("lost_samples", sum(e.loss.lost_samples for e in self.inputs))
        for e in self.inputs:
            for key, value in e.loss.as_dict().items():
                stat.add(f"input {e.topic} {key}", value)
        stat.add("last_mesh_frequency_hz", s["mesh_frequency_hz"] if s else float("nan"))
        stat.add("last_margin_percent", s["margin_percent"] if s else float("nan"))
        stat.add("last_margin_to_nominal_percent", s["margin_to_nominal_percent"] if s else float("nan"))
        stat.add("last_in_uncertainty_band", bool(s["in_band"]) if s else False)
        stat.add("last_mode", s["mode_index"] if s else "")
        stat.add("gearset_name", gs.name)
        stat.add("gearset_sha256", gs.sha256)
        stat.add("gearset_file", gs.source)
        stat.add("model_builds", self.model_builds)
        stat.add("recorder_errors", self.recorders.errors)
        stat.add("internal_errors", self.internal_errors)
        for key, value in self.recorders.diagnostics():
            stat.add(key, value)

    def _fq_name(self) -> str:
        ns = self.get_namespace().rstrip("/")
        return f"{ns}/{self.get_name()}"

    # ------------------------------------------------------------------ shutdown

    def _epoch_summary(self, a: Analysis, index: int) -> dict:
        gs = a.gearset
        return {
            "epoch": index,
            "started": a.started_wall,
            "gearset": {"name": gs.name, "sha256": gs.sha256, "source": gs.source, "dof": gs.dof},
            "stagger_rad": a.monitor.stagger,
            "damping": asdict(a.monitor.damping),
            "harmonics": gs.excitation.harmonics,
            "margins_percent": {"warn": a.monitor.bands.warn_percent, "error": a.monitor.bands.error_percent},
            # margins to the nearer edge of these p5..p95 bands where given (docs/ros.md, "Uncertainty bands")
            "uncertainty_bands": {
                "file": a.config.uncertainty_bands_file or None,
                "modes": {str(n): list(p) for n, p in sorted(a.frequency_percentiles.items())},
            },
            "band_occupancy": a.occupancy.table(),
            "resonances_passed": a.crossings,
        }

    def inputs_summary(self) -> dict:
        """Per input topic: its kind, messages and samples taken, and the messages and samples lost before the node."""
        return {e.topic: {"kind": e.decoder.kind, **e.loss.as_dict()} for e in [*self.inputs, *self.vibration]}

    def summary(self) -> dict:
        epochs = [*self.epochs]
        if self.analysis is not None:
            epochs.append(self._epoch_summary(self.analysis, len(epochs)))
        last = epochs[-1] if epochs else {}
        counts = self.path.counts
        s = self.path.last_status
        return {
            "node": self.get_name(),
            "started": self._wall_start.isoformat(timespec="seconds"),
            "ended": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
            "output_dir": str(self.output_dir),
            "executor": self.executor_kind,
            "gearset": last.get("gearset"),
            "counts": {
                "accepted": counts.accepted,
                "rejected": dict(counts.rejected),
                "rejected_total": counts.rejected_total,
                IGNORED_HELD_AT_REST: counts.ignored,
                "statuses_published": self.statuses_published,
                "lost_before_node": sum(e.loss.lost_samples for e in self.inputs),
                "model_builds": self.model_builds,
                "recorder_errors": self.recorders.errors,
                "internal_errors": self.internal_errors,
            },
            "inputs": self.inputs_summary(),
            # why a recorder does nothing (e.g. rerun: no usable rerun-sdk for its worker), as in /diagnostics
            "recorder_problems": {
                getattr(r, "kind", type(r).__name__): str(r.problem) for r in self.recorders.items if getattr(r, "problem", None)
            },
            "last_mesh_frequency_hz": s["mesh_frequency_hz"] if s else None,
            "band_occupancy": [dict(row, epoch=e["epoch"]) for e in epochs for row in e["band_occupancy"]],
            "resonances_passed": [dict(row, epoch=e["epoch"]) for e in epochs for row in e["resonances_passed"]],
            "models": epochs,
            **({"vibration": self._vibration_summary()} if self.listening is not None else {}),
        }

    def _vibration_summary(self) -> dict:
        out = self._listen_safely(self.listening.summary) or {}
        out["counts"] = {
            "order_cuts_published": self.order_cuts_published,
            "identifications_published": self.identifications_published,
            "listen_errors": self.listen_errors,
        }
        return out

    def finish(self) -> Path | None:
        """Write summary.json, the input accounting to the recorders, close them; returns the summary path (once)."""
        with self._lock:
            return self._finish()

    def _finish(self) -> Path | None:
        if self._finished or self.startup_error or self.output_dir is None:
            return None
        self._finished = True
        if self.listening is not None:  # the last frames and blocks, the final table (recorded; published if still up)
            self._listen_safely(self._listen, True)
        path = self.output_dir / "summary.json"
        summary = self.summary()
        try:
            tmp = path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n", encoding="utf-8")
            tmp.replace(path)
        except OSError as exc:
            self._say("error", f"cannot write {path}: {exc.strerror or exc}")
            path = None
        inputs = {topic: json.dumps(v, sort_keys=True) for topic, v in summary["inputs"].items()}
        self.recorders.call("on_metadata", INPUTS_METADATA, {"counts": json.dumps(summary["counts"], sort_keys=True), **inputs})
        self.recorders.call("close")
        files = sorted(p.name for p in self.output_dir.iterdir()) if self.output_dir.is_dir() else []
        lost = summary["counts"]["lost_before_node"]
        self._say(
            "info",
            f"stopped after {self.accepted} accepted and {self.path.counts.rejected_total} rejected speed samples"
            f"{f' ({lost} lost before the node)' if lost else ''}; outputs in {self.output_dir}: {', '.join(files) or 'none'}",
        )
        return path

    def _say(self, level: str, text: str) -> None:
        """Log, also once the context is shut down (then rosout is gone: plain stderr)."""
        if self.context.ok():
            # (rclpy ties a severity to each logging call site: one call per severity)
            if level == "error":
                self.get_logger().error(text)
            else:
                self.get_logger().info(text)
        else:
            print(f"[{level.upper()}] [{self.get_name()}]: {text}", file=sys.stderr, flush=True)

    def destroy_node(self):
        if self._started:
            self.diagnostics.destroy()
            if self.listening is not None:
                self.destroy_timer(self._listen_timer)
        return super().destroy_node()


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, float) and not math.isfinite(o):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def log_startup(node: GearDynamicsNode, imported, built, recorders, ready) -> None:
    """One INFO line: how long after process start the node was ready, and where that time went."""
    if None in (imported, built, recorders, ready):
        return
    parts = {**node.startup_timings_s, **node.analysis.timings_s}
    detail = ", ".join(f"{k} {v:.2f}" for k, v in parts.items())
    node.get_logger().info(
        f"ready {ready:.2f} s after process start: interpreter and imports {imported:.2f} s, node, parameters and model "
        f"{built - imported:.2f} s ({detail}), recorders {recorders - built:.2f} s, "
        f"publish and subscribe {ready - recorders:.2f} s; executor {node.executor_kind}"
    )


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    try:
        own_handlers = ros_compat.init(argv)
    except Exception as exc:  # noqa: BLE001 - bad --ros-args (e.g. a params file that does not parse)
        print(f"gear_dynamics_node: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    stop = []
    restore = ros_compat.install_stop_handlers(stop.append) if own_handlers else (lambda: None)
    node = None
    executor = None
    blas = prefer_single_thread()  # gear_dynamics_ros/model/blas.py: small matrices, 2-core rig PCs
    # the executor's thread gets the GIL back from the recorders' threads within 1 ms, not
    # CPython's 5 ms, when it wakes from the speed_batch_window_ms wait (docs/ros.md, "Taking
    # every sample": the status p99 at 500 Hz)
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    imported = process_age_s()
    try:
        node = GearDynamicsNode(start=False)
        node.get_logger().debug(blas)
        if node.startup_error:
            node.get_logger().fatal(f"cannot start: {node.startup_error}")
            return EXIT_BAD_CONFIG
        built = process_age_s()
        for recorder in load_recorders(node):
            node.add_recorder(recorder)
        recorders = process_age_s()
        # single-threaded on purpose: rclpy's MultiThreadedExecutor busy-waits while a callback
        # runs (measured here: 8 ms of CPU per 200 Hz speed sample instead of 1.6 ms); the
        # EventsExecutor where rclpy has it (parameter executor, docs/ros.md "Taking every sample")
        executor, node.executor_kind, why = ros_compat.create_executor(node.config.executor)
        if why:
            node.get_logger().warning(f"executor: {node.config.executor} asked for, {node.executor_kind} used: {why}")
        node.start()
        log_startup(node, imported, built, recorders, process_age_s())
        executor.add_node(node)
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
        if stop:
            node.get_logger().info(f"{stop[0]} received: stopping")
    except ros_compat.SHUTDOWN_EXCEPTIONS:
        pass
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=15.0)  # lets a callback in progress (a rebuild) end
            ros_compat.drain(executor, timeout_s=15.0)
        if node is not None:
            node.finish()
            node.destroy_node()
        restore()
        ros_compat.shutdown()
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
