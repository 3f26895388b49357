"""Computed order tracking: a vibration channel resampled at constant angle increments of the
reference (the measured member, or the carrier where it turns), order spectra per block,
order cuts at the mesh harmonics and their planet-pass sidebands, and a waterfall.
docs/listening.md states the method and its limits.

Method, per channel (everything vectorised; the Python loops run over batches of frames and
blocks, never over samples):

1. Angle. The speed samples are the tacho: kinematics.SpeedTrack integrates them to the
   reference's angle θ(t) (revolutions; speed linear between samples); where the carrier
   turns, its angle (Willis) makes every mesh harmonic and sideband a whole order. The time
   at each angle comes from a table of exact angles (kinematics.SpeedTrack.time_table).
2. Anti-alias filter and resampling. The run of samples is cut into frames of
   ``frame_samples`` at fixed places. Each frame is low-pass filtered with a Kaiser-windowed
   sinc of ``filter_half_length`` taps a side (``anti_alias_attenuation_db`` in the stop
   band, transition Δf ≈ (A - 7.95) f_s / (28.7 half_length)) whose cut-off follows the
   frame's speed: the stop band starts at or below the angle-domain Nyquist order S/2 at the
   frame's lowest speed, the pass band reaches the highest tracked order at its highest
   speed (a frame too slow for both is dropped and counted). Filtering and upsampling by U
   (so that the content sits below 0.12 of the upsampled rate) are one FFT product
   (overlap-save: exact linear convolution in the frame's interior). The filtered signal is
   then read at the instants t_j = θ⁻¹(j / S) by 4-point Lagrange interpolation (amplitude
   error at most 0.56 % at the band limit, 0.45 f_s with U = 4; 0.06 % at 0.25 f_s).
3. Blocks. The angle-domain samples are cut into blocks of ``block_revolutions`` B (S B
   samples) every B (1 - ``overlap``) revolutions, at fixed angles from the first speed
   sample, windowed (``window``). Per block: the order spectrum (peak amplitude per order
   bin of width 1/B), the order cut (the DFT at each tracked order exactly, so an order
   need not fall on a bin: mesh harmonics l m_o and, where the carrier turns, l m_o + n c_o,
   |n| <= sidebands), the local noise floor of each harmonic (rms amplitude of the order
   bins within ``noise_band_orders`` of its cluster, the tracked orders' main lobes left
   out), and the window-weighted mean mesh frequency, speed and time. At most one block is
   evaluated per ``min_block_interval_s``.
4. Waterfall. Frequency spectra of ``waterfall_block`` raw samples (back to back, Hann),
   averaged in power into rows of ``waterfall_mesh_step_hz`` of mesh frequency.

Incremental: ``add_speed`` and ``add_run`` take data as they come; ``process`` returns the
blocks completed since its last call. Frames and blocks sit at fixed places (sample counts
within a run, angles from the first speed sample), so feeding everything at once (replay)
or chunk by chunk (the node) gives the same blocks and numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..model.gearset_model import GearSetModel
from ..model.kinematics import MEMBERS, SpeedTrack, member_orders
from .vibration import Run

# scipy.fft and scipy.signal are imported where they are used, not here: the node loads this module
# at start with or without a channel, and `import scipy` alone is ~30 ms of it (scipy >= 1.15)

WINDOWS = ("hann", "hamming", "blackmanharris", "flattop", "boxcar")
#: half-width of each window's main lobe in bins (left out of the noise floor)
MAIN_LOBE_BINS = {"hann": 2, "hamming": 2, "blackmanharris": 4, "flattop": 5, "boxcar": 1}
#: the content must sit below this fraction of the upsampled rate for the Lagrange interpolation
INTERPOLATION_BAND = 0.12
MAX_UPSAMPLING = 5
#: frames filtered in one FFT call (bounded memory: about 200 kB per frame at U = 5)
FRAME_BATCH = 48
#: the signal arrays (run buffers, frames, angle-domain samples, blocks) are single precision: a
#: 24-bit DAQ's 144 dB fit in its 150 dB, and the FFTs and interpolation move half the bytes;
#: angles, times, speeds and the results are double
SIGNAL_DTYPE = np.float32
#: speed and time are kept on every MEAN_STRIDE-th angle sample (block means, block rate)
MEAN_STRIDE = 8
#: reasons for input samples that could not be resampled
RESAMPLE_LOSSES = ("too_slow", "no_speed")


@dataclass(frozen=True)
class OrderTrackingConfig:
    """Parameters of the order tracking (units in the names; docs/listening.md)."""

    #: block length in revolutions of the reference (the measured member, or the carrier where it turns);
    #: 0: 4 revolutions of the measured member, or 2 of a turning carrier (the least that separates
    #: sidebands one carrier order apart with a Hann window)
    block_revolutions: float = 0.0
    overlap: float = 0.75
    window: str = "hann"
    samples_per_revolution: int = 0  # 0: 16 x ceil(2.6 x highest tracked order / 16)
    harmonics: int = 0  # mesh harmonics tracked; 0: as many as the gear set's transmission error has
    sidebands: int = -1  # planet-pass sidebands each side; -1: the planet count where the carrier turns, else 0
    anti_alias_attenuation_db: float = 80.0
    filter_half_length: int = 512
    frame_samples: int = 4096
    noise_band_orders: float = 2.0
    max_speed_gap_s: float = 0.1
    max_speed_lag_s: float = 2.0
    #: at most one block is evaluated per this much time (the cut curves need no more at high speed)
    min_block_interval_s: float = 0.04
    waterfall_block: int = 2048
    waterfall_mesh_step_hz: float = 25.0
    #: an order is measured only while its frequency is below this fraction of the sample rate (the DAQ's
    #: anti-alias pass band; above it the cut is NaN)
    band_limit: float = 0.45
    keep_spectra: bool = False

    def __post_init__(self):
        checks = (
            ("block_revolutions", self.block_revolutions, 0.0, 1024.0),
            ("overlap", self.overlap, 0.0, 0.95),
            ("samples_per_revolution", self.samples_per_revolution, 0, 1 << 16),
            ("harmonics", self.harmonics, 0, 64),
            ("sidebands", self.sidebands, -1, 64),
            ("anti_alias_attenuation_db", self.anti_alias_attenuation_db, 20.0, 200.0),
            ("filter_half_length", self.filter_half_length, 16, 1 << 14),
            ("frame_samples", self.frame_samples, 256, 1 << 20),
            ("noise_band_orders", self.noise_band_orders, 0.1, 1000.0),
            ("max_speed_gap_s", self.max_speed_gap_s, 1e-4, 10.0),
            ("max_speed_lag_s", self.max_speed_lag_s, 0.0, 3600.0),
            ("min_block_interval_s", self.min_block_interval_s, 0.0, 10.0),
            ("waterfall_block", self.waterfall_block, 64, 1 << 20),
            ("waterfall_mesh_step_hz", self.waterfall_mesh_step_hz, 0.01, 1e5),
            ("band_limit", self.band_limit, 0.05, 0.5),
        )
        for name, value, low, high in checks:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (low <= value <= high):
                raise ValueError(f"order tracking {name}: {value!r} is out of range (allowed: {low:g} to {high:g})")
        for name in (
            "samples_per_revolution",
            "harmonics",
            "sidebands",
            "filter_half_length",
            "frame_samples",
            "waterfall_block",
        ):
            if int(getattr(self, name)) != getattr(self, name):
                raise ValueError(f"order tracking {name}: {getattr(self, name)!r} is not a whole number")
        if self.window not in WINDOWS:
            raise ValueError(f"order tracking window: {self.window!r} is not allowed (allowed: {', '.join(WINDOWS)})")


@dataclass
class OrderBlocks:
    """Results of analysis blocks (one row each), SI units."""

    orders: np.ndarray  # (n_orders,) tracked orders of the reference's revolution (OrderTracker.reference)
    harmonic: np.ndarray  # (n_orders,) l of each tracked order
    sideband: np.ndarray  # (n_orders,) n of each tracked order (l m_o + n c_o)
    index: np.ndarray  # (B,) block number (block b starts at b x hop revolutions)
    time_s: np.ndarray  # (B,) window-weighted mean time
    mesh_frequency_hz: np.ndarray  # (B,) window-weighted mean mesh frequency
    speed_rpm: np.ndarray  # (B,) window-weighted mean speed of the measured member
    cut: np.ndarray  # (B, n_orders) complex peak amplitude at each order, phase against the reference's angle
    floor: np.ndarray  # (B, n_orders) rms noise amplitude in one order bin near each order
    spectra: np.ndarray | None = None  # (B, bins) |order spectrum|, peak amplitude, bins k / B

    @property
    def size(self) -> int:
        return int(self.index.size)

    def harmonic_amplitude(self) -> tuple[np.ndarray, np.ndarray]:
        """(amplitude, floor), each (B, L): root-sum-square over each harmonic's sidebands."""
        n_h = int(self.harmonic.max()) if self.harmonic.size else 0
        amp = np.zeros((self.size, n_h))
        floor = np.zeros((self.size, n_h))
        for l in range(1, n_h + 1):
            sel = self.harmonic == l
            amp[:, l - 1] = np.sqrt((np.abs(self.cut[:, sel]) ** 2).sum(axis=1))
            floor[:, l - 1] = np.sqrt((self.floor[:, sel] ** 2).sum(axis=1))
        return amp, floor

    @staticmethod
    def join(parts: list[OrderBlocks], template: OrderBlocks) -> OrderBlocks:
        parts = [p for p in parts if p.size] or [template]
        spectra = None
        if all(p.spectra is not None for p in parts):
            spectra = np.concatenate([p.spectra for p in parts])
        return OrderBlocks(
            template.orders,
            template.harmonic,
            template.sideband,
            np.concatenate([p.index for p in parts]),
            np.concatenate([p.time_s for p in parts]),
            np.concatenate([p.mesh_frequency_hz for p in parts]),
            np.concatenate([p.speed_rpm for p in parts]),
            np.concatenate([p.cut for p in parts]),
            np.concatenate([p.floor for p in parts]),
            spectra,
        )


