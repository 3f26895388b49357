"""The node's sample path without ROS: batches of speed samples in, resonance statuses out.

Whatever the input (one Float64 message, all the messages queued on a topic, a chunk of
10 kHz encoder samples, a JointState), the node hands the samples to :meth:`SamplePath.take`
as a :class:`SampleBatch`; it judges them (``SpeedFusion.judge``), evaluates the accepted
ones (``ResonanceMonitor.evaluate``), adds them to the band occupancy and the resonances
passed, counts them, and returns the statuses to publish as arrays (:class:`StatusBatch`).
Every step is vectorised over the batch and uses the same functions as the bag replay, so
the replay's bulk results equal the live ones.

Statuses: one per accepted sample, or, for a batch with ``group`` (chunks: one group per
chunk message), one per group that has an accepted sample: the sample of the group nearest
a resonance (smallest |margin|, the first on a tie), so the status carries the chunk's
highest level and no excursion into a band inside a chunk goes unreported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.kinematics import MEMBERS, RPM_PER_RAD_S
from .analysis import Analysis
from .resonance import Evaluation
from .speed_checks import IGNORED_HELD_AT_REST, REJECT_REASONS, SpeedFusion


@dataclass
class SampleBatch:
    """Speed samples of one source (a topic) in the order they were taken."""

    topic: str
    values: dict[str, np.ndarray]  # member -> (n,) rad/s; every sample of a batch carries the same members
    stamp_ns: np.ndarray  # (n,) int64: time of each sample [ns]
    group: np.ndarray | None = None  # (n,) non-decreasing chunk number: one status per group; None: one per sample
    reasons: np.ndarray | None = None  # (n,) reasons found while decoding ('' = none), e.g. stamp_backwards

    @property
    def size(self) -> int:
        return int(self.stamp_ns.size)


@dataclass
class StatusBatch:
    """The statuses of one batch, in order: arrays of k entries (fields of ResonanceStatus)."""

    stamp_ns: np.ndarray
    speeds: dict[str, np.ndarray]  # member -> rad/s used
    measured: list[str]
    evaluation: Evaluation  # mesh frequency, nearest resonance, margin, level, force, mesh
    level_changed: np.ndarray  # (k,) bool: level (or, out of OK, the mode) differs from the previous status

    @property
    def size(self) -> int:
        return int(self.stamp_ns.size)


@dataclass
class BatchResult:
    reasons: np.ndarray  # (n,) per sample: '' accepted, else the reason
    statuses: StatusBatch
    accepted_stamp_ns: np.ndarray | None = None  # (a,) every accepted sample (the tacho of the vibration listener)
    accepted_speeds: dict | None = None  # member -> (a,) rad/s used for them


@dataclass
class Counts:
    accepted: int = 0
    rejected: dict = field(default_factory=lambda: dict.fromkeys(REJECT_REASONS, 0))
    ignored: int = 0  # IGNORED_HELD_AT_REST
    statuses: int = 0

    def add_reasons(self, reasons: np.ndarray) -> None:
        ok = reasons == ""
        self.accepted += int(np.count_nonzero(ok))
        if ok.all():  # the usual case: no sort of the reasons
            return
        values, counts = np.unique(reasons[~ok], return_counts=True)
        for reason, count in zip(values.tolist(), counts.tolist(), strict=True):
            if reason == IGNORED_HELD_AT_REST:
                self.ignored += count
            else:
                self.rejected[reason] += count

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


class SamplePath:
    """Judges batches of samples with the model in service; see the module docstring."""

    def __init__(self, analysis: Analysis, fusion: SpeedFusion):
        self.analysis = analysis
        self.fusion = fusion
        self.counts = Counts()
        self._latest: tuple | None = None  # (statuses, index, monitor) of the latest status
        self._latest_described: dict | None = None
        self._last_level: tuple[int, int] | None = None  # (level, mode) of the latest status
        self._mode_numbers = np.array([r.number for r in analysis.monitor.resonances])

    def use(self, analysis: Analysis) -> None:
        """Put a new model in service (after a rebuild); the counts go on."""
        self.analysis = analysis
        self._mode_numbers = np.array([r.number for r in analysis.monitor.resonances])

    def reject(self, reason: str, n: int = 1) -> None:
        """Samples rejected before they had values (a JointState without the joint, ...)."""
        self.counts.rejected[reason] += n

    def take(self, batch: SampleBatch, now_mono: float) -> BatchResult:
        judged = self.fusion.judge(batch.values, now_mono, batch.reasons)
        self.counts.add_reasons(judged.reasons)
        ok = np.asarray(judged.accepted).reshape(-1).nonzero()[0]
        a = self.analysis
        stamp_ns = np.asarray(batch.stamp_ns, dtype=np.int64)[ok]
        ev = a.monitor.evaluate(judged.mesh_frequency_hz[ok])
        t_s = stamp_ns * 1e-9
        a.occupancy.add(t_s, ev)
        self._note_crossings(ev.mesh_frequency_hz, t_s)
        speeds = {m: np.asarray(judged.speeds[m], dtype=float)[ok] for m in MEMBERS}
        keep = np.arange(ok.size) if batch.group is None else nearest_per_group(batch.group[ok], ev.margin_percent)
        statuses = StatusBatch(
            stamp_ns[keep],
            {m: v[keep] for m, v in speeds.items()},
            judged.measured,
            ev.take(keep),
            self._level_changes(ev.level[keep], ev.resonance_index[keep]),
        )
        self.counts.statuses += statuses.size
        if statuses.size:  # described when asked for (diagnostics, once a second), not per batch
            self._latest, self._latest_described = (statuses, statuses.size - 1, a.monitor), None
        return BatchResult(judged.reasons, statuses, stamp_ns, speeds)

    @property
    def last_status(self) -> dict | None:
        """The latest status: monitor.describe's fields, its stamp and speeds (None before the first)."""
        if self._latest_described is None and self._latest is not None:
            self._latest_described = self._describe(*self._latest)
        return self._latest_described

    @property
    def last_level(self) -> int | None:
        """The level of the latest status (0 OK, 1 WARN, 2 ERROR; None before the first)."""
        return None if self._last_level is None else self._last_level[0]

    def _describe(self, s: StatusBatch, i: int, monitor) -> dict:
        d = monitor.describe(s.evaluation, i)
        d["stamp_ns"] = int(s.stamp_ns[i])
        d.update({f"{m}_speed_rad_s": float(s.speeds[m][i]) for m in MEMBERS})
        return d

    def _level_changes(self, levels: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Per status: its level differs from the previous status's, or, out of OK, its mode does."""
        if levels.size == 0:
            return np.zeros(0, dtype=bool)
        modes = self._mode_numbers[index]
        first = (-1, -1) if self._last_level is None else self._last_level
        prev_level = np.concatenate([[first[0]], levels[:-1]])
        prev_mode = np.concatenate([[first[1]], modes[:-1]])
        self._last_level = (int(levels[-1]), int(modes[-1]))
        return (levels != prev_level) | ((levels > 0) & (modes != prev_mode))

    def _note_crossings(self, f: np.ndarray, t_s: np.ndarray) -> None:
        """Append every critical mesh frequency passed between consecutive accepted samples."""
        a = self.analysis
        if f.size == 0:
            return
        if a.first_t is None:
            a.first_t = float(t_s[0])
        previous = np.concatenate([[f[0] if a.last_f is None else a.last_f], f[:-1]])
        a.last_f = float(f[-1])
        c = a.monitor.critical_hz  # ascending
        # critical frequencies in (lo, hi]: indices searchsorted(lo) .. searchsorted(hi) - 1
        first = np.searchsorted(c, np.minimum(previous, f), side="right")
        last = np.searchsorted(c, np.maximum(previous, f), side="right")
        member = a.model.input_member()
        per_rad_s = float(a.model.mesh_frequency_hz(member, 1.0))
        for k in np.flatnonzero(last > first).tolist():  # the crossings only, not every sample
            for i in range(int(first[k]), int(last[k])):
                r = a.monitor.resonances[i]
                a.crossings.append(
                    {
                        "mode": r.number,
                        "frequency_hz": r.frequency_hz,
                        "type": r.type,
                        "harmonic": r.harmonic,
                        "critical_mesh_frequency_hz": float(c[i]),
                        "input_member": member,
                        "input_speed_rpm": float(c[i]) / per_rad_s * RPM_PER_RAD_S,
                        "direction": "up" if f[k] > previous[k] else "down",
                        "time_s": float(t_s[k]),
                        "seconds_since_first_sample": float(t_s[k]) - a.first_t,
                    }
                )


def nearest_per_group(group: np.ndarray, margin_percent: np.ndarray) -> np.ndarray:
    """Indices keeping, of each group, the sample with the smallest |margin| (the first on a tie)."""
    if group.size == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.lexsort((np.arange(group.size), np.abs(margin_percent), group))
    first = np.ones(order.size, dtype=bool)
    first[1:] = group[order][1:] != group[order][:-1]
    return np.sort(order[first])


def monotonic_ns(stamps_ns: np.ndarray, last_ns: int | None) -> np.ndarray:
    """Stamps held at the previous value where they would step back: never decreasing, from ``last_ns`` on."""
    s = np.asarray(stamps_ns, dtype=np.int64)
    if s.size == 0:
        return s
    if last_ns is not None:
        s = np.maximum(s, np.int64(last_ns))
    return np.maximum.accumulate(s)
