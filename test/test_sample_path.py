"""The node's sample path without ROS (monitor.live, monitor.speed_checks.SpeedFusion.judge).

What the node computes for a batch of samples must equal what it computed one sample at a
time and what the bag replay computes in bulk: same verdicts, same numbers, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gear_dynamics_ros.model.kinematics import mesh_frequency_hz
from gear_dynamics_ros.monitor.analysis import build_analysis
from gear_dynamics_ros.monitor.config import default_values, validate_config
from gear_dynamics_ros.monitor.live import SampleBatch, SamplePath, monotonic_ns, nearest_per_group
from gear_dynamics_ros.monitor.speed_checks import SpeedFusion, value_reject_reasons

RPM = 2 * math.pi / 60


@pytest.fixture(scope="module")
def analysis_factory():
    def make(**changes):
        """(config, a fresh Analysis): its occupancy and crossings start empty."""
        cfg = validate_config({**default_values(""), **changes})
        return cfg, build_analysis(cfg)

    return make


@pytest.fixture
def paper(analysis_factory):
    return analysis_factory(reversible_members=["ring"], max_speed_rpm=20000.0)


def sweep(n: int = 3000, seed: int = 1) -> np.ndarray:
    """rpm: a ramp through the example's resonances with bad values mixed in."""
    rng = np.random.default_rng(seed)
    v = np.linspace(300.0, 15000.0, n)
    bad = rng.choice(n, n // 20, replace=False)
    v[bad] = rng.choice([math.nan, math.inf, -math.inf, -500.0, 0.0, 0.3, 3e5], bad.size)
    return v * RPM


def test_a_batch_is_judged_as_the_samples_one_by_one_and_as_the_replay(paper):
    cfg, a = paper
    values = sweep()
    one = SpeedFusion(cfg, a.model)
    singles = [one.evaluate({"sun": float(v)}, 0.0) for v in values]
    batch = SpeedFusion(cfg, a.model).judge({"sun": values}, 0.0)
    assert [v.reason for v in singles] == batch.reasons.tolist()
    ok = batch.accepted
    np.testing.assert_array_equal(batch.mesh_frequency_hz[ok], [v.mesh_frequency_hz for v in singles if v.accepted])
    # the replay: value_reject_reasons, model.speeds, mesh_frequency_hz on the whole recording
    replay_reasons = value_reject_reasons(cfg, a.model, "sun", values)
    assert replay_reasons.tolist() == batch.reasons.tolist()
    speeds = a.model.speeds("sun", values[replay_reasons == ""])
    f = mesh_frequency_hz(a.gearset.sun_teeth, speeds["sun"], speeds["carrier"])
    np.testing.assert_array_equal(batch.mesh_frequency_hz[ok], f)


def test_two_members_are_checked_against_each_other_in_bulk(analysis_factory):
    cfg, a = analysis_factory(stale_timeout_s=20.0)
    gs = a.gearset
    fusion = SpeedFusion(cfg, a.model)
    assert fusion.judge({"sun": [2000 * RPM]}, 0.0).accepted.all()
    ring = -gs.sun_teeth / gs.ring_teeth * 2000 * RPM * np.array([1.0, 1.01, 1.1, 0.9, 1.019])
    j = fusion.judge({"ring": ring}, 1.0)
    assert j.reasons.tolist() == ["", "", "inconsistent", "inconsistent", ""]
    assert j.measured == ["sun", "ring"]
    np.testing.assert_array_equal(j.speeds["ring"][j.accepted], ring[j.accepted])
    assert fusion.latest["ring"] == (ring[-1], 1.0)  # the last accepted one
    old = fusion.judge({"ring": ring}, 30.0)  # the sun value is stale by then: the ring alone
    assert old.accepted.all() and old.measured == ["ring"]


def test_the_sample_path_counts_evaluates_and_finds_the_crossings(paper):
    cfg, a = paper
    values = sweep(4000, seed=2)
    t = 1_700_000_000_000_000_000 + np.arange(values.size, dtype=np.int64) * 1_000_000
    path = SamplePath(a, SpeedFusion(cfg, a.model))
    results = [
        path.take(SampleBatch("/sun_speed", {"sun": values[i : i + 333]}, t[i : i + 333]), 0.0) for i in range(0, 4000, 333)
    ]
    reasons = np.concatenate([r.reasons for r in results])
    assert path.counts.accepted == int((reasons == "").sum()) == sum(r.statuses.size for r in results)
    assert path.counts.rejected_total == int((reasons != "").sum())
    f = np.concatenate([r.statuses.evaluation.mesh_frequency_hz for r in results])
    whole = a.monitor.evaluate(f)  # the replay's evaluation of the same samples, in one call
    for name in ("resonance_index", "margin_percent", "level", "force_n", "mesh_index"):
        np.testing.assert_array_equal(
            np.concatenate([getattr(r.statuses.evaluation, name) for r in results]), getattr(whole, name)
        )
    # every critical mesh frequency between consecutive accepted samples is a crossing, in order
    c = a.monitor.critical_hz
    expected = []
    for lo_f, hi_f in zip(f[:-1], f[1:], strict=True):
        lo, hi = sorted((lo_f, hi_f))
        expected += [
            (a.monitor.resonances[i].number, "up" if hi_f > lo_f else "down") for i in np.flatnonzero((c > lo) & (c <= hi))
        ]
    assert [(x["mode"], x["direction"]) for x in a.crossings] == expected and expected
    levels = np.concatenate([r.statuses.evaluation.level for r in results])
    changed = np.concatenate([r.statuses.level_changed for r in results])
    assert changed[0] and changed.sum() >= np.count_nonzero(np.diff(levels)) + 1


def test_one_status_per_chunk_carries_its_sample_nearest_a_resonance(paper):
    cfg, a = paper
    first = a.monitor.resonances[0].critical_mesh_frequency_hz
    per_rad_s = float(a.model.mesh_frequency_hz("sun", 1.0))
    # three chunks of 100: the second passes the first resonance inside the chunk
    f = np.concatenate([np.full(100, 0.5 * first), np.linspace(0.9 * first, 1.1 * first, 100), np.full(100, 0.5 * first)])
    values = f / per_rad_s
    group = np.repeat([0, 1, 2], 100)
    t = np.arange(300, dtype=np.int64) * 100_000
    result = SamplePath(a, SpeedFusion(cfg, a.model)).take(SampleBatch("/chunks", {"sun": values}, t, group), 0.0)
    s = result.statuses
    assert s.size == 3
    ev = a.monitor.evaluate(f)
    assert s.evaluation.level.tolist() == [0, 2, 0]  # the excursion into the error band is reported
    k = int(np.argmin(np.abs(ev.margin_percent[100:200]))) + 100
    assert s.stamp_ns[1] == t[k] and s.evaluation.margin_percent[1] == ev.margin_percent[k]
    assert s.level_changed.tolist() == [True, True, True]


def test_nearest_per_group_and_monotonic_stamps():
    assert nearest_per_group(np.array([0, 0, 0, 1, 1, 3]), np.array([5.0, -1.0, 1.0, 2.0, 2.0, -9.0])).tolist() == [1, 3, 5]
    assert monotonic_ns(np.array([5, 3, 7, 6, 8]), None).tolist() == [5, 5, 7, 7, 8]
    assert monotonic_ns(np.array([5, 9]), 6).tolist() == [6, 9]


def test_losses_are_counted_from_sequence_numbers_per_publisher_or_interleaved():
    from gear_dynamics_ros.ros.inputs import Decoded, LossCounter, Taken

    def take(counter, seq, publishers=None):
        t = Taken([b""] * len(seq), np.zeros(len(seq), np.int64), np.array(seq), publishers)
        return counter.add(t, Decoded(samples=len(seq)), 1.0)

    one = LossCounter("/t")
    assert [take(one, [5, 6, 7]), take(one, [8, 10, 11]), take(one, [3, 4])] == [0, 1, 0]  # a restart is no loss
    assert (one.lost_messages, one.messages) == (1, 8)
    interleaved = LossCounter("/t")  # two publishers, no GID (Jazzy): 102 is the one lost
    assert take(interleaved, [100, 1, 101, 2, 103, 3]) == 1
    by_gid = LossCounter("/t")  # with GIDs (Kilted)
    assert take(by_gid, [1, 2, 3], [b"a"] * 3) == 0 and take(by_gid, [1, 5], [b"b", b"a"]) == 1
    assert by_gid.as_dict()["detection"] == "publication sequence numbers"
    # a message at a time (the node at per-message rates) counts as the same messages in one batch
    for seq in ([5, 6, 7, 9, 12, 13, 3, 4, 8], [1, 1, 2, 5]):
        batch, singles = LossCounter("/b"), LossCounter("/s")
        take(batch, seq, [b"a"] * len(seq))
        assert sum(take(singles, [v], [b"a"]) for v in seq) == batch.lost_messages > 0
    assert LossCounter("/c", chunked=True).as_dict()["detection"] == "chunk sequence and stamps"
