"""Planetary kinematics: member speeds and the gear mesh frequency.

Willis' relation for a simple planetary set: Z_s (Ω_s - Ω_c) = -Z_r (Ω_r - Ω_c). The mesh
frequency is ω_m = Z_s |Ω_s - Ω_c| = Z_r |Ω_r - Ω_c| (Section 3: ω_m = Z_s Ω_s = Z_r Ω_r
for a fixed carrier). Speeds are rad/s here; :data:`UNIT_TO_RAD_S` converts at the edges.
"""

from __future__ import annotations

import math

import numpy as np

MEMBERS = ("sun", "ring", "carrier")
UNIT_TO_RAD_S = {"rad/s": 1.0, "rpm": 2.0 * math.pi / 60.0, "hz": 2.0 * math.pi}
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


def to_rad_s(value, unit: str):
    try:
        return value * UNIT_TO_RAD_S[unit.lower()]
    except KeyError:
        raise ValueError(f"speed unit {unit!r} is not one of rpm, rad/s, Hz") from None


def member_speeds(sun_teeth: int, ring_teeth: int, held: str, known: str, speed):
    """All three member speeds [rad/s] from the held member (at rest) and one known speed.

    ``speed`` may be a scalar or an array (vectorised for replay).
    """
    if held == known:
        raise ValueError(f"the measured member {known!r} is the held member: its speed is zero by definition")
    speed = np.asarray(speed, dtype=float)
    zero = np.zeros(speed.shape)
    zs, zr = sun_teeth, ring_teeth
    if held == "carrier":
        # Z_s Ω_s = -Z_r Ω_r
        if known == "sun":
            return {"sun": speed, "ring": -zs / zr * speed, "carrier": zero}
        return {"sun": -zr / zs * speed, "ring": speed, "carrier": zero}
    if held == "ring":
        # Ω_r = 0: Ω_c = Z_s Ω_s / (Z_s + Z_r)
        if known == "sun":
            return {"sun": speed, "ring": zero, "carrier": zs / (zs + zr) * speed}
        return {"sun": (zs + zr) / zs * speed, "ring": zero, "carrier": speed}
    # held sun: Ω_s = 0: Ω_c = Z_r Ω_r / (Z_s + Z_r)
    if known == "ring":
        return {"sun": zero, "ring": speed, "carrier": zr / (zs + zr) * speed}
    return {"sun": zero, "ring": (zs + zr) / zr * speed, "carrier": speed}


def mesh_frequency_hz(sun_teeth: int, sun_speed, carrier_speed):
    """f_m = Z_s |Ω_s - Ω_c| / 2π [Hz] from speeds in rad/s."""
    return sun_teeth * np.abs(np.asarray(sun_speed) - np.asarray(carrier_speed)) / (2.0 * math.pi)


def willis_residual(sun_teeth: int, ring_teeth: int, speeds: dict) -> float:
    """Relative disagreement of two measured speeds with Willis' relation (0 = consistent)."""
    a = sun_teeth * (speeds["sun"] - speeds["carrier"])
    b = -ring_teeth * (speeds["ring"] - speeds["carrier"])
    scale = max(abs(a), abs(b), 1e-12)
    return float(abs(a - b) / scale)


def member_orders(sun_teeth: int, ring_teeth: int, held: str, member: str) -> tuple[float, float]:
    """(mesh order, carrier order) per revolution of ``member``, the held member at rest.

    The mesh order is f_m / f_member = Z_s |Ω_s - Ω_c| / |Ω_member| (held carrier, sun
    measured: Z_s; held ring, sun measured: Z_s Z_r / (Z_s + Z_r)); the carrier order is
    |Ω_c| / |Ω_member| (0 for a held carrier): the spacing of the planet-pass sidebands.
    """
    speeds = member_speeds(sun_teeth, ring_teeth, held, member, 1.0)
    mesh = float(mesh_frequency_hz(sun_teeth, speeds["sun"], speeds["carrier"])) * 2.0 * math.pi
    return mesh, float(abs(speeds["carrier"]))


def carrier_turn_per_mesh_phase(sun_teeth: int, ring_teeth: int, held: str, planet_spin_sign: int) -> float:
    """dφ_c/dψ: the carrier's angle (model frame, counter-clockwise positive) per radian of mesh phase.

    The mesh phase ψ advances by 2π per tooth passing, ψ' = Z_s |Ω_s - Ω_c|, and the sun turns
    relative to the carrier against the planets' spin, sign(Ω_s - Ω_c) = -s_p (the convention
    of forced.mesh_phases). Held ring: Ω_c = (Z_s / Z_r)(Ω_s - Ω_c), so dφ_c/dψ = -s_p / Z_r;
    held sun: Ω_c = -(Ω_s - Ω_c), dφ_c/dψ = s_p / Z_s; held carrier: 0.
    """
    if held == "carrier":
        return 0.0
    if held == "ring":
        return -planet_spin_sign / ring_teeth
    return planet_spin_sign / sun_teeth


