"""The node's speed inputs: one class per kind of input message, and what was lost before the node.

Every input is a raw subscription (``raw=True``): the node takes *every* message waiting on
it in one callback (:func:`compat.take_all`), records the bytes as they came, and turns them
into :class:`~gear_dynamics_ros.monitor.live.SampleBatch` es that the sample path judges in
bulk. A new kind of input is one more :class:`SpeedInput` subclass here and one line in
:data:`INPUT_KINDS` (its ``decode``: payloads and their reception times -> batches).

Kinds (docs/ros.md, "Speed inputs"):

* ``float64``: std_msgs/Float64, one sample per message, of one member, in ``speed_units``;
  decoded with numpy (:func:`cdr.float64_values`). Sample time: the reception time.
* ``joint_state``: sensor_msgs/JointState, the configured joints' velocities; the header
  stamp (the reception time when zero), ``stamp_backwards`` checked.
* ``speed_chunk``: gear_dynamics_msgs/SpeedChunk, equally spaced samples of the member and
  in the unit the message names; sample i at stamp + i / sample_rate_hz. One status per chunk.
* ``float64_array`` / ``float32_array``: std_msgs/Float64MultiArray / Float32MultiArray of
  ``array_member`` at ``array_rate_hz`` in ``array_units`` (``data`` only; the layout is
  ignored). Sample times continue the previous chunk at the rate; a chunk that arrives more
  than half its own duration later than that starts again at its reception time minus its
  duration. One status per chunk.

Losses before the node (:class:`LossCounter`): the publisher's sequence numbers
(``publication_sequence_number`` of the rmw message info, per publisher GID where rclpy gives
it: Jazzy and Kilted with Fast DDS; Humble gives neither), a SpeedChunk's own ``sequence``,
and for SpeedChunks the gap between one chunk's end and the next one's stamp.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, field

import numpy as np

from ..model.kinematics import MEMBERS, UNIT_TO_RAD_S
from ..monitor.live import SampleBatch
from . import cdr


def _header_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


@dataclass
class Taken:
    """The messages taken from one subscription in one go, with their rmw message info."""

    payloads: list[bytes]
    received_ns: np.ndarray  # (m,) int64 reception times, held where they would step back (monotonic)
    sequence: np.ndarray | None  # (m,) publication sequence numbers, None where rclpy gives none
    publisher: list | None  # (m,) publisher GID keys, None where rclpy gives none


@dataclass
class Decoded:
    """What one take gives: batches for the sample path, and samples rejected while decoding."""

    batches: list[SampleBatch] = field(default_factory=list)
    rejected: dict[str, int] = field(default_factory=dict)  # reason -> samples
    publish_ns: np.ndarray | None = None  # (m,) header stamps of the messages (the MCAP publish time)
    samples: int = 0  # speed samples the messages carried
    lost_samples_in_gaps: int = 0  # chunk stamps that skip samples (SpeedChunk)
    lost_chunks_by_sequence: int = 0  # SpeedChunk.sequence gaps


class SpeedInput:
    """One subscribed topic of one kind (subclasses: the kinds)."""

    kind = ""
    type_name = ""  # ROS type name, pkg/msg/Type
    one_status_per_chunk = False

    def __init__(self, topic: str, config):
        self.topic = topic
        self.config = config

    def message_class(self):
        """The rclpy message class (imported here: the decoding itself needs no ROS)."""
        pkg, _, name = self.type_name.split("/")
        return getattr(importlib.import_module(f"{pkg}.msg"), name)

    def decode(self, taken: Taken) -> Decoded:  # pragma: no cover - abstract
        raise NotImplementedError

    def _deserialize(self, payloads: list[bytes]) -> list:
        from rclpy.serialization import deserialize_message

        cls = self.message_class()
        return [deserialize_message(p, cls) for p in payloads]  # one per message (chunks, joint states): not per sample


class Float64Input(SpeedInput):
    kind = "float64"
    type_name = "std_msgs/msg/Float64"

    def __init__(self, topic: str, config, member: str):
        super().__init__(topic, config)
        self.member = member

    def decode(self, taken: Taken) -> Decoded:
        values = cdr.float64_values(taken.payloads) * UNIT_TO_RAD_S[self.config.speed_units.lower()]
        batch = SampleBatch(self.topic, {self.member: values}, taken.received_ns)
        return Decoded([batch], samples=values.size)


class JointStateInput(SpeedInput):
    kind = "joint_state"
    type_name = "sensor_msgs/msg/JointState"

    def __init__(self, topic: str, config):
        super().__init__(topic, config)
        self.last_stamp_ns: int | None = None

    def decode(self, taken: Taken) -> Decoded:
        msgs = self._deserialize(taken.payloads)
        factor = UNIT_TO_RAD_S[self.config.joint_state_units.lower()]
        out = Decoded(publish_ns=np.array([_header_ns(m.header) for m in msgs], dtype=np.int64), samples=len(msgs))
        rows = []  # (members, values, stamp) of the usable messages
        for msg, received in zip(msgs, taken.received_ns.tolist(), strict=True):
            values, reason = self._velocities(msg, factor)
            if reason:
                out.rejected[reason] = out.rejected.get(reason, 0) + 1
                continue
            rows.append((tuple(values), values, _header_ns(msg.header), received))
        # stamp_backwards: a non-zero stamp older than the newest before it (rejected ones never are the newest)
        newest = -1 if self.last_stamp_ns is None else self.last_stamp_ns
        backwards = []
        for _, _, stamp, _ in rows:
            backwards.append(bool(stamp) and stamp < newest)
            if stamp:
                newest = max(newest, stamp)
        if newest >= 0:
            self.last_stamp_ns = newest
        start = 0
        while start < len(rows):  # consecutive messages with the same joints: one batch
            end = start
            while end < len(rows) and rows[end][0] == rows[start][0]:
                end += 1
            part = rows[start:end]
            out.batches.append(
                SampleBatch(
                    self.topic,
                    {m: np.array([r[1][m] for r in part]) for m in part[0][0]},
                    np.array([r[2] or r[3] for r in part], dtype=np.int64),
                    reasons=np.where(backwards[start:end], "stamp_backwards", ""),
                )
            )
            start = end
        return out

    def _velocities(self, msg, factor: float) -> tuple[dict, str]:
        """The configured joints' velocities [rad/s] by member, or the reason the message has none usable."""
        names = list(msg.name)
        values, missing_velocity = {}, False
        for member in MEMBERS:
            joint = self.config.joint(member)
            if joint and joint in names:
                i = names.index(joint)
                if i >= len(msg.velocity):
                    missing_velocity = True
                else:
                    values[member] = float(msg.velocity[i]) * factor
        return values, ("missing_velocity" if missing_velocity else ("" if values else "missing_joint"))


