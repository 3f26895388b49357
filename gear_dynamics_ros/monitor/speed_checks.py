"""Speed-sample checks and the fusion of member speeds, without ROS.

Shared by the ROS node (every batch of samples it takes, :meth:`SpeedFusion.judge`) and the
bag replay (whole recordings, :func:`value_reject_reasons`): the same vectorised rules in the
same order, so that the replay judges every sample as the live node did.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model.gearset_model import GearSetModel
from ..model.kinematics import MEMBERS, RPM_PER_RAD_S, mesh_frequency_hz
from .config import NodeConfig

#: a speed below this mesh frequency is "zero" (and a held member "at rest")
ZERO_MESH_FREQUENCY_HZ = 1.0

REJECT_REASONS = (
    "nan",
    "infinite",
    "too_fast",
    "held_member_moving",
    "negative",
    "zero",
    "inconsistent",
    "stamp_backwards",
    "missing_joint",
    "missing_velocity",
    "bad_chunk",
)
IGNORED_HELD_AT_REST = "ignored_held_at_rest"


def value_reject_reasons(cfg: NodeConfig, model: GearSetModel, member: str, rad_s: np.ndarray) -> np.ndarray:
    """Per value of one member [rad/s]: '' if usable, else the first reason that rejects it.

    In order: nan, infinite, too_fast (above max_speed_rpm, or so fast that a derived
    speed or the mesh frequency is not a finite float); for the held member
    held_member_moving (it would make a mesh frequency >= 1 Hz); for the others negative
    (member not reversible) and zero (mesh frequency below 1 Hz). Vectorised: the node
    calls it with one value, the replay with a whole recording.
    """
    v = np.asarray(rad_s, dtype=float)
    gs = model.gearset
    with np.errstate(invalid="ignore", over="ignore"):
        nan = np.isnan(v)
        inf = np.isinf(v)
        fast = np.abs(v) * RPM_PER_RAD_S > cfg.max_speed_rpm
        if member == gs.held_member:
            teeth = gs.ring_teeth if member == "ring" else gs.sun_teeth
            conditions = [nan, inf, fast, teeth * np.abs(v) / (2.0 * math.pi) >= ZERO_MESH_FREQUENCY_HZ]
            reasons = ["nan", "infinite", "too_fast", "held_member_moving"]
        else:
            derived = model.speeds(member, v)  # as model.mesh_frequency_hz, computed once
            f = np.asarray(mesh_frequency_hz(gs.sun_teeth, derived["sun"], derived["carrier"]))
            fast = fast | ~np.isfinite(f) | ~np.logical_and.reduce([np.isfinite(s) for s in derived.values()])
            negative = (v < 0) & (member not in cfg.reversible_members)
            zero = f < ZERO_MESH_FREQUENCY_HZ
            conditions = [nan, inf, fast, negative, zero]
            reasons = ["nan", "infinite", "too_fast", "negative", "zero"]
    # the first condition that holds names the reason (np.select's rule, without its cost on the
    # node's one-sample batches): the code of each value, then the names by index
    code = np.zeros(v.shape, dtype=np.intp)
    for number in range(len(conditions), 0, -1):
        code[conditions[number - 1]] = number
    return np.array(["", *reasons], dtype="<U20")[code]


def willis_residuals(sun_teeth: int, ring_teeth: int, speeds: dict) -> np.ndarray:
    """kinematics.willis_residual for arrays of speeds [rad/s]: the same IEEE operations, element by element."""
    a = sun_teeth * (np.asarray(speeds["sun"]) - speeds["carrier"])
    b = -ring_teeth * (np.asarray(speeds["ring"]) - speeds["carrier"])
    return np.abs(a - b) / np.maximum(np.maximum(np.abs(a), np.abs(b)), 1e-12)


@dataclass
class Verdict:
    accepted: bool
    reason: str = ""  # a REJECT_REASONS entry or IGNORED_HELD_AT_REST when not accepted
    speeds: dict | None = None  # member -> rad/s used
    measured: list = field(default_factory=list)
    mesh_frequency_hz: float = float("nan")


@dataclass
class Judgement:
    """The verdicts on n samples that carry the same members, as arrays."""

    reasons: np.ndarray  # (n,) str: '' accepted, else a REJECT_REASONS entry or IGNORED_HELD_AT_REST
    speeds: dict[str, np.ndarray]  # member -> (n,) rad/s used (meaningful where accepted)
    mesh_frequency_hz: np.ndarray  # (n,) [Hz] (meaningful where accepted)
    measured: list[str]  # the members measured for these samples (theirs and the recent others')

    @property
    def accepted(self) -> np.ndarray:
        return self.reasons == ""


class SpeedFusion:
    """Checks speed samples and combines the latest valid speed of each member.

    :meth:`judge` takes many samples at once (vectorised: the node's path for every batch of
    samples it takes, and what the replay computes with :func:`value_reject_reasons`);
    :meth:`evaluate` is judge for one sample; :meth:`check_value` the checks of one value in
    plain floats (held equal to value_reject_reasons by test_properties).
    """

    def __init__(self, cfg: NodeConfig, model: GearSetModel):
        self.cfg = cfg
        self.model = model
        self.latest: dict[str, tuple[float, float]] = {}  # member -> (rad/s, monotonic receipt time)

    def reconfigure(self, cfg: NodeConfig, model: GearSetModel) -> None:
        if model.gearset.held_member != self.model.gearset.held_member or model.gearset.sun_teeth != self.model.gearset.sun_teeth:
            self.latest.clear()
        self.cfg, self.model = cfg, model

    def check_value(self, member: str, rad_s: float) -> str:
        """'' if the value may be used, else the reason to reject it.

        value_reject_reasons for one value, in plain float arithmetic. The same rules in the
        same order and the same IEEE operations, so the verdicts are the same
        (test_properties holds the two equal on generated values)."""
        v = float(rad_s)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "infinite"
        gs = self.model.gearset
        if abs(v) * RPM_PER_RAD_S > self.cfg.max_speed_rpm:
            return "too_fast"
        if member == gs.held_member:
            teeth = gs.ring_teeth if member == "ring" else gs.sun_teeth
            return "held_member_moving" if teeth * abs(v) / (2.0 * math.pi) >= ZERO_MESH_FREQUENCY_HZ else ""
        with np.errstate(over="ignore", invalid="ignore"):  # max_speed_rpm may be set absurdly high
            speeds = self.model.speeds(member, v)
        derived = [float(speeds[m]) for m in MEMBERS]
        f = gs.sun_teeth * abs(derived[0] - derived[2]) / (2.0 * math.pi)  # MEMBERS: sun, ring, carrier
        if not math.isfinite(f) or not all(math.isfinite(x) for x in derived):
            return "too_fast"
        if v < 0 and member not in self.cfg.reversible_members:
            return "negative"
        if f < ZERO_MESH_FREQUENCY_HZ:
            return "zero"
        return ""

    def judge(self, values: dict[str, np.ndarray], now_mono: float, reasons: np.ndarray | None = None) -> Judgement:
        """Verdicts on n samples: ``values`` maps member -> (n,) rad/s for the members they carry.

        ``reasons``: (n,) reasons found before (e.g. ``stamp_backwards``), '' where none; they win.

        Per sample, in this order: each member's value (value_reject_reasons, members in
        MEMBERS order, the first reason wins); only the held member at rest: ignored;
        Willis' relation between two known non-held members (the samples' own, and the
        latest accepted value of another member within stale_timeout_s):
        ``inconsistent``; the mesh frequency from them not finite (``too_fast``) or below
        1 Hz (``zero``). The samples of one call are one source's, in order: the latest
        value of each of their members after the call is that of the last accepted one.
        """
        gs = self.model.gearset
        held = gs.held_member
        members = [m for m in MEMBERS if m in values]
        arrays = {m: np.asarray(values[m], dtype=float).reshape(-1) for m in members}
        n = arrays[members[0]].size
        given = None if reasons is None else np.asarray(reasons, dtype="<U20")
        for m in members:
            r = value_reject_reasons(self.cfg, self.model, m, arrays[m])
            given = r if given is None else np.where(given == "", r, given)
        reasons = given
        own = [m for m in members if m != held]
        measured = [m for m in MEMBERS if m in members or (m in self.latest and m != held and self._recent(m, now_mono))]
        if not own:
            reasons = np.where(reasons == "", IGNORED_HELD_AT_REST, reasons)
            nan = np.full(n, math.nan)
            return Judgement(reasons, dict.fromkeys(MEMBERS, nan), nan, measured)
        known = {m: arrays[m] for m in own}
        for m, (value, _) in self.latest.items():
            if m not in known and m != held and self._recent(m, now_mono):
                known[m] = np.full(n, value)
        with np.errstate(over="ignore", invalid="ignore"):
            if len(known) >= 2:
                residual = willis_residuals(gs.sun_teeth, gs.ring_teeth, {held: np.zeros(n), **known})
                reasons = np.where((reasons == "") & (residual > self.cfg.speed_consistency_tolerance), "inconsistent", reasons)
            speeds = dict(self.model.speeds(own[0], arrays[own[0]]))
            speeds.update(known)
            speeds[held] = np.zeros(n)
            f = np.asarray(mesh_frequency_hz(gs.sun_teeth, speeds["sun"], speeds["carrier"]), dtype=float)
        # each value passed on its own; two combined (within the tolerance) may still not
        ok = reasons == ""
        too_fast = ok & ~np.isfinite(f)
        zero = ok & ~too_fast & (f < ZERO_MESH_FREQUENCY_HZ)
        if too_fast.any() or zero.any():  # (rare: string arrays are built only then)
            reasons = np.where(too_fast, "too_fast", np.where(zero, "zero", reasons))
            ok &= ~(too_fast | zero)
        accepted = ok.nonzero()[0]
        if accepted.size:
            for m in own:
                self.latest[m] = (float(arrays[m][accepted[-1]]), now_mono)
        return Judgement(reasons, speeds, f, measured)

    def _recent(self, member: str, now_mono: float) -> bool:
        return now_mono - self.latest[member][1] <= self.cfg.stale_timeout_s

    def evaluate(self, values: dict[str, float], now_mono: float) -> Verdict:
        """Verdict for one sample: ``values`` maps member -> rad/s for the members it carries."""
        j = self.judge({m: [v] for m, v in values.items()}, now_mono)
        reason = str(j.reasons[0])
        if reason:
            return Verdict(False, reason)
        return Verdict(True, "", {m: float(v[0]) for m, v in j.speeds.items()}, j.measured, float(j.mesh_frequency_hz[0]))
