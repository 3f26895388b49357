"""The node's rerun recorder: resonance statuses and models fed to a RerunStream.

A thin adapter over :class:`gear_dynamics_ros.viz.rerun_stream.RerunStream`, loaded by
the node's recorder loading when ``rerun_mode`` is not "off" (:func:`create_recorder`).
It reads the status messages' attributes (duck typing), so it needs no message import.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np

from ..model.kinematics import MEMBERS
from ..viz.rerun_stream import RESONANCE_STATUS_TYPE, RerunStream, log

#: the rerun worker's niceness above the node's: a background recorder on a busy rig PC
RERUN_WORKER_NICENESS = 10


class RerunRecorder:
    """Adapter with the (provisional) node recorder interface, feeding a RerunStream.

    ``on_message`` turns gear_dynamics_msgs/msg/ResonanceStatus messages into
    :meth:`RerunStream.log_status` calls by reading their attributes (duck typing: no ROS
    import) and ignores every other type. It never raises: malformed messages are counted
    in ``malformed`` and warned about once.
    """

    STATUS_FIELDS = (
        "mesh_frequency_hz",
        "margin_percent",
        "level",
        "predicted_mesh_force_n",
        "mode_frequency_hz",
        "harmonic",
    )
    OPTIONAL_FIELDS = ("mode_index", "mode_type", "predicted_mesh")

    def __init__(self, stream: RerunStream, max_rate_hz: float = 100.0):
        self.stream = stream
        self.statuses = 0
        self.ignored = 0
        self.malformed = 0
        self.decimated = 0
        #: statuses closer than this in time to the last one sent are not sent (a level
        #: change always is): the viewer shows at most max_rate_hz points per second, so a
        #: 1 kHz rig costs a tenth of the CPU, memory and disk; the MCAP keeps every one
        self.min_interval_ns = round(1e9 / max_rate_hz) if max_rate_hz > 0 else 0
        self._last_sent: tuple[int, int] | None = None
        self._warned = False

    @staticmethod
    def is_status_type(msg_type: str) -> bool:
        return msg_type.replace("/msg/", "/") == RESONANCE_STATUS_TYPE.replace("/msg/", "/")

    def on_message(self, topic: str, msg_type: str, msg, stamp_ns: int, qos=None) -> bool:
        if not self.is_status_type(str(msg_type)):
            self.ignored += 1
            return False
        try:
            status = {}
            for name in self.STATUS_FIELDS:
                status[name] = getattr(msg, name)
            level = status["level"]
            status["level"] = int.from_bytes(level, "little") if isinstance(level, bytes | bytearray) else int(level)
            for name in self.OPTIONAL_FIELDS:
                if hasattr(msg, name):
                    status[name] = getattr(msg, name)
            speeds = {m: float(getattr(msg, f"{m}_speed_rad_s", math.nan)) for m in MEMBERS}
            if stamp_ns is None:
                stamp = msg.header.stamp
                stamp_ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
            t = int(stamp_ns) * 1e-9
        except (AttributeError, TypeError, ValueError) as exc:
            self.malformed += 1
            if not self._warned:
                self._warned = True
                log.warning("rerun recorder: malformed %s on %s (%s); skipped", msg_type, topic, exc)
            return False
        self.statuses += 1
        if self._last_sent is not None:  # compared in integer nanoseconds (epoch stamps)
            last_ns, last_level = self._last_sent
            if status["level"] == last_level and 0 <= int(stamp_ns) - last_ns < self.min_interval_ns:
                self.decimated += 1
                return False
        self._last_sent = (int(stamp_ns), status["level"])
        return self.stream.log_status(t, speeds, status)

    kind = "rerun"

    @property
    def logs_own_problems(self) -> bool:
        """A stream without ``problem`` (rerun-sdk streams of before that API) warns by itself on the
        Python logger, which reaches the node's output: the node then does not repeat it."""
        return not hasattr(self.stream, "problem")

    def on_statuses(self, statuses, monitor) -> int:
        """A batch of the node's statuses (monitor.live.StatusBatch): at most max_rate_hz of them, every level change.

        The survivors (:meth:`_decimate`) go to ``RerunStream.log_statuses`` where the stream
        has it, else one ``log_status`` each (at most max_rate_hz a second plus the changes)."""
        n = statuses.size
        if n == 0:
            return 0
        self.statuses += n
        if n == 1 and self._decimated_alone(int(statuses.stamp_ns[0]), int(statuses.evaluation.level[0])):
            self.decimated += 1
            return 0
        keep = self._decimate(statuses.stamp_ns.astype(np.int64), statuses.evaluation.level.astype(np.int64))
        self.decimated += n - keep.size
        if keep.size == 0:
            return 0
        fields = status_fields(statuses.evaluation, monitor, keep)
        speeds = {m: statuses.speeds[m][keep] for m in MEMBERS}
        t_s = statuses.stamp_ns[keep].astype(np.int64) * 1e-9
        many = getattr(self.stream, "log_statuses", None)
        if many is not None:
            many(t_s, speeds, fields)
            return int(keep.size)
        for k in range(keep.size):
            self.stream.log_status(
                float(t_s[k]),
                {m: float(v[k]) for m, v in speeds.items()},
                {name: (v[k].item() if isinstance(v, np.ndarray) else v[k]) for name, v in fields.items()},
            )
        return int(keep.size)

    def _decimated_alone(self, t_ns: int, level: int) -> bool:
        """_decimate's verdict on a batch of one status, in plain ints (at 500 Hz nearly every
        batch is one status and most are decimated: this spares them ~10 numpy calls each)."""
        if self._last_sent is None or self.min_interval_ns == 0:
            return False
        last_ns, last_level = self._last_sent
        interval = max(1, self.min_interval_ns)
        return t_ns // interval == last_ns // interval and level == last_level

    def _decimate(self, t_ns: np.ndarray, level: np.ndarray) -> np.ndarray:
        """Indices sent: the first status of every min_interval bin of time, and every level change."""
        last_ns, last_level = self._last_sent if self._last_sent is not None else (None, None)
        previous_level = np.concatenate([[-1 if last_level is None else last_level], level[:-1]])
        interval = max(1, self.min_interval_ns)
        bins = t_ns // interval
        previous_bin = np.concatenate([[-1 if last_ns is None else last_ns // interval], bins[:-1]])
        keep = np.flatnonzero((bins != previous_bin) | (level != previous_level) | (self.min_interval_ns == 0))
        if keep.size:
            self._last_sent = (int(t_ns[keep[-1]]), int(level[keep[-1]]))
        return keep

    @property
    def problem(self) -> str | None:
        """Why the stream does not work (RerunStream.problem where the stream has it, else its last error)."""
        problem = getattr(self.stream, "problem", None)
        if problem is not None or hasattr(self.stream, "problem"):
            return problem
        return self.stream.last_error if self.stream.state in ("failed", "offline") else None

    def diagnostics(self) -> dict:
        stats = self.stream.stats()
        out = {k: stats[k] for k in ("state", "mode", "logged", "dropped", "discarded", "errors") if k in stats}
        out["statuses"] = self.statuses
        out["decimated"] = self.decimated
        return out

    def on_model(self, model, response, monitor) -> bool:
        return self.stream.log_model(model, response, monitor)

    # the measured side (issue 12): RerunStream's log_order_cuts / log_waterfall / log_identification,
    # where this stream has them (viz/rerun_stream.py gains them separately); False where it has not

    def on_order_cuts(self, channel: str, t_s: float, mesh_frequency_hz, harmonic, amplitude, unit: str) -> bool:
        log = getattr(self.stream, "log_order_cuts", None)
        return bool(log(channel, t_s, mesh_frequency_hz, harmonic, amplitude, unit)) if log is not None else False

    def on_waterfall(self, channel: str, mesh_frequency_hz, frequency_hz, amplitude, unit: str) -> bool:
        log = getattr(self.stream, "log_waterfall", None)
        return bool(log(channel, mesh_frequency_hz, frequency_hz, amplitude, unit)) if log is not None else False

    def on_identification(self, rows: list) -> bool:
        log = getattr(self.stream, "log_identification", None)
        return bool(log(rows)) if log is not None else False

    def close(self, timeout: float = 5.0) -> bool:
        return self.stream.close(timeout)


def status_fields(ev, monitor, keep: np.ndarray) -> dict:
    """The RerunStream status fields of the kept entries of an Evaluation (arrays, or lists for strings)."""
    res = [monitor.resonances[i] for i in ev.resonance_index[keep].tolist()]
    return {
        "mesh_frequency_hz": ev.mesh_frequency_hz[keep],
        "margin_percent": ev.margin_percent[keep],
        "level": ev.level[keep].astype(np.int64),
        "predicted_mesh_force_n": ev.force_n[keep],
        "mode_frequency_hz": np.array([r.frequency_hz for r in res]),
        "harmonic": np.array([r.harmonic for r in res]),
        "mode_index": [r.number for r in res],
        "mode_type": [r.type for r in res],
        "predicted_mesh": [monitor.mesh_names[i] for i in ev.mesh_index[keep].tolist()],
    }


def create_recorder(node) -> RerunRecorder | None:
    """The recorder for gear_dynamics_ros.ros.node's recorder loading (parameter ``rerun_mode``).

    ``save``: ``gear_dynamics_<time>.rrd`` in ``node.output_dir`` (beside the MCAP file);
    ``spawn``: a local viewer bound to 127.0.0.1; ``connect``: ``rerun_url`` (empty: rerun's
    default, rerun+http://127.0.0.1:9876/proxy); ``off``: none. Failures are reported on the
    node's logger once; the stream then does nothing rather than stop the node.
    """
    mode = str(node.get_parameter("rerun_mode").value).lower()
    if mode == "off":
        return None
    url = str(node.get_parameter("rerun_url").value or "") or None
    python = os.path.expanduser(str(node.get_parameter("rerun_python").value or ""))
    path = None
    if mode == "save":
        stem = Path(node.output_dir) / f"gear_dynamics_{time.strftime('%Y_%m_%d-%H_%M_%S')}"
        candidate, n = stem.with_suffix(".rrd"), 1
        while candidate.exists():
            candidate, n = Path(f"{stem}_{n}.rrd"), n + 1
        path = str(candidate)
    logger = node.get_logger()
    try:
        # no footer index in a live recording: rerun keeps it in memory for the whole run
        # (measured: +5 MB/min at 1 kHz); the worker adds the footer at a clean close.
        # warn_problems=False: the node shows RerunStream.problem (WARN once, /diagnostics, summary.json)
        # worker_niceness: the viewer's encoding yields to the node's thread and the middleware
        stream = RerunStream(
            mode, path=path, url=url, rrd_footer=False, python=python, warn_problems=False, worker_niceness=RERUN_WORKER_NICENESS
        )
    except ValueError as exc:
        logger.error(f"rerun_mode {mode!r}: {exc}; not streaming to rerun")
        return None
    logger.info(f"rerun: {mode} {path or url or ''}{f' (worker: {python})' if python else ''}".rstrip())
    return RerunRecorder(stream)