def _chunk_times(first_ns: int, n: int, rate_hz: float) -> np.ndarray:
    return first_ns + np.rint(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)


class SpeedChunkInput(SpeedInput):
    kind = "speed_chunk"
    type_name = "gear_dynamics_msgs/msg/SpeedChunk"
    one_status_per_chunk = True

    def __init__(self, topic: str, config):
        super().__init__(topic, config)
        self.next_sequence: int | None = None
        self.next_stamp_ns: float | None = None  # where the next chunk's first sample is due
        self.last_sample_ns: int | None = None

    def decode(self, taken: Taken) -> Decoded:
        msgs = self._deserialize(taken.payloads)
        out = Decoded(publish_ns=np.array([_header_ns(m.header) for m in msgs], dtype=np.int64))
        parts = []  # (member, rad/s, times) per usable chunk
        for msg in msgs:
            samples = np.asarray(msg.samples, dtype=float)
            out.samples += samples.size
            self._count_gaps(msg, samples.size, out)
            member, unit, rate = str(msg.member).strip().lower(), str(msg.unit).strip().lower(), float(msg.sample_rate_hz)
            if member not in MEMBERS or unit not in UNIT_TO_RAD_S or not (math.isfinite(rate) and rate > 0):
                out.rejected["bad_chunk"] = out.rejected.get("bad_chunk", 0) + samples.size
                continue
            parts.append((member, samples * UNIT_TO_RAD_S[unit], _chunk_times(_header_ns(msg.header), samples.size, rate)))
        out.batches = self._batches(parts)
        return out

    def _count_gaps(self, msg, n: int, out: Decoded) -> None:
        seq = int(msg.sequence)
        if self.next_sequence is not None and seq > self.next_sequence:
            out.lost_chunks_by_sequence += seq - self.next_sequence
        self.next_sequence = seq + 1
        rate = float(msg.sample_rate_hz)
        if not (math.isfinite(rate) and rate > 0):
            return
        stamp = _header_ns(msg.header)
        if self.next_stamp_ns is not None:
            gap = (stamp - self.next_stamp_ns) * rate * 1e-9
            if gap >= 0.5:
                out.lost_samples_in_gaps += int(round(gap))
        self.next_stamp_ns = stamp + n * 1e9 / rate

    def _batches(self, parts) -> list[SampleBatch]:
        batches = []
        start = 0
        while start < len(parts):  # consecutive chunks of the same member: one batch, one group per chunk
            end = start
            while end < len(parts) and parts[end][0] == parts[start][0]:
                end += 1
            chunk = parts[start:end]
            times = np.concatenate([p[2] for p in chunk])
            newest = np.maximum.accumulate(
                np.concatenate([[self.last_sample_ns if self.last_sample_ns is not None else -1], times])
            )
            reasons = np.where(times < newest[:-1], "stamp_backwards", "")
            if times.size:
                self.last_sample_ns = int(newest[-1])
            group = np.repeat(np.arange(len(chunk)), [p[1].size for p in chunk])
            batches.append(SampleBatch(self.topic, {chunk[0][0]: np.concatenate([p[1] for p in chunk])}, times, group, reasons))
            start = end
        return batches