@dataclass
class Waterfall:
    """Frequency spectra averaged (in power) per band of mesh frequency."""

    frequency_hz: np.ndarray  # (bins,)
    mesh_step_hz: float
    power_sum: dict = field(default_factory=dict)  # row -> sum of squared peak amplitudes (bins,)
    count: dict = field(default_factory=dict)  # row -> spectra averaged

    def add(self, mesh_frequency_hz: np.ndarray, power: np.ndarray) -> None:
        """Spectra (squared peak amplitudes, one row each) at these mesh frequencies."""
        ok = np.isfinite(mesh_frequency_hz)
        rows = np.floor(mesh_frequency_hz[ok] / self.mesh_step_hz).astype(np.int64)
        power = power[ok]
        if not rows.size:
            return
        # the spectra of each row summed at once, as one product (rows x spectra one-hot) @ power in
        # double: a BLAS call instead of sorting, gathering and reduceat (2x quicker for a 10 s batch)
        distinct, which = np.unique(rows, return_inverse=True)
        one_hot = (which[None, :] == np.arange(distinct.size)[:, None]).astype(SIGNAL_DTYPE)
        sums = np.matmul(one_hot, power, dtype=np.float64)
        counts = np.bincount(which, minlength=distinct.size)
        for row, total, n in zip(distinct.tolist(), sums, counts.tolist(), strict=True):
            if row in self.power_sum:
                self.power_sum[row] = self.power_sum[row] + total
                self.count[row] += n
            else:
                self.power_sum[row], self.count[row] = total, n

    def image(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mesh frequency of each row [Hz], frequency of each column [Hz], amplitude (rows, columns))."""
        keys = sorted(self.power_sum)
        if not keys:
            return np.zeros(0), self.frequency_hz, np.zeros((0, self.frequency_hz.size))
        amp = np.sqrt(np.array([self.power_sum[k] / self.count[k] for k in keys]))
        return (np.array(keys) + 0.5) * self.mesh_step_hz, self.frequency_hz, amp


@lru_cache(maxsize=8)
def _kaiser(taps: int, attenuation_db: float) -> np.ndarray:
    import scipy.signal

    return np.kaiser(taps, scipy.signal.kaiser_beta(attenuation_db))


@lru_cache(maxsize=2048)
def _filter_response(
    level: int, step_hz: float, upsampling: int, half_length: int, attenuation_db: float, sample_rate_hz: float, frame: int
):
    """Real, zero-phase frequency response of the anti-alias/interpolation kernel on a frame of the upsampled rate.

    The kernel: a Kaiser-windowed sinc of 2 half_length U + 1 taps at U f_s (scipy's firwin
    design, written out so that the window is computed once), cut-off level x step_hz,
    gain U at 0 Hz (zero stuffing), centred on sample 0 so that its DFT is real."""
    import scipy.fft

    u = upsampling
    n = np.arange(-half_length * u, half_length * u + 1)
    cutoff = 2.0 * level * step_hz / (u * sample_rate_hz)  # of the upsampled Nyquist frequency
    taps = cutoff * np.sinc(cutoff * n) * _kaiser(n.size, attenuation_db)
    taps *= u / taps.sum()
    padded = np.zeros(frame * u)
    padded[: half_length * u + 1] = taps[half_length * u :]  # centred on sample 0, wrapped round
    padded[-half_length * u :] = taps[: half_length * u]
    return scipy.fft.rfft(padded).real[: frame // 2 + 1].astype(SIGNAL_DTYPE)


class _PendingRun:
    """A run's samples not yet resampled: a buffer that grows by doubling and drops its head."""

    def __init__(self, number: int, start_s: float, first: int):
        self.number = number
        self.start_s = start_s  # time of the run's sample 0
        self.first = first  # run index of samples[0]
        self.ended = False
        self.next_frame = 0
        self.next_waterfall = 0
        self._buffer = np.zeros(1 << 16, dtype=SIGNAL_DTYPE)
        self._lo = 0  # buffer index of run index ``first``
        self.held = 0  # samples held

    @property
    def samples(self) -> np.ndarray:
        return self._buffer[self._lo : self._lo + self.held]

    def append(self, x: np.ndarray) -> None:
        end = self._lo + self.held
        if end + x.size > self._buffer.size:
            keep = self.samples
            size = self._buffer.size
            while keep.size + x.size > size // 2:
                size *= 2
            fresh = np.empty(size, dtype=SIGNAL_DTYPE)
            fresh[: keep.size] = keep
            self._buffer, self._lo, end = fresh, 0, keep.size
        self._buffer[end : end + x.size] = x
        self.held += x.size

    def drop_before(self, index: int) -> None:
        drop = min(index - self.first, self.held)
        if drop > 0:
            self._lo += drop
            self.first += drop
            self.held -= drop


