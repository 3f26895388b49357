"""The node listens to the gearbox: measured vibration against the model, without ROS.

One :class:`VibrationListener` holds, for every vibration channel, the chunk checks and
stream assembly (``vibration``), the computed order tracking and waterfall (``orders``) and
the cut curves that the identification reads (``identify``), all against one gear-set model
and one measured member's speed. The ROS node and the bag replay drive it the same way:

    listener = VibrationListener(model, [ChannelConfig("ring_radial", "m/s^2", 20000.0)], member="sun")
    listener.add_speed(times_s, speed_rad_s)           # accepted speed samples, in batches
    verdict = listener.add_chunk("ring_radial", t0, rate, unit, samples)   # never raises on content
    blocks = listener.process()                        # {channel: OrderBlocks} completed since last call
    report = listener.identify()                       # {channel: MatchReport}
    listener.summary()                                 # plain dict for summary.json

Live and bulk give the same numbers: the frames and blocks sit at fixed places (sample
counts within a run, angles from the first speed sample), whatever the sizes of the pieces
fed in (test_listening). Memory is bounded: blocks are handed out and only their binned
cut curves kept (per bin of mesh frequency, not per block).
"""

from __future__ import annotations

import math

import numpy as np

from ..model.gearset_model import GearSetModel
from .identify import (
    CutAccumulator,
    IdentificationConfig,
    MatchReport,
    ObservedResonance,
    find_resonances,
    match_resonances,
    predicted_pairs,
)
from .orders import OrderBlocks, OrderTracker, OrderTrackingConfig
from .vibration import ChannelConfig, ChannelStream, ChunkVerdict


class ChannelAnalysis:
    """One channel: its stream, its order tracker and its cut curves."""

    def __init__(
        self,
        model: GearSetModel,
        config: ChannelConfig,
        member: str,
        tracking: OrderTrackingConfig,
        identification: IdentificationConfig,
    ):
        self.config = config
        self.stream = ChannelStream(config)
        self.tracker = OrderTracker(model, member, config.sample_rate_hz, tracking)
        self.cuts = CutAccumulator(self.tracker.harmonic, identification.frequency_step)
        self.placement = config.placement()
        self.pairs = predicted_pairs(model, self.placement)
        self.blocks = 0

    @property
    def band_hz(self) -> float:
        return self.tracker.config.band_limit * self.config.sample_rate_hz

    def take(self, blocks: OrderBlocks) -> OrderBlocks:
        self.cuts.add(blocks)
        self.blocks += blocks.size
        return blocks