def continued_starts(next_ns: float | None, sizes: np.ndarray, received_ns: np.ndarray, rate_hz: float):
    """First-sample times [ns] of unstamped chunks (plain arrays) and where the next one is due.

    Each chunk continues the previous one at the rate; one that arrives more than half its own
    duration later than that starts again at its reception time minus its duration."""
    period_ns = 1e9 / rate_hz
    firsts = []
    for n, received in zip(np.asarray(sizes).tolist(), np.asarray(received_ns).tolist(), strict=True):  # per chunk
        from_reception = received - (n - 1) * period_ns
        if next_ns is None or from_reception > next_ns + 0.5 * n * period_ns:
            next_ns = from_reception  # a new run: the chunk ends when it was received
        firsts.append(next_ns)
        next_ns += n * period_ns
    return firsts, next_ns


class ArrayInput(SpeedInput):
    """std_msgs/Float64MultiArray or Float32MultiArray chunks; member, rate and unit are parameters."""

    one_status_per_chunk = True

    def __init__(self, topic: str, config):
        super().__init__(topic, config)
        self.member = config.array_member
        self.rate_hz = float(config.array_rate_hz)
        self.next_ns: float | None = None  # when the next sample is due (the run continues)

    def decode(self, taken: Taken) -> Decoded:
        msgs = self._deserialize(taken.payloads)
        data = [np.asarray(m.data, dtype=float) for m in msgs]
        sizes = np.array([d.size for d in data], dtype=np.int64)
        firsts, self.next_ns = continued_starts(self.next_ns, sizes, taken.received_ns, self.rate_hz)
        values = np.concatenate(data) if data else np.zeros(0)
        times = np.concatenate(
            [_chunk_times(int(round(f)), n, self.rate_hz) for f, n in zip(firsts, sizes.tolist(), strict=True)]
        )
        group = np.repeat(np.arange(len(data)), sizes)
        factor = UNIT_TO_RAD_S[self.config.array_units.lower()]
        batch = SampleBatch(self.topic, {self.member: values * factor}, times.astype(np.int64), group)
        return Decoded([batch] if values.size else [], samples=int(values.size))


class Float64ArrayInput(ArrayInput):
    kind = "float64_array"
    type_name = "std_msgs/msg/Float64MultiArray"


class Float32ArrayInput(ArrayInput):
    kind = "float32_array"
    type_name = "std_msgs/msg/Float32MultiArray"


#: kind -> class: the one place a new kind of input goes (and node_inputs below, for its parameters)
INPUT_KINDS = {cls.kind: cls for cls in (Float64Input, JointStateInput, SpeedChunkInput, Float64ArrayInput, Float32ArrayInput)}


def node_inputs(config) -> list[SpeedInput]:
    """The inputs the node's parameters configure, in a fixed order."""
    out: list[SpeedInput] = []
    for member in MEMBERS:
        if config.speed_topic(member):
            out.append(Float64Input(config.speed_topic(member), config, member))
    if config.joint_state_topic:
        out.append(JointStateInput(config.joint_state_topic, config))
    if config.speed_chunk_topic:
        out.append(SpeedChunkInput(config.speed_chunk_topic, config))
    if config.array_topic:
        kind = {"float64": Float64ArrayInput, "float32": Float32ArrayInput}[config.array_type]
        out.append(kind(config.array_topic, config))
    return out


