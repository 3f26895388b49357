"""Live resonance analysis: from a mesh frequency to the nearest excited resonance.

Shared by the ROS node and the bag replay tool, so that a replay gives exactly the numbers
the live node gave. Vectorised over samples (a replay evaluates millions at once).

For each (mode λ, harmonic l) that the phasing and stagger excite (GearSetModel.resonances)
the critical mesh frequency is c = f_λ / l, and the signed margin of a mesh frequency f_m is

    margin = 100 (l f_m - f_λ) / f_λ = 100 (f_m / c - 1)   [%]

(negative below the resonance, positive above). The level is ERROR when |margin| is within
the error band, WARN within the warning band, OK otherwise.

With uncertainty bands (``frequency_bands``: a mode's p5..p95 natural frequency, from
``gear-dynamics uncertainty``; docs/studies.md) each resonance is an interval of critical mesh
frequencies [p5 / l, p95 / l] (widened to take in the nominal f_λ / l where a skewed
distribution leaves it outside), and the margin is measured to the interval's nearer edge:
100 (f_m / edge - 1), 0 inside it. The nearest resonance is the one with the smallest such
|margin|; inside several bands, the one with the nearest nominal. The margin to the nominal
frequency is kept beside it. Without bands every interval is the point f_λ / l and both margins
are the formula above. The predicted dynamic mesh force
at f_m is the largest of the 4N mesh-force maxima (docs/model.md, "Maximum amplitude"),
interpolated linearly on a fine precomputed grid.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model.gearset_model import GearSetModel, Resonance
from ..model.parameters import Damping

LEVELS = ("OK", "WARN", "ERROR")
#: lowest mesh frequency of the force grid; below it the force is the grid's first value
GRID_START_HZ = 1.0
#: the force grid is geometric in two parts: below this fraction of the lowest critical mesh
#: frequency (no resonance there: the stiffness-controlled region) a coarse step, above it the
#: fine one; half the points of one fine grid from 1 Hz, the same values above the split
GRID_SPLIT_FRACTION = 0.5
GRID_COARSE_RELATIVE_STEP = 2e-2


@dataclass(frozen=True)
class MarginBands:
    warn_percent: float = 10.0
    error_percent: float = 3.0

    def __post_init__(self):
        if not (0.0 < self.error_percent <= self.warn_percent <= 100.0):
            raise ValueError(
                f"margins must satisfy 0 < error ({self.error_percent:g} %) <= warn ({self.warn_percent:g} %) <= 100 %"
            )

    def level(self, margin_percent: np.ndarray) -> np.ndarray:
        m = np.abs(margin_percent)
        return (m <= self.warn_percent).astype(np.uint8) + (m <= self.error_percent)


@dataclass
class Evaluation:
    """Arrays, one entry per sample."""

    mesh_frequency_hz: np.ndarray
    resonance_index: np.ndarray  # into ResonanceMonitor.resonances
    margin_percent: np.ndarray
    level: np.ndarray  # 0 OK, 1 WARN, 2 ERROR
    force_n: np.ndarray
    mesh_index: np.ndarray  # into ResonanceMonitor.mesh_names
    margin_to_nominal_percent: np.ndarray  # 100 (f_m / c - 1) to the nominal critical mesh frequency [%]
    in_band: np.ndarray  # bool: f_m within the resonance's uncertainty band (always False without bands)

    def take(self, keep) -> Evaluation:
        """The samples ``keep`` (an index array or mask) of every field."""
        return Evaluation(*(getattr(self, f)[keep] for f in self.__dataclass_fields__))


class ResonanceMonitor:
    """Nearest excited resonance and predicted mesh force for any mesh frequency."""

    def __init__(
        self,
        model: GearSetModel,
        stagger: float | None = None,
        damping: Damping | None = None,
        bands: MarginBands | None = None,
        max_mode_frequency_hz: float = 20000.0,
        grid_max_hz: float | None = None,
        grid_relative_step: float = 5e-4,
        frequency_bands: dict[int, tuple[float, ...]] | None = None,
    ):
        self.model = model
        self.stagger = model.gearset.excitation.stagger if stagger is None else float(stagger)
        self.damping = damping or model.gearset.damping
        self.bands = bands or MarginBands()
        self.resonances: list[Resonance] = [
            r for r in model.resonances(self.stagger, self.damping) if r.frequency_hz <= max_mode_frequency_hz
        ]
        if not self.resonances:
            raise ValueError(
                f"no mode below {max_mode_frequency_hz:g} Hz is excited by this gear set's transmission error: nothing to monitor"
            )
        self.critical_hz = np.array([r.critical_mesh_frequency_hz for r in self.resonances])
        self.frequency_bands = dict(frequency_bands or {})
        self._set_intervals()
        self.grid_hz = self._force_grid(grid_max_hz, grid_relative_step)
        response = model.run_forced_response(self.grid_hz, stagger=self.stagger, damping=self.damping, supports=False)
        self.mesh_names = response.mesh_names
        self.grid_force_n = response.peak.max(axis=1)
        self.grid_mesh = response.peak.argmax(axis=1)

    def _force_grid(self, grid_max_hz: float | None, relative_step: float) -> np.ndarray:
        """Geometric grid: a coarse step up to the split below every resonance, then a step that
        stays a small fraction of every resonance's bandwidth, up to 1.5 x the highest critical
        mesh frequency (or grid_max_hz). Both parts in closed form, so that evaluate() finds a
        frequency's place without a search."""
        top = max(self.critical_hz.max() * 1.5, grid_max_hz or 0.0)
        self._log_step_coarse = np.log1p(GRID_COARSE_RELATIVE_STEP)
        self._log_step = np.log1p(relative_step)
        split = max(GRID_SPLIT_FRACTION * self.critical_hz.min(), GRID_START_HZ)
        self._coarse_points = int(np.floor(np.log(split / GRID_START_HZ) / self._log_step_coarse))
        self._split_hz = GRID_START_HZ * np.exp(self._log_step_coarse * self._coarse_points)
        fine = int(np.ceil(np.log(top / self._split_hz) / self._log_step)) + 1
        return np.concatenate(
            [
                GRID_START_HZ * np.exp(self._log_step_coarse * np.arange(self._coarse_points)),
                self._split_hz * np.exp(self._log_step * np.arange(fine)),
            ]
        )

    def _grid_position(self, f: np.ndarray) -> np.ndarray:
        """Fractional index of each frequency on the force grid (closed form, both parts)."""
        with np.errstate(divide="ignore"):
            coarse = np.log(np.maximum(f, GRID_START_HZ) / GRID_START_HZ) / self._log_step_coarse
            fine = self._coarse_points + np.log(np.maximum(f, self._split_hz) / self._split_hz) / self._log_step
        return np.where(f < self._split_hz, coarse, fine)

    def _set_intervals(self) -> None:
        """Each resonance's interval of critical mesh frequencies, sorted by lower edge (see the module docstring)."""
        low = self.critical_hz.copy()
        high = self.critical_hz.copy()
        for i, r in enumerate(self.resonances):
            if r.number in self.frequency_bands:
                p5, p95 = self.frequency_bands[r.number][0], self.frequency_bands[r.number][-1]
                low[i] = min(p5 / r.harmonic, low[i])
                high[i] = max(p95 / r.harmonic, high[i])
        self.band_low_hz, self.band_high_hz = low, high  # per resonance, critical mesh frequencies [Hz]
        self._by_low = np.argsort(low, kind="stable")
        sorted_high = high[self._by_low]
        self._reach = np.maximum.accumulate(sorted_high)  # highest upper edge among the first k + 1 by lower edge
        first_max = np.where(sorted_high == self._reach, np.arange(low.size), 0)
        self._reach_index = self._by_low[np.maximum.accumulate(first_max)]

    def _nearest(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Resonance index, margin to its band's nearer edge [%] and in-band flag, per mesh frequency."""
        low_sorted = self.band_low_hz[self._by_low]
        n = low_sorted.size
        k = np.searchsorted(low_sorted, f, side="right")  # bands whose lower edge is at or below f
        # (np.minimum/np.maximum: np.clip's Python wrapper costs ~10x the ufuncs on the node's
        # one-sample batches, docs/performance.md "Where the GIL goes")
        below = np.minimum(np.maximum(k - 1, 0), n - 1)
        above = np.minimum(k, n - 1)
        reach = self._reach[below]
        inside = (k > 0) & (reach >= f)
        m_below = np.where(k > 0, 100.0 * (f / reach - 1.0), np.inf)
        m_above = np.where(k < n, 100.0 * (f / low_sorted[above] - 1.0), -np.inf)
        use_above = np.abs(m_above) <= np.abs(m_below)
        index = np.where(use_above, self._by_low[above], self._reach_index[below])
        margin = np.where(use_above, m_above, m_below)
        if self.frequency_bands and inside.any():
            index[inside] = self._nearest_nominal_inside(f[inside])
        margin[inside] = 0.0
        return index, margin, inside & bool(self.frequency_bands)

    def _nearest_nominal_inside(self, f: np.ndarray, chunk: int = 65536) -> np.ndarray:
        """Of the bands that hold each f, the one with the nearest nominal (in chunks: bounded memory)."""
        out = np.empty(f.size, dtype=np.int64)
        for start in range(0, f.size, chunk):
            part = f[start : start + chunk, None]
            holds = (self.band_low_hz <= part) & (part <= self.band_high_hz)
            distance = np.where(holds, np.abs(np.log(part / self.critical_hz)), np.inf)
            out[start : start + chunk] = distance.argmin(axis=1)
        return out

    def evaluate(self, mesh_frequency_hz) -> Evaluation:
        f = np.atleast_1d(np.asarray(mesh_frequency_hz, dtype=float))
        index, margin, in_band = self._nearest(f)
        margin_to_nominal = 100.0 * (f / self.critical_hz[index] - 1.0)
        position = self._grid_position(f)  # linear interpolation between its neighbours
        below = np.minimum(np.maximum(position.astype(np.int64), 0), len(self.grid_hz) - 2)
        w = np.minimum(np.maximum(position - below, 0.0), 1.0)
        force = (1.0 - w) * self.grid_force_n[below] + w * self.grid_force_n[below + 1]
        mesh = self.grid_mesh[np.where(w < 0.5, below, below + 1)]
        beyond = f > self.grid_hz[-1]
        if beyond.any():
            extra = self.model.run_forced_response(f[beyond], stagger=self.stagger, damping=self.damping, supports=False)
            force[beyond] = extra.peak.max(axis=1)
            mesh[beyond] = extra.peak.argmax(axis=1)
        return Evaluation(f, index, margin, self.bands.level(margin), force, mesh, margin_to_nominal, in_band)

    def describe(self, evaluation: Evaluation, i: int = 0) -> dict:
        """One sample of an evaluation as a plain dict (the fields of ResonanceStatus)."""
        r = self.resonances[int(evaluation.resonance_index[i])]
        return {
            "mesh_frequency_hz": float(evaluation.mesh_frequency_hz[i]),
            "mode_index": r.number,
            "mode_frequency_hz": r.frequency_hz,
            "mode_type": r.type,
            "harmonic": r.harmonic,
            "margin_percent": float(evaluation.margin_percent[i]),
            "margin_to_nominal_percent": float(evaluation.margin_to_nominal_percent[i]),
            "in_band": bool(evaluation.in_band[i]),
            "predicted_mesh_force_n": float(evaluation.force_n[i]),
            "predicted_mesh": self.mesh_names[int(evaluation.mesh_index[i])],
            "level": int(evaluation.level[i]),
        }


BANDS = ("within error band", "within warning band")


class BandOccupancy:
    """Time and cycle count spent within each margin band of each resonance.

    Incremental (the node adds one sample at a time) or vectorised (replay adds arrays).
    A sample's interval runs from its time to the next sample's time, at most
    ``max_gap_s`` (a silent sensor does not count as time near a resonance). Cycles are
    excitation cycles of the harmonic that meets the mode, ∫ l f_m dt.
    """

    def __init__(self, monitor: ResonanceMonitor, max_gap_s: float = 1.0):
        self.monitor = monitor
        self.max_gap_s = max_gap_s
        n = len(monitor.resonances)
        self.seconds = np.zeros((n, 2))  # [resonance, band]: error band, warning band
        self.cycles = np.zeros((n, 2))
        self._harmonic = np.array([r.harmonic for r in monitor.resonances])
        self._last: tuple[float, float, int, int] | None = None  # t, f_m, index, level

    def add(self, times_s, evaluation: Evaluation) -> None:
        t = np.asarray(times_s, dtype=float)
        if t.size == 0:
            return
        f, idx, lvl = evaluation.mesh_frequency_hz, evaluation.resonance_index, evaluation.level
        if t.size == 1 and self._last is not None:
            return self._add_one(float(t[0]), float(f[0]), int(idx[0]), int(lvl[0]))
        if self._last is not None:
            t = np.concatenate([[self._last[0]], t])
            f = np.concatenate([[self._last[1]], f])
            idx = np.concatenate([[self._last[2]], idx])
            lvl = np.concatenate([[self._last[3]], lvl])
        dt = np.clip(np.diff(t), 0.0, self.max_gap_s)
        harmonic = self._harmonic[idx[:-1]]
        for band, level in ((0, 2), (1, 1)):
            mask = lvl[:-1] >= level
            np.add.at(self.seconds[:, band], idx[:-1][mask], dt[mask])
            np.add.at(self.cycles[:, band], idx[:-1][mask], (harmonic * f[:-1] * dt)[mask])
        self._last = (float(t[-1]), float(f[-1]), int(idx[-1]), int(lvl[-1]))

    def _add_one(self, t: float, f: float, idx: int, lvl: int) -> None:
        """add() for one sample after the first, in plain floats (the node's per-sample path):
        the interval that ends now belongs to the previous sample; same operations, same order."""
        t0, f0, i0, l0 = self._last
        dt = min(max(t - t0, 0.0), self.max_gap_s)
        cycles = int(self._harmonic[i0]) * f0 * dt
        for band, level in ((0, 2), (1, 1)):
            if l0 >= level:
                self.seconds[i0, band] += dt
                self.cycles[i0, band] += cycles
        self._last = (t, f, idx, lvl)

    def table(self) -> list[dict]:
        """Rows for every resonance that was approached within the warning band."""
        rows = []
        for i, r in enumerate(self.monitor.resonances):
            if self.seconds[i, 1] <= 0.0:
                continue
            rows.append(
                {
                    "mode": r.number,
                    "frequency_hz": r.frequency_hz,
                    "type": r.type,
                    "harmonic": r.harmonic,
                    "seconds_within_error_band": float(self.seconds[i, 0]),
                    "seconds_within_warning_band": float(self.seconds[i, 1]),
                    "cycles_within_error_band": float(self.cycles[i, 0]),
                    "cycles_within_warning_band": float(self.cycles[i, 1]),
                }
            )
        return rows


def load_frequency_bands(
    path, model: GearSetModel, field: str = "uncertainty_bands_file"
) -> dict[int, tuple[float, float, float]]:
    """(p5, p50, p95) of each elastic mode group's natural frequency (p50 NaN if the file has none)
    from ``gear-dynamics uncertainty --output``
    (its JSON: ``gearset_sha256`` and ``modes[]`` with number, nominal_hz, p5_hz, p95_hz; docs/studies.md).

    The file must belong to this model: the same gear-set file (SHA-256) and the same nominal
    frequencies (a band computed with other beam theory or harmonics is refused, not shifted).
    ValueError names ``field``, the file and what is wrong.
    """
    where = f"{field}: {path}"
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{where}: cannot be read ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise ValueError(f"{where}: is not JSON ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("modes"), list):
        raise ValueError(f"{where}: has no 'modes' list (expected the output of gear-dynamics uncertainty --output)")
    sha = data.get("gearset_sha256")
    if sha != model.gearset.sha256:
        raise ValueError(
            f"{where}: was computed for another gear-set file (gearset_sha256 {str(sha)[:12]}..., "
            f"this model's {model.gearset.sha256[:12]}...); run gear-dynamics uncertainty on this file"
        )
    groups = {g.number: g for g in model.modal.groups}
    bands: dict[int, tuple[float, float, float]] = {}
    for k, row in enumerate(data["modes"]):
        try:
            number, nominal = int(row["number"]), float(row["nominal_hz"])
            p5, p95 = float(row["p5_hz"]), float(row["p95_hz"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{where}: modes[{k}] lacks number, nominal_hz, p5_hz or p95_hz ({exc!r})") from None
        group = groups.get(number)
        if group is None or abs(nominal - group.frequency_hz) > 1e-6 * group.frequency_hz:
            have = "no such mode" if group is None else f"this model's is {group.frequency_hz:.6g} Hz"
            raise ValueError(
                f"{where}: mode {number} at {nominal:.6g} Hz does not match the model ({have}): "
                "computed with other parameters (beam theory, harmonics, overrides)?"
            )
        if not (np.isfinite(p5) and np.isfinite(p95) and 0.0 < p5 <= p95):
            raise ValueError(f"{where}: mode {number}: p5_hz {p5:g} and p95_hz {p95:g} must be finite with 0 < p5 <= p95")
        bands[number] = (p5, float(row.get("p50_hz", float("nan"))), p95)
    return bands