class SpeedTrack:
    """A member's angle from its speed samples (the speed topic is the tacho).

    Between two samples the speed is linear in time, so the angle travelled,
    θ(t) = ∫ |Ω| dt / 2π in revolutions, is quadratic: exact for a linear ramp, and
    invertible in closed form (time at a given angle) for resampling at constant angle
    increments. Samples more than ``max_gap_s`` apart leave the angle unknown between them
    (``angle_at`` gives NaN there). Incremental: ``add`` appends, ``forget_before`` drops the
    samples no longer needed, and the cumulative angle is summed in the same order whatever
    the sizes of the pieces added, so a track built at once and one built sample by sample
    give the same numbers.
    """

    def __init__(self, max_gap_s: float = 0.1):
        if not (max_gap_s > 0 and math.isfinite(max_gap_s)):
            raise ValueError(f"max_gap_s: {max_gap_s!r} is not allowed (allowed: a finite number > 0 s)")
        self.max_gap_s = float(max_gap_s)
        self.t = np.zeros(0)  # s
        self.rev_s = np.zeros(0)  # |Ω| / 2π [rev/s]
        self.angle = np.zeros(0)  # revolutions travelled at each sample
        self.ignored = 0  # samples not after the last one (stamps not increasing)
        self.slope = np.zeros(0)  # per interval: d(rev_s)/dt
        self.known = np.zeros(0, dtype=bool)  # per interval: not a gap

    def add(self, times_s, speed_rad_s) -> None:
        t = np.atleast_1d(np.asarray(times_s, dtype=float))
        w = np.abs(np.atleast_1d(np.asarray(speed_rad_s, dtype=float))) / (2.0 * math.pi)
        good = np.isfinite(t) & np.isfinite(w)
        # strictly increasing after the last stored sample
        last = self.t[-1] if self.t.size else -math.inf
        keep = good & (t > np.maximum.accumulate(np.concatenate([[last], np.where(good, t, -math.inf)]))[:-1])
        self.ignored += int(t.size - keep.sum())
        t, w = t[keep], w[keep]
        if not t.size:
            return
        if self.t.size:
            t_all = np.concatenate([self.t[-1:], t])
            w_all = np.concatenate([self.rev_s[-1:], w])
            start = self.angle[-1]
        else:
            t_all, w_all, start = t, w, 0.0
        step = 0.5 * (w_all[1:] + w_all[:-1]) * np.diff(t_all)
        # the angle is unknown across a gap; counting it as travelled at the mean speed
        # keeps the angle increasing, and angle_at refuses to answer inside it
        angles = np.cumsum(np.concatenate([[start], step]))
        new_angles = angles[1:] if self.t.size else angles
        dt = np.diff(t_all)
        self.slope = np.concatenate([self.slope, np.diff(w_all) / dt])
        self.known = np.concatenate([self.known, dt <= self.max_gap_s])
        self.t = np.concatenate([self.t, t])
        self.rev_s = np.concatenate([self.rev_s, w])
        self.angle = np.concatenate([self.angle, new_angles])

    @property
    def end_s(self) -> float:
        return float(self.t[-1]) if self.t.size else -math.inf

    def forget_before(self, t_s: float) -> None:
        """Drop samples no longer needed to answer for times >= t_s (one before is kept)."""
        k = int(np.searchsorted(self.t, t_s, side="right")) - 1
        if k > 0:
            self.t, self.rev_s, self.angle = self.t[k:], self.rev_s[k:], self.angle[k:]
            self.slope, self.known = self.slope[k:], self.known[k:]

    def _intervals(self):
        """Per interval between samples: (t0, w0, a0, slope, known)."""
        return self.t[:-1], self.rev_s[:-1], self.angle[:-1], self.slope, self.known

    def _inside(self, knots: np.ndarray, x: np.ndarray):
        """Interval index k of each x among knots (t or angle), its coefficients, and whether x is known there."""
        t0, w0, a0, slope, known = self._intervals()
        k = np.clip(_locate(knots, x) - 1, 0, self.t.size - 2)
        ok = known[k]
        if x.size:
            ok &= (x >= knots[0]) & (x <= knots[-1])
        return t0[k], w0[k], a0[k], slope[k], ok

    def angle_at(self, times_s) -> np.ndarray:
        """Revolutions travelled at each time; NaN outside the samples or inside a gap."""
        t = np.asarray(times_s, dtype=float)
        if self.t.size < 2:
            return np.full(t.shape, np.nan)
        t0, w0, a0, slope, ok = self._inside(self.t, t)
        x = t - t0
        return np.where(ok, a0 + x * (w0 + 0.5 * slope * x), np.nan)

    def speed_at(self, times_s) -> np.ndarray:
        """|Ω| / 2π [rev/s] at each time, linear between samples; NaN where angle_at is."""
        t = np.asarray(times_s, dtype=float)
        if self.t.size < 2:
            return np.full(t.shape, np.nan)
        t0, w0, _, slope, ok = self._inside(self.t, t)
        return np.where(ok, w0 + slope * (t - t0), np.nan)

    def time_at(self, revolutions) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of angle_at: (time, speed [rev/s]) at which each angle is reached; NaN where unknown.

        Solves a0 + w0 x + slope x²/2 = θ for x in the interval in the form
        x = 2Δ / (w0 + sqrt(w0² + 2 slope Δ)), which has no cancellation; the speed there is
        w0 + slope x = sqrt(w0² + 2 slope Δ). The resampling asks this of every output sample:
        a few passes over the array."""
        a = np.asarray(revolutions, dtype=float)
        if self.t.size < 2:
            return np.full(a.shape, np.nan), np.full(a.shape, np.nan)
        t0, w0, a0, slope, ok = self._inside(self.angle, a)
        delta = a - a0
        root = w0 * w0
        root += 2.0 * slope * delta
        np.sqrt(np.maximum(root, 0.0, out=root), out=root)
        denominator = w0 + root
        x = np.divide(2.0 * delta, denominator, out=np.zeros_like(delta), where=denominator > 0)  # Δ = 0 at rest
        x += t0
        if not ok.all():
            x[~ok] = np.nan
            root[~ok] = np.nan
        return x, root

    def time_table(self, t_lo: float, t_hi: float, points: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(angles, times, speeds) for linear interpolation between them over [t_lo, t_hi].

        ``points`` points per interval between samples, at equal time steps, angles by the
        exact quadratic; None if a gap or the end of the samples lies within. The speed is
        linear in time, so interpolating it in this table is exact; interpolating the time at
        an angle is off the exact inverse (time_at) by at most a Δt² / (8 ω) (a the angular
        acceleration, ω the speed, Δt = interval / points): 3e-9 s for a 60 s run-up from
        500 rpm with 1 kHz samples, far below a sample."""
        if self.t.size < 2 or t_lo < self.t[0] or t_hi > self.t[-1]:
            return None
        k_lo = max(int(np.searchsorted(self.t, t_lo, side="right")) - 1, 0)
        k_hi = min(int(np.searchsorted(self.t, t_hi, side="left")), self.t.size - 1)
        k_hi = max(k_hi, k_lo + 1)
        sel = slice(k_lo, k_hi)
        if not self.known[sel].all():
            return None
        t0, w0, a0, slope = self.t[sel, None], self.rev_s[sel, None], self.angle[sel, None], self.slope[sel, None]
        x = (self.t[k_lo + 1 : k_hi + 1, None] - t0) * (np.arange(points) / points)[None, :]
        times = np.append((t0 + x).ravel(), self.t[k_hi])
        angles = np.append((a0 + x * (w0 + 0.5 * slope * x)).ravel(), self.angle[k_hi])
        speeds = np.append((w0 + slope * x).ravel(), self.rev_s[k_hi])
        return angles, times, speeds


def _locate(knots: np.ndarray, x: np.ndarray) -> np.ndarray:
    """searchsorted(knots, x, side="right"), in one pass over x when x is long and sorted.

    The analysis asks about every sample time or angle, in order, against a few speed
    samples: counting the knots below each x by a histogram of where the knots within x's
    range fall among the x is linear in len(x), where a binary search per x is not."""
    if x.ndim == 1 and x.size > 64 and np.all(x[1:] >= x[:-1]):
        lo, hi = np.searchsorted(knots, [x[0], x[-1]], side="right")
        where = np.searchsorted(x, knots[lo:hi], side="left")  # knot lo + i is <= x[m] for m >= where[i]
        return lo + np.cumsum(np.bincount(where, minlength=x.size + 1)[: x.size])
    return np.searchsorted(knots, x, side="right")