class VibrationListener:
    """Every vibration channel of a rig against one model (module docstring)."""

    def __init__(
        self,
        model: GearSetModel,
        channels: list[ChannelConfig],
        member: str = "sun",
        tracking: OrderTrackingConfig | None = None,
        identification: IdentificationConfig | None = None,
    ):
        if not channels:
            raise ValueError("vibration channels: none given (allowed: one or more channels)")
        names = [c.name for c in channels]
        if len(set(names)) != len(names):
            raise ValueError(f"vibration channels: a channel name is given twice ({', '.join(names)})")
        self.model = model
        self.member = member
        self.tracking = tracking or OrderTrackingConfig()
        self.identification = identification or IdentificationConfig()
        self.channels = {c.name: ChannelAnalysis(model, c, member, self.tracking, self.identification) for c in channels}
        self.unknown_channel_chunks = 0

    # ------------------------------------------------------------------ input

    def add_speed(self, times_s, speed_rad_s) -> None:
        """Accepted speed samples of the measured member [rad/s] (the node's speed checks passed them)."""
        for ch in self.channels.values():
            ch.tracker.add_speed(times_s, speed_rad_s)

    def add_chunk(self, channel: str, start_s: float, sample_rate_hz: float, unit: str, samples) -> ChunkVerdict:
        """One chunk of one channel; a bad chunk is counted by reason, never raised."""
        ch = self.channels.get(channel)
        if ch is None:
            self.unknown_channel_chunks += 1
            return ChunkVerdict("unknown_channel", 0, None)
        verdict = ch.stream.add(start_s, sample_rate_hz, unit, samples)
        if verdict.run is not None:
            ch.tracker.add_run(verdict.run)
        return verdict

    def add_chunks(self, channel: str, start_s, sample_rate_hz, units, samples: np.ndarray, offsets) -> None:
        """Chunks of one channel, samples[offsets[i] : offsets[i + 1]], as add_chunk one by one would
        take them (the same counts and samples; ChannelStream.add_chunks), for a replay."""
        ch = self.channels.get(channel)
        if ch is None:
            self.unknown_channel_chunks += len(start_s)
            return
        for run in ch.stream.add_chunks(start_s, sample_rate_hz, units, samples, offsets):
            ch.tracker.add_run(run)

    def feed(self, chunks, times_s, speed_rad_s, process_every: int = 1) -> None:
        """Chunks in time order (objects with channel, start_s, sample_rate_hz, unit, samples),
        each after the speed samples up to its last sample, as a live node receives them;
        process() every ``process_every`` chunks, flush() at the end."""
        t = np.asarray(times_s, dtype=float)
        w = np.asarray(speed_rad_s, dtype=float)
        fed = 0
        for i, c in enumerate(chunks):
            upto = int(np.searchsorted(t, c.start_s + len(c.samples) / c.sample_rate_hz, side="right"))
            self.add_speed(t[fed:upto], w[fed:upto])
            fed = max(fed, upto)
            self.add_chunk(c.channel, c.start_s, c.sample_rate_hz, c.unit, c.samples)
            if (i + 1) % process_every == 0:
                self.process()
        self.add_speed(t[fed:], w[fed:])
        self.flush()

    # ------------------------------------------------------------------ processing

    def process(self) -> dict[str, OrderBlocks]:
        """Blocks completed since the last call, per channel (also added to the cut curves)."""
        return {name: ch.take(ch.tracker.process()) for name, ch in self.channels.items()}

    def flush(self) -> dict[str, OrderBlocks]:
        """End of data: the last frames and blocks too."""
        return {name: ch.take(ch.tracker.flush()) for name, ch in self.channels.items()}

    def resonances(self, include_rejected: bool = False) -> dict[str, list[ObservedResonance]]:
        return {
            name: find_resonances(ch.cuts.curves(), self.identification, ch.placement.quantity, include_rejected)
            for name, ch in self.channels.items()
        }

    def identify(self) -> dict[str, MatchReport]:
        """The measured-versus-predicted table of every channel, from the cut curves so far."""
        out = {}
        for name, ch in self.channels.items():
            curves = ch.cuts.curves()
            observed = find_resonances(curves, self.identification, ch.placement.quantity)
            out[name] = match_resonances(observed, ch.pairs, self.identification, curves, ch.band_hz)
        return out

    # ------------------------------------------------------------------ reporting

    def diagnostics(self) -> dict[str, dict]:
        """Per channel: chunk counts by reason, samples not resampled by reason, blocks (for /diagnostics)."""
        out = {}
        for name, ch in self.channels.items():
            d = ch.stream.diagnostics()
            d["samples_not_resampled_by_reason"] = dict(ch.tracker.losses)
            d["blocks"] = ch.blocks
            d["blocks_skipped"] = ch.tracker.blocks_skipped
            out[name] = d
        out_unknown = self.unknown_channel_chunks
        if out_unknown:
            out["_unknown_channel"] = {"chunks": out_unknown}
        return out

    def summary(self) -> dict:
        """Everything summary.json holds about vibration (plain types)."""
        reports = self.identify()
        channels = {}
        for name, ch in self.channels.items():
            tr = ch.tracker
            channels[name] = {
                "sensor": {
                    "member": ch.placement.member,
                    "angle_rad": ch.placement.angle_rad,
                    "direction": ch.placement.direction,
                    "quantity": ch.placement.quantity,
                    "unit": ch.placement.unit,
                },
                "order_tracking": {
                    "reference": tr.reference,
                    "mesh_order": tr.mesh_order,
                    "carrier_order": tr.carrier_order,
                    "samples_per_revolution": tr.samples_per_rev,
                    "block_revolutions": tr.block_revolutions,
                    "overlap": tr.config.overlap,
                    "window": tr.config.window,
                    "order_resolution": 1.0 / tr.block_revolutions,
                    "tracked_orders": tr.orders.tolist(),
                    "anti_alias_transition_hz": tr.transition_hz,
                    "slowest_analysable_speed_rpm": tr.min_speed_rpm / tr.reference_per_member,
                    "band_limit_hz": ch.band_hz,
                },
                "diagnostics": self.diagnostics()[name],
                **_plain(reports[name].as_dict()),
            }
        return {"member": self.member, "channels": channels}

    def waterfall(self, channel: str):
        """(mesh frequency of each row [Hz], frequency [Hz], amplitude (rows, frequencies)) of a channel."""
        return self.channels[channel].tracker.waterfall.image()


def _plain(value):
    """NaN and infinity as None, numpy scalars as Python numbers: JSON without surprises."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value