class OrderTracker:
    """Order tracking of one channel against one member's speed (module docstring)."""

    def __init__(self, model: GearSetModel, member: str, sample_rate_hz: float, config: OrderTrackingConfig | None = None):
        # here, not at module import: the node loads this module at start with or without a channel,
        # and these two cost ~0.6 s of its start-up (the other functions import what they use)
        # Long on purpose: every fixed quantity of the tracking (filters, block geometry, noise bins) derived once, here.
        import scipy.fft
        import scipy.signal

        gs = model.gearset
        if member not in MEMBERS or member == gs.held_member:
            allowed = ", ".join(m for m in MEMBERS if m != gs.held_member)
            raise ValueError(f"member: {member!r} is not allowed (allowed: {allowed}; the {gs.held_member} is held)")
        cfg = config or OrderTrackingConfig()
        self.config = cfg
        self.sample_rate_hz = float(sample_rate_hz)
        mesh, carrier = member_orders(gs.sun_teeth, gs.ring_teeth, gs.held_member, member)
        # the reference whose angle is resampled: the carrier where it turns (every line on a whole order)
        self.member = member
        self.reference = "carrier" if carrier > 0 else member
        self.reference_per_member = carrier if carrier > 0 else 1.0  # reference revolutions per member revolution
        self.mesh_order = mesh / self.reference_per_member  # Z_r (ring held), Z_s (sun held), or the member's
        self.carrier_order = carrier / self.reference_per_member  # 1 where the carrier turns, else 0
        n_h = cfg.harmonics or gs.excitation.harmonics
        n_sb = cfg.sidebands if cfg.sidebands >= 0 else (gs.n_planets if self.carrier_order > 0 else 0)
        if self.carrier_order == 0:
            n_sb = 0
        l, n = np.meshgrid(np.arange(1, n_h + 1), np.arange(-n_sb, n_sb + 1), indexing="ij")
        self.harmonic, self.sideband = l.ravel(), n.ravel()
        self.orders = self.harmonic * self.mesh_order + self.sideband * self.carrier_order
        top = float(self.orders.max())
        s = cfg.samples_per_revolution or int(16 * math.ceil(2.6 * top / 16))
        if not s > 2 * top:
            raise ValueError(
                f"order tracking samples_per_revolution: {s} is too few for order {top:.4g} "
                f"(allowed: more than {2 * top:.4g}, or 0 for the default)"
            )
        self.samples_per_rev = s
        self.block_revolutions = cfg.block_revolutions or (2.0 if self.carrier_order > 0 else 4.0)
        block = self.block_revolutions * s
        if abs(block - round(block)) > 1e-9:
            raise ValueError(
                f"order tracking block_revolutions: {self.block_revolutions!r} x {s} samples per revolution "
                "is not a whole number of samples"
            )
        self.block_samples = int(round(block))
        self.hop = max(1, int(round(self.block_samples * (1.0 - cfg.overlap))))
        self.window = scipy.signal.get_window(cfg.window, self.block_samples, fftbins=True)
        self._window32 = self.window.astype(SIGNAL_DTYPE)
        self._scale = 2.0 / self.window.sum()
        k = np.arange(self.block_samples)
        dft = np.exp(-2j * np.pi * np.outer(k, self.orders / s))  # (S B, orders): the cut at exact orders
        self._dft_re, self._dft_im = dft.real.copy(), dft.imag.copy()
        self._noise_bins = self._noise_bin_sets()
        # anti-alias filter: transition width of the Kaiser design with this many taps
        self._half = cfg.filter_half_length
        self.transition_hz = (cfg.anti_alias_attenuation_db - 7.95) * self.sample_rate_hz / (28.71 * self._half)
        self._step_hz = self.transition_hz / 4.0  # cut-off levels: a quarter of the transition apart
        self._frame = cfg.frame_samples + 2 * self._half
        self._padded: dict[int, np.ndarray] = {}  # upsampling -> zero-padded spectra (_padded_spectrum)
        self._ramp_values = np.zeros(0)  # _ramp
        self.speed = SpeedTrack(max_gap_s=cfg.max_speed_gap_s)
        self._runs: list[_PendingRun] = []
        # angle-domain samples: index j is at θ = j / S revolutions
        self._first = 0
        self._values = np.zeros(0, dtype=SIGNAL_DTYPE)
        self._rev_s = np.zeros(0)
        self._times = np.zeros(0)
        self._next_block = 0
        self._last_slot = -math.inf
        self._stride = math.gcd(math.gcd(self.hop, self.block_samples), MEAN_STRIDE)  # the thinned indices
        self._thin_window = self.window[:: self._stride] / self.window[:: self._stride].sum()
        self.losses = dict.fromkeys(RESAMPLE_LOSSES, 0)  # input samples not resampled, by reason
        self.blocks_skipped = 0  # blocks with a missing sample (a gap, a slow frame)
        wf = cfg.waterfall_block
        self._wf_window = scipy.signal.get_window("hann", wf, fftbins=True).astype(SIGNAL_DTYPE)
        self.waterfall = Waterfall(scipy.fft.rfftfreq(wf, 1.0 / self.sample_rate_hz), cfg.waterfall_mesh_step_hz)

    # ------------------------------------------------------------------ set-up

    @property
    def min_speed_rpm(self) -> float:
        """Slowest steady speed at which a frame can be filtered for both S/2 and the highest order."""
        room = self.samples_per_rev / 2 - float(self.orders.max())
        return 60.0 * self.transition_hz / room

    def _noise_bin_sets(self) -> list[np.ndarray]:
        """Order-spectrum bins for the noise floor of each tracked order (shared per harmonic)."""
        b = self.block_revolutions
        bins = np.arange(self.block_samples // 2 + 1)
        order_of_bin = bins / b
        lobe = (MAIN_LOBE_BINS[self.config.window] + 1) / b
        near_tracked = (np.abs(order_of_bin[:, None] - self.orders[None, :]) <= lobe).any(axis=1)
        sets = {}
        for l in np.unique(self.harmonic):
            cluster = self.orders[self.harmonic == l]
            band = self.config.noise_band_orders
            sel = (order_of_bin >= cluster.min() - band - lobe) & (order_of_bin <= cluster.max() + band + lobe)
            sel &= ~near_tracked & (bins > 0)
            sets[int(l)] = bins[sel]
        return [sets[int(l)] for l in self.harmonic]

    # ------------------------------------------------------------------ input

    def add_speed(self, times_s, speed_rad_s) -> None:
        """Accepted samples of the measured member's speed [rad/s], in time order."""
        self.speed.add(times_s, np.asarray(speed_rad_s, dtype=float) * self.reference_per_member)

    def add_run(self, run: Run) -> None:
        """Samples from ChannelStream (a Run piece: consecutive samples of one run)."""
        if self._runs and self._runs[-1].number == run.number:
            last = self._runs[-1]
            expected = last.first + last.held
            if run.first != expected:
                raise ValueError(f"run {run.number}: samples from index {run.first} given, {expected} expected")
            last.append(run.samples)
            return
        if self._runs:
            self._runs[-1].ended = True
        pending = _PendingRun(run.number, run.start_s, run.first)
        pending.append(run.samples)
        self._runs.append(pending)

    def flush(self) -> OrderBlocks:
        """End of data: the last run's last frames too (as if a gap followed)."""
        if self._runs:
            self._runs[-1].ended = True
        return self.process(final=True)

    # ------------------------------------------------------------------ processing

    def process(self, final: bool = False) -> OrderBlocks:
        """Resample what the speed covers, and return the blocks completed since the last call."""
        frames = []
        while self._runs:
            run = self._runs[0]
            frames.extend(self._ready_frames(run, final))
            self._waterfall(run, final)
            if run.ended and run.next_frame * self.config.frame_samples + self._half >= run.first + run.held - self._half:
                self._runs.pop(0)
                continue
            break
        parts = []
        for start in range(0, len(frames), FRAME_BATCH):
            self._resample(frames[start : start + FRAME_BATCH])
            parts.append(self._blocks())
        for run in self._runs:  # keep only the samples still needed (filter margin and waterfall)
            run.drop_before(min(run.next_frame * self.config.frame_samples, run.next_waterfall * self.config.waterfall_block))
        parts.append(self._blocks())
        blocks = OrderBlocks.join(parts, parts[0])
        oldest = self._runs[0].start_s + self._runs[0].first / self.sample_rate_hz if self._runs else self.speed.end_s
        self.speed.forget_before(min(oldest, self._times[0] if self._times.size else oldest) - 1.0)
        return blocks

    def _ready_frames(self, run: _PendingRun, final: bool) -> list[tuple]:
        """Frames of a run whose input and speed are there (or can never come)."""
        m, size, fs = self._half, self.config.frame_samples, self.sample_rate_hz
        end = run.first + run.held  # run index after the last sample held
        out = []
        while True:
            k = run.next_frame
            lo = m + k * size  # run index of the frame's first output sample
            if lo >= end - m:
                break
            hi = lo + size
            if hi > end - m:
                if not run.ended:
                    break
                hi = end - m
            t_hi = run.start_s + hi / fs
            if self.speed.end_s < t_hi and not final:
                lag = (run.start_s + end / fs) - self.speed.end_s
                if lag <= self.config.max_speed_lag_s:
                    break  # wait for the speed
            out.append((run, k, lo, hi))
            run.next_frame += 1
        return out

    def _cutoff(self, slowest: float, fastest: float) -> tuple[int, int] | None:
        """(filter level, upsampling) for a frame whose speed [rev/s] spans [slowest, fastest]; None if too slow."""
        stop = self.samples_per_rev / 2 * slowest  # the angle-domain Nyquist at the slowest
        need = float(self.orders.max()) * fastest  # the highest tracked order at the fastest
        half = self.transition_hz / 2
        cutoff = min(stop, self.sample_rate_hz / 2) - half
        level = int(math.floor(cutoff / self._step_hz))
        if level * self._step_hz - half < need * (1 - 1e-9) and need < self.sample_rate_hz / 2 - self.transition_hz:
            return None
        if level <= 0:
            return None
        # the content that is measured (below the band limit) sits below INTERPOLATION_BAND of the upsampled rate
        edge = min(level * self._step_hz + half, self.config.band_limit * self.sample_rate_hz)
        upsampling = min(MAX_UPSAMPLING, max(1, math.ceil(edge / (INTERPOLATION_BAND * self.sample_rate_hz))))
        return level, upsampling

    def _resample(self, frames: list[tuple]) -> None:
        import scipy.fft

        if not frames:
            return
        m, fs, s, st = self._half, self.sample_rate_hz, self.samples_per_rev, self._stride
        plans = []
        spans = np.array([(run.start_s + lo / fs, run.start_s + hi / fs) for run, _k, lo, hi in frames])
        # one table for the whole batch when no gap lies within it, else one per frame
        shared = self.speed.time_table(spans[:, 0].min(), spans[:, 1].max())
        for (run, _k, lo, hi), (t_lo, t_hi) in zip(frames, spans, strict=True):
            table = shared or self.speed.time_table(t_lo, t_hi)
            if table is None:
                self.losses["no_speed"] += hi - lo
                continue
            a, b = np.searchsorted(table[1], [t_lo, t_hi])
            # the frame's part of the table: a batch's table spans all its frames
            part = slice(max(a - 1, 0), b + 1)
            angles, times, speeds = table[0][part], table[1][part], table[2][part]
            a, b = a - part.start, b - part.start
            a_lo, a_hi = np.interp([t_lo, t_hi], times, angles)
            w_lo, w_hi = np.interp([t_lo, t_hi], times, speeds)
            inner = speeds[a:b]
            # the speed is linear between table points: its extremes over the frame are among these
            choice = self._cutoff(min(w_lo, w_hi, inner.min(initial=np.inf)), max(w_lo, w_hi, inner.max(initial=-np.inf)))
            if choice is None:
                self.losses["too_slow"] += hi - lo
                continue
            j0, j1 = math.ceil(a_lo * s), math.ceil(a_hi * s)  # the angle samples in [t_lo, t_hi)
            thin = np.arange(j0 + (-j0) % st, j1, st)  # speed and time are kept on these
            t_thin = np.interp(thin / s, angles, times)
            plans.append((run, lo, j0, j1, angles, times, t_thin, np.interp(t_thin, times, speeds), *choice))
        by_upsampling: dict[int, list] = {}
        for plan in plans:
            by_upsampling.setdefault(plan[-1], []).append(plan)
        results = []
        for u, group in by_upsampling.items():
            x = np.empty((len(group), self._frame), dtype=SIGNAL_DTYPE)
            for i, (run, lo, *_rest) in enumerate(group):
                part = run.samples[lo - m - run.first : lo - m - run.first + self._frame]
                x[i, : part.size] = part
                x[i, part.size :] = 0.0  # zeros after a run's last sample
            spectrum = scipy.fft.rfft(x, axis=1)
            # the filtered spectrum goes into the low bins of a kept zero-padded buffer: irfft's own
            # padding (n=) copied it into fresh zeros every call, which cost as much as the transform
            padded = self._padded_spectrum(u)[: len(group)]
            for i, plan in enumerate(group):
                np.multiply(spectrum[i], self._response(plan[-2], u), out=padded[i, : spectrum.shape[1]])
            y = scipy.fft.irfft(padded, n=self._frame * u, axis=1)  # upsampled by u
            for i, (run, lo, j0, j1, angles, times, t_thin, rev_thin, _level, _u) in enumerate(group):
                # position of each angle sample on the upsampled frame, from the time table, less
                # one (lagrange4's start: the first of the four samples around it)
                # (the angle samples counted from j0 on a kept ramp 0, 1, 2, ...: no arange per frame)
                origin = run.start_s + (lo - m) / fs
                start = np.interp(self._ramp(j1 - j0), angles * s - j0, (times - origin) * (u * fs) - 1.0)
                results.append((j0, lagrange4(y[i], start), t_thin, rev_thin))
        results.sort(key=lambda r: r[0])
        for j0, values, t_thin, rev_thin in _consecutive(results):
            self._append(j0, values, t_thin, rev_thin)

    def _ramp(self, n: int) -> np.ndarray:
        """0.0, 1.0, ..., n - 1 (a view of a kept array that grows by doubling)."""
        if self._ramp_values.size < n:
            self._ramp_values = np.arange(max(n, 2 * self._ramp_values.size), dtype=float)
        return self._ramp_values[:n]

    def _padded_spectrum(self, upsampling: int) -> np.ndarray:
        """(FRAME_BATCH, bins at U x frame) complex buffer whose bins above the frame's stay zero."""
        buffer = self._padded.get(upsampling)
        if buffer is None:
            buffer = np.zeros((FRAME_BATCH, self._frame * upsampling // 2 + 1), dtype=np.complex64)
            self._padded[upsampling] = buffer
        return buffer

    def _response(self, level: int, upsampling: int) -> np.ndarray:
        c = self.config
        return _filter_response(
            level, self._step_hz, upsampling, self._half, c.anti_alias_attenuation_db, self.sample_rate_hz, self._frame
        )

    def _append(self, j0: int, pieces: list[np.ndarray], t_thin: np.ndarray, rev_thin: np.ndarray) -> None:
        """Angle-domain samples j0, j0 + 1, ... (consecutive pieces) into the buffer, NaN over any hole before them.

        Speed and time come, and are kept, only at the indices that are multiples of
        ``_stride`` (the blocks' means and the block rate need no more). The pieces are joined
        with the buffer in one copy."""
        if not any(p.size for p in pieces):
            return
        st = self._stride
        end = self._first + self._values.size
        if j0 > end + self.block_samples or not self._values.size:
            # nothing before can complete a block with these: start afresh, on a stride boundary;
            # the blocks that would have spanned the hole count as skipped
            if self._values.size:
                lo = max(self._next_block, math.ceil((end - self.block_samples + 1) / self.hop))
                self.blocks_skipped += max(0, math.ceil(j0 / self.hop) - lo)
                self._next_block = max(self._next_block, math.ceil(j0 / self.hop))
            first = j0 - j0 % st
            self._first, self._values, self._rev_s, self._times = first, np.zeros(0, SIGNAL_DTYPE), np.zeros(0), np.zeros(0)
            end = first
        elif j0 < end:  # overlap (not expected): keep what is new
            cut = end - j0
            thin_cut = len(range(j0 + (-j0) % st, end, st))
            values = np.concatenate(pieces)[cut:]
            pieces, t_thin, rev_thin, j0 = [values], t_thin[thin_cut:], rev_thin[thin_cut:], end
            if not values.size:
                return
        hole = j0 - end
        thin_hole = len(range(end + (-end) % st, j0, st))
        if hole:
            pieces = [np.full(hole, np.nan, dtype=SIGNAL_DTYPE), *pieces]
        if thin_hole:
            t_thin = np.concatenate([np.full(thin_hole, np.nan), t_thin])
            rev_thin = np.concatenate([np.full(thin_hole, np.nan), rev_thin])
        self._values = np.concatenate([self._values, *pieces], dtype=SIGNAL_DTYPE)
        self._rev_s = np.concatenate([self._rev_s, rev_thin])
        self._times = np.concatenate([self._times, t_thin])

    def _blocks(self) -> OrderBlocks:
        """Every complete block in the angle-domain buffer, as one batch.

        A block is evaluated only if it starts in a later ``min_block_interval_s`` slot of time
        than the last block evaluated (at high speed the blocks come faster than the cut
        curves need them); the others are passed over, not counted as skipped."""
        import scipy.fft

        # Long on purpose: step 3 of the method (module docstring) in order, vectorised over the blocks.
        sb, hop, st = self.block_samples, self.hop, self._stride
        first_block = max(self._next_block, math.ceil(self._first / hop))
        end = self._first + self._values.size
        last_block = (end - sb) // hop  # the last block that fits
        empty = self._empty_blocks()
        if last_block < first_block:
            self._next_block = max(self._next_block, first_block)
            return empty
        blocks = np.arange(first_block, last_block + 1)
        starts = blocks * hop - self._first
        self._next_block = last_block + 1
        keep_from = self._next_block * hop - self._first
        slot = np.floor(self._times[starts // st] / self.config.min_block_interval_s)
        previous = np.concatenate([[self._last_slot], slot[:-1]])
        # a block is evaluated when its slot is later than the previous block's (NaN: a hole, not evaluated)
        chosen = slot > np.fmax.accumulate(np.where(np.isfinite(previous), previous, -np.inf))
        finite_slots = slot[np.isfinite(slot)]
        if finite_slots.size:
            self._last_slot = max(self._last_slot, float(finite_slots.max()))
        starts, blocks = starts[chosen], blocks[chosen]
        view = np.lib.stride_tricks.sliding_window_view(self._values, sb)[starts]
        good = np.isfinite(view).all(axis=1)
        self.blocks_skipped += int((~good).sum())
        if not good.any():
            self._trim(keep_from)
            return empty
        starts, index = starts[good], blocks[good]
        x = view[good]
        x *= self._window32
        # window-weighted means of speed and time on the thinned samples (both are smooth)
        thin = (starts // st)[:, None] + np.arange(sb // st)[None, :]
        rev_thin = self._rev_s[thin]
        rev_s = rev_thin @ self._thin_window
        times = self._times[thin] @ self._thin_window
        x64 = x.astype(float)  # the cuts in double: the same to rounding however many blocks a batch has
        cut = ((x64 @ self._dft_re) + 1j * (x64 @ self._dft_im)) * self._scale
        turns = (index * hop)[:, None] / self.samples_per_rev  # revolutions at each block's start
        cut *= np.exp(-2j * np.pi * np.mod(turns * self.orders[None, :], 1.0))
        spectrum = np.abs(scipy.fft.rfft(x, axis=1)).astype(float)
        spectrum *= self._scale
        floor = np.column_stack(
            [
                np.sqrt(np.mean(spectrum[:, bins] ** 2, axis=1)) if bins.size else np.full(len(x), np.nan)
                for bins in self._noise_bins
            ]
        )
        # an order above the DAQ's pass band somewhere in the block is not measured there
        fastest = rev_thin.max(axis=1)
        beyond = fastest[:, None] * self.orders[None, :] > self.config.band_limit * self.sample_rate_hz
        cut[beyond] = np.nan
        floor[beyond] = np.nan
        self._trim(keep_from)
        return OrderBlocks(
            self.orders,
            self.harmonic,
            self.sideband,
            index,
            times,
            self.mesh_order * rev_s,
            60.0 * rev_s / self.reference_per_member,
            cut,
            floor,
            spectrum if self.config.keep_spectra else None,
        )

    def _trim(self, keep_from: int) -> None:
        keep_from -= keep_from % self._stride
        if keep_from > 0:
            self._values = self._values[keep_from:]
            self._rev_s, self._times = self._rev_s[keep_from // self._stride :], self._times[keep_from // self._stride :]
            self._first += keep_from

    def _empty_blocks(self) -> OrderBlocks:
        z = np.zeros(0)
        return OrderBlocks(
            self.orders, self.harmonic, self.sideband, np.zeros(0, dtype=int), z, z, z,
            np.zeros((0, self.orders.size), dtype=complex), np.zeros((0, self.orders.size)),
            np.zeros((0, self.block_samples // 2 + 1)) if self.config.keep_spectra else None,
        )  # fmt: skip

    def _waterfall(self, run: _PendingRun, final: bool) -> None:
        """Frequency spectra of the raw samples, back to back, rows by mesh frequency."""
        import scipy.fft

        wf, fs = self.config.waterfall_block, self.sample_rate_hz
        hop = wf
        end = run.first + run.held
        n = (end - wf) // hop - run.next_waterfall + 1
        if n <= 0:
            return
        ks = run.next_waterfall + np.arange(n)
        centre = run.start_s + (ks * hop + wf / 2) / fs
        ready = centre <= self.speed.end_s
        if not final:
            lagging = (run.start_s + end / fs) - self.speed.end_s > self.config.max_speed_lag_s
            ready |= lagging
        if not ready.any():
            return
        ks = ks[: int(np.argmin(ready)) if not ready.all() else ks.size]
        # back to back (hop = block): the spectra's samples are one slice of the run, seen as rows
        first = int(ks[0]) * hop - run.first
        x = run.samples[first : first + ks.size * wf].reshape(ks.size, wf) * self._wf_window
        spectrum = scipy.fft.rfft(x, axis=1)
        # squared peak amplitudes from the complex64 parts: no square root to square again
        power = spectrum.real**2
        power += spectrum.imag**2
        power *= SIGNAL_DTYPE((2.0 / self._wf_window.sum()) ** 2)
        mesh = self.mesh_order * self.speed.speed_at(run.start_s + (ks * hop + wf / 2) / fs)
        self.waterfall.add(mesh, power)
        run.next_waterfall = int(ks[-1]) + 1


def _consecutive(pieces: list[tuple]) -> list[tuple]:
    """(j0, [values, ...], t_thin, rev_thin) for each run of (j0, values, t_thin, rev_thin) pieces
    that follow on each other (fewer appends; the values are joined by _append, once)."""
    out: list[tuple] = []
    group: list[tuple] = []

    def close():
        if group:
            thin = [np.concatenate([g[i] for g in group]) for i in (2, 3)]
            out.append((group[0][0], [g[1] for g in group], *thin))

    for piece in pieces:
        if not piece[1].size:
            continue
        if group and piece[0] != group[-1][0] + group[-1][1].size:
            close()
            group = []
        group.append(piece)
    close()
    return out


def lagrange4(y: np.ndarray, start: np.ndarray) -> np.ndarray:
    """y read at fractional positions start + 1 by 4-point Lagrange interpolation (exact for cubics).

    ``start`` is the position less one: the place of the first of the four samples around
    each position (>= 0, so truncation is floor). The four are read through shifted views
    of y with one index array, and the differences in Newton's form are worked in place:
    the resampling's largest cost per output sample."""
    i = start.astype(np.int64)
    mu = np.subtract(start, i, out=np.empty(start.shape, dtype=y.dtype), casting="same_kind")
    a = y[i]  # y at the position's floor - 1, floor, floor + 1, floor + 2
    b = y[1:][i]
    c = y[2:][i]
    d3 = y[3:][i]
    d1 = b - a  # first, second and third differences from a
    d2 = c - b
    d3 -= c
    d3 -= d2  # e2
    d2 -= d1  # e1
    d3 -= d2  # f
    # a + s d1 + s μ/2 e1 + s μ (μ - 1)/6 f, s = μ + 1, evaluated from the inside out
    d3 *= mu - 1
    d3 *= y.dtype.type(1.0 / 3.0)
    d3 += d2
    d3 *= mu
    d3 *= y.dtype.type(0.5)
    d3 += d1
    d3 *= mu + 1
    d3 += a
    return d3
