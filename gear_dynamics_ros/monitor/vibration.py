"""Vibration chunks in: the checks each chunk passes and the assembly of each channel's stream.

A DAQ bridge publishes a channel as chunks (time of the first sample, sample rate, unit,
samples). :class:`ChannelStream` checks every chunk, converts its samples to SI, and joins
the good ones into contiguous *runs* (a run is a stretch with no sample missing). It never
raises on a bad chunk: it counts it by reason and goes on. In this order:

``empty``        no samples                                        dropped
``wrong_unit``   a unit that is not the channel's kind of quantity  dropped
``wrong_rate``   a sample rate other than the channel's             dropped
``nan``          any sample NaN or infinite (bridges mark lost samples so)  dropped
``clipped``      any |sample| at or beyond the channel's full scale  dropped
``late``         every sample older than the run's next sample      dropped
``overlapping``  starts before the run's next sample, ends after    the new part is kept
``gapped``       starts later than the run's next sample            kept: a new run starts

A chunk whose first sample is within ``stamp_tolerance_s`` of where the run's next sample
falls continues the run, and its samples are placed by counting (the DAQ's sample clock is
steadier than chunk stamps taken on reception). A dropped chunk also ends the run (its
samples are missing), but the chunk after it is not counted as gapped when it follows the
dropped one. Everything is vectorised over the samples of a chunk; a chunk costs a few
array passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..model.gearset_file import GearSetError, parse_quantity
from ..model.sensor import SensorPlacement

CHUNK_REASONS = ("empty", "wrong_unit", "wrong_rate", "nan", "clipped", "late", "overlapping", "gapped")
#: reasons for which a chunk is not used at all
DROPPED_REASONS = ("empty", "wrong_unit", "wrong_rate", "nan", "clipped", "late")
#: kinds of quantity a channel may carry: name -> SI unit
QUANTITIES = {"acceleration": "m/s^2", "force": "N", "velocity": "m/s", "displacement": "m"}
#: the gearset_file dimension of each quantity (its parse_quantity converts the units)
_DIMENSION = {"acceleration": "acceleration", "force": "force", "velocity": "velocity", "displacement": "length"}
#: standard gravity [m/s²]: accelerometer data sheets write "g" for it (pint's g is the gram)
STANDARD_GRAVITY = 9.80665


@lru_cache(maxsize=256)
def unit_scale(unit: str) -> tuple[str, float]:
    """(quantity, factor to SI) of a unit text such as 'm/s^2', 'g', 'mm/s^2', 'N', 'kN'.

    ValueError naming the unit and the quantities allowed if it is none of them."""
    text = str(unit).strip()
    if text in ("g", "G", "g_n", "gn"):
        return "acceleration", STANDARD_GRAVITY
    for quantity in QUANTITIES:
        try:
            return quantity, parse_quantity(f"1 {text}", "unit", _DIMENSION[quantity])
        except GearSetError:
            continue
    allowed = ", ".join(f"{q} ({si})" for q, si in QUANTITIES.items())
    raise ValueError(
        f"unit: {unit!r} is not a unit of any quantity a channel may carry (allowed: {allowed}; 'g' = 9.80665 m/s^2)"
    )


@dataclass(frozen=True)
class ChannelConfig:
    """One vibration channel as the node's parameters describe it."""

    name: str
    unit: str  # the unit the channel's samples are given in, e.g. "m/s^2", "g", "N"
    sample_rate_hz: float
    # where the sensor is, for the model's predictions of what it sees (model/sensor.py)
    angle_rad: float = 0.0  # position on the housing, model frame (from +x, counter-clockwise seen from +z)
    direction: str = "radial"  # radial | tangential | axial
    member: str = "ring"  # the central member whose housing or bearing housing it sits on
    radius_m: float = 0.0  # distance from the axis (tangential and axial motion sensors)
    mount: str = "housing"  # housing (fixed) | carrier (turns with a turning carrier)
    #: the DAQ's input range in ``unit``: a sample with |x| >= this is clipped; 0 = unknown, not checked
    full_scale: float = 0.0
    #: a chunk stamped within this of the run's next sample continues the run [s]
    stamp_tolerance_s: float = 0.002
    #: relative difference from sample_rate_hz still taken as the channel's rate
    rate_tolerance: float = 1e-6

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"channel name: {self.name!r} is not allowed (allowed: a non-empty text)")
        unit_scale(self.unit)  # raises, naming the unit
        checks = (
            ("sample_rate_hz", self.sample_rate_hz, 1.0, 1e7),
            ("angle_rad", self.angle_rad, -2 * math.pi, 2 * math.pi),
            ("full_scale", self.full_scale, 0.0, 1e12),
            ("stamp_tolerance_s", self.stamp_tolerance_s, 0.0, 10.0),
            ("rate_tolerance", self.rate_tolerance, 0.0, 0.1),
        )
        for name, value, low, high in checks:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (low <= value <= high):
                raise ValueError(f"channel {self.name} {name}: {value!r} is out of range (allowed: {low:g} to {high:g})")
        self.placement()  # raises, naming the field

    def placement(self) -> SensorPlacement:
        """The sensor as model/sensor.py describes it (a force channel: the support's force)."""
        quantity = "support_force" if self.quantity == "force" else self.quantity
        try:
            return SensorPlacement(self.member, self.angle_rad, self.direction, quantity, self.radius_m, self.mount)
        except ValueError as exc:
            raise ValueError(f"channel {self.name}: {exc}") from None

    @property
    def quantity(self) -> str:
        return unit_scale(self.unit)[0]

    @property
    def si_unit(self) -> str:
        return QUANTITIES[self.quantity]