# --------------------------------------------------------------------------------------
# Losses before the node
# --------------------------------------------------------------------------------------

#: a jump of the publication sequence number larger than this is a new publisher, not a loss
SEQUENCE_WINDOW = 1_000_000


@dataclass
class LossCounter:
    """Messages and samples of one topic that never reached the node, from sequence numbers and gaps."""

    topic: str
    chunked: bool = False  # SpeedChunk: its own sequence and stamps tell losses on every distro
    messages: int = 0  # taken
    samples: int = 0  # carried by those messages
    lost_messages: int = 0
    lost_samples: int = 0
    sequence_known: bool = False  # the rmw gave publication sequence numbers
    _expected: dict = field(default_factory=dict)  # publisher -> next sequence number

    def add(self, taken: Taken, decoded: Decoded, samples_per_message: float) -> int:
        """Count one take; returns the samples newly found lost."""
        self.messages += len(taken.payloads)
        self.samples += decoded.samples
        lost_msgs = self._sequence_gaps(taken)
        lost_msgs = max(lost_msgs, decoded.lost_chunks_by_sequence)
        if decoded.lost_samples_in_gaps:
            lost = decoded.lost_samples_in_gaps
        else:
            lost = int(round(lost_msgs * samples_per_message))
        self.lost_messages += lost_msgs
        self.lost_samples += lost
        return lost

    def _sequence_gaps(self, taken: Taken) -> int:
        if taken.sequence is None:
            return 0
        self.sequence_known = True
        seq = np.asarray(taken.sequence, dtype=np.int64)
        if taken.publisher is None:  # Jazzy: sequence numbers without the publisher's GID
            return self._gaps_without_publisher(seq)
        lost = 0
        keys = taken.publisher
        distinct = set(keys)
        for key in distinct:  # publishers on the topic: one or a few
            s = seq if len(distinct) == 1 else seq[[k == key for k in keys]]
            lost += self._gaps(s, key)
        return lost

    def _gaps(self, s: np.ndarray, key) -> int:
        """Lost messages of one publisher: steps of more than one; a step back (a restarted publisher) starts again."""
        expected = self._expected.get(key, int(s[0]))
        self._expected[key] = int(s[-1]) + 1
        if s.size == 1:  # a message at a time (the node at per-message rates): the same rule in ints
            return max(int(s[0]) - expected, 0)
        step = s - np.concatenate([[expected - 1], s[:-1]])
        return int(np.sum(step[step > 1] - 1))

    def _gaps_without_publisher(self, seq: np.ndarray) -> int:
        """One publisher (the usual case): vectorised. Interleaved sequences (several publishers on the
        topic, no GID to tell them apart): each number continues the stream it fits best, the
        closest expected number at or below it within SEQUENCE_WINDOW, or starts a new stream."""
        streams = self._expected
        if len(streams) <= 1:
            previous = np.concatenate([[streams.get(None, seq[0]) - 1], seq[:-1]])
            step = seq - previous
            if np.all((step >= 1) & (step <= SEQUENCE_WINDOW)):
                return self._gaps(seq, None)
        lost = 0
        for v in seq.tolist():  # interleaved publishers only: per message
            fits = [(e, k) for k, e in streams.items() if e <= v < e + SEQUENCE_WINDOW]
            if fits:
                e, k = max(fits)
                lost += v - e
            else:
                k = max((kk for kk in streams if isinstance(kk, int)), default=0) + 1 if streams else None
                if len(streams) >= 8:  # forget the stream heard from least recently
                    streams.pop(next(iter(streams)))
            streams.pop(k, None)
            streams[k] = v + 1  # (re-inserted: the dict's order is the order last heard)
        return lost

    def as_dict(self) -> dict:
        return {
            "messages": self.messages,
            "samples": self.samples,
            "lost_messages": self.lost_messages,
            "lost_samples": self.lost_samples,
            "detection": "publication sequence numbers"
            if self.sequence_known
            else ("chunk sequence and stamps" if self.chunked else "none: the rmw gives no sequence numbers"),
        }