def _in_si(x: np.ndarray, scale: float) -> np.ndarray:
    """Samples in SI: floating point kept as it is (float32 stays float32), integers as double."""
    if scale == 1.0 and x.dtype.kind == "f":
        return x
    return x * scale if x.dtype.kind == "f" else x.astype(np.float64) * scale


@dataclass
class Run:
    """Samples of one channel without a gap: sample i is at start_s + (first + i) / rate."""

    number: int  # runs counted from 0 in this stream
    start_s: float  # time of the run's sample 0
    sample_rate_hz: float
    first: int  # index in the run of samples[0]
    samples: np.ndarray  # SI, floating point (float32 stays float32)


@dataclass
class ChunkVerdict:
    reason: str  # "" (a clean continuation or the first chunk) or a CHUNK_REASONS entry
    used: int  # samples that went into the stream
    run: Run | None  # the samples added (None when none were)


@dataclass
class ChannelStream:
    """Checks and joins one channel's chunks; counts what it refuses, by reason."""

    config: ChannelConfig
    counts: dict = field(default_factory=lambda: dict.fromkeys(CHUNK_REASONS, 0))
    dropped_samples: dict = field(default_factory=lambda: dict.fromkeys(CHUNK_REASONS, 0))
    chunks: int = 0
    samples: int = 0  # samples that went into the stream
    runs: int = 0
    _next_s: float | None = None  # where the next sample is due
    _in_run: bool = False  # a chunk at _next_s continues the current run
    _run_start: float = 0.0
    _run_length: int = 0  # samples in the current run so far

    def add(self, start_s: float, sample_rate_hz: float, unit: str, samples) -> ChunkVerdict:
        """One chunk; never raises on its content (the verdict says what became of it)."""
        self.chunks += 1
        cfg = self.config
        x = np.asarray(samples)
        n = int(x.size)
        reason = self._content_reason(start_s, sample_rate_hz, unit, x)
        if not reason:
            x = x.reshape(-1)
            x = _in_si(x, unit_scale(str(unit))[1])
            if cfg.full_scale > 0:
                if max(-float(x.min()), float(x.max())) >= self._full_scale_si():
                    reason = "clipped"
        if reason:
            return self._drop(reason, n, start_s)
        start_s = float(start_s)
        rate = cfg.sample_rate_hz
        if self._next_s is None:
            return self._new_run(start_s, x, "")
        offset = start_s - self._next_s
        if offset > cfg.stamp_tolerance_s:
            return self._new_run(start_s, x, "gapped")
        if offset < -cfg.stamp_tolerance_s:
            skip = int(round(-offset * rate))
            if skip >= n:
                return self._drop("late", n, None)
            self.dropped_samples["overlapping"] += skip
            x, reason = x[skip:], "overlapping"
        if not self._in_run:  # the run ended at a dropped chunk: the next one starts where it is due
            return self._new_run(self._next_s, x, reason)
        return self._append(x, reason)

    def add_chunks(self, start_s: np.ndarray, sample_rate_hz: np.ndarray, units, samples: np.ndarray, offsets) -> list[Run]:
        """Chunks i = 0 .. k-1, samples[offsets[i] : offsets[i + 1]], exactly as :meth:`add` one by
        one would take them (the same counts, runs and samples), for a replay: each stretch of
        clean continuations of the current run is checked as arrays and added as one Run; the
        other chunks go through :meth:`add`. Returns the Run pieces added, in order."""
        start_s = np.asarray(start_s, dtype=float)
        rate = np.asarray(sample_rate_hz, dtype=float)
        units = np.asarray(units, dtype=object)
        offsets = np.asarray(offsets, dtype=np.int64)
        pieces: list[Run] = []
        i, k = 0, start_s.size
        while i < k:
            j = i + (self._clean_continuations(start_s[i:], rate[i:], units[i:], samples, offsets[i:]) if self._in_run else 0)
            if j > i:
                pieces.append(self._append_chunks(samples[offsets[i] : offsets[j]], str(units[i]), j - i))
                i = j
            if i < k:
                verdict = self.add(start_s[i], rate[i], units[i], samples[offsets[i] : offsets[i + 1]])
                if verdict.run is not None:
                    pieces.append(verdict.run)
                i += 1
        return pieces

    def _clean_continuations(self, start_s, rate, units, samples: np.ndarray, offsets) -> int:
        """How many of the chunks from the first on :meth:`add` would take as clean continuations
        of the current run: the same tests, as arrays (a unit other than the first chunk's ends the stretch)."""
        cfg = self.config
        try:
            quantity, scale = unit_scale(str(units[0]))
        except ValueError:
            return 0
        if quantity != cfg.quantity or samples.dtype.kind not in "fiu":
            return 0
        counts = np.diff(offsets)
        before = self._run_length + np.concatenate([[0], np.cumsum(counts[:-1])])
        # where each chunk's first sample is due, as add() computes it: run start + length so far / rate
        offset = start_s - (self._run_start + before / cfg.sample_rate_hz)
        ok = (
            (counts > 0)
            & (units == units[0])
            & np.isfinite(start_s)
            & np.isfinite(rate)
            & (np.abs(rate - cfg.sample_rate_hz) <= cfg.rate_tolerance * cfg.sample_rate_hz)
            & (offset <= cfg.stamp_tolerance_s)
            & (offset >= -cfg.stamp_tolerance_s)
        )
        n = int(np.argmin(ok)) if not ok.all() else ok.size
        if n == 0:
            return 0
        # the stretch's samples, and each chunk's first sample in them (no chunk of these is empty)
        x, first = samples[offsets[0] : offsets[n]], offsets[:n] - offsets[0]
        if x.dtype.kind == "f":  # add()'s test: a NaN or infinite sample makes the sum in double non-finite
            finite = np.isfinite(np.add.reduceat(x, first, dtype=np.float64))
            n = int(np.argmin(finite)) if not finite.all() else n
        if n and cfg.full_scale > 0:
            x, first = x[: offsets[n] - offsets[0]], first[:n]
            x = _in_si(x, scale)
            peak = np.maximum(-np.minimum.reduceat(x, first), np.maximum.reduceat(x, first))
            clean = peak < self._full_scale_si()
            n = int(np.argmin(clean)) if not clean.all() else n
        return n

    def _append_chunks(self, x: np.ndarray, unit: str, chunks: int) -> Run:
        """Clean continuations of the current run (see _clean_continuations), as add() would append them."""
        self.chunks += chunks
        return self._append(_in_si(x, unit_scale(unit)[1]), "").run

    def _full_scale_si(self) -> float:
        return self.config.full_scale * unit_scale(self.config.unit)[1]

    def _content_reason(self, start_s, sample_rate_hz, unit, x: np.ndarray) -> str:
        cfg = self.config
        if x.size == 0:
            return "empty"
        try:
            quantity, _ = unit_scale(str(unit))
        except ValueError:
            return "wrong_unit"
        if quantity != cfg.quantity:
            return "wrong_unit"
        try:
            rate = float(sample_rate_hz)
            stamp = float(start_s)
        except (TypeError, ValueError):
            return "wrong_rate"
        if not (math.isfinite(stamp) and math.isfinite(rate)):
            return "wrong_rate"
        if abs(rate - cfg.sample_rate_hz) > cfg.rate_tolerance * cfg.sample_rate_hz:
            return "wrong_rate"
        if x.dtype.kind not in "fiu":
            return "nan"
        # one pass, no mask: the sum is NaN or infinite if any sample is (a finite sum of finite
        # samples cannot overflow a double: no DAQ reads 1e300)
        if x.dtype.kind == "f" and not math.isfinite(float(np.add.reduce(x.reshape(-1), dtype=np.float64))):
            return "nan"
        return ""

    def _drop(self, reason: str, n: int, start_s) -> ChunkVerdict:
        self.counts[reason] += 1
        self.dropped_samples[reason] += n
        if reason in ("late", "empty") or self._next_s is None:
            return ChunkVerdict(reason, 0, None)  # nothing of the stream is missing
        self._in_run = False  # samples are missing: the run ends here
        try:
            stamp = float(start_s)
        except (TypeError, ValueError):
            stamp = math.nan
        if math.isfinite(stamp) and abs(stamp - self._next_s) <= self.config.stamp_tolerance_s:
            self._next_s += n / self.config.sample_rate_hz  # its samples were due: the next chunk is no gap
        return ChunkVerdict(reason, 0, None)

    def _new_run(self, start_s: float, x: np.ndarray, reason: str) -> ChunkVerdict:
        self._run_start, self._run_length, self._in_run = start_s, 0, True
        self.runs += 1
        return self._append(x, reason)

    def _append(self, x: np.ndarray, reason: str) -> ChunkVerdict:
        if reason:
            self.counts[reason] += 1
        run = Run(self.runs - 1, self._run_start, self.config.sample_rate_hz, self._run_length, x)
        self._run_length += x.size
        self._next_s = self._run_start + self._run_length / self.config.sample_rate_hz
        self.samples += x.size
        return ChunkVerdict(reason, int(x.size), run)

    def diagnostics(self) -> dict:
        """Counts by reason (chunks and samples), as /diagnostics and summary.json report them."""
        return {
            "channel": self.config.name,
            "chunks": self.chunks,
            "samples_used": self.samples,
            "runs": self.runs,
            "chunks_by_reason": dict(self.counts),
            "samples_dropped_by_reason": dict(self.dropped_samples),
        }
