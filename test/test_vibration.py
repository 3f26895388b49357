"""Vibration chunks in: every reason a chunk is refused is counted, nothing raises, good samples are kept."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gear_dynamics_ros.monitor.vibration import CHUNK_REASONS, DROPPED_REASONS, ChannelConfig, ChannelStream, unit_scale

RATE = 20000.0
N = 1000  # samples per chunk: 50 ms


def stream(**kw) -> ChannelStream:
    return ChannelStream(ChannelConfig("ring_radial", "m/s^2", RATE, **kw))


def chunk(k: int, n: int = N, offset_s: float = 0.0):
    """(start, rate, unit, samples) of chunk k of a contiguous stream."""
    return (k * N / RATE + offset_s, RATE, "m/s^2", np.sin(np.arange(k * N, k * N + n) * 0.01))


def test_a_clean_stream_is_one_run_with_every_sample():
    s = stream()
    verdicts = [s.add(*chunk(k)) for k in range(10)]
    assert [v.reason for v in verdicts] == [""] * 10
    assert s.samples == 10 * N and s.runs == 1
    assert all(v.run.number == 0 and v.run.first == k * N for k, v in enumerate(verdicts))
    assert not any(s.counts.values())


def test_stamps_jittering_within_the_tolerance_continue_the_run_by_sample_count():
    s = stream(stamp_tolerance_s=0.002)
    rng = np.random.default_rng(0)
    verdicts = [s.add(*chunk(k, offset_s=rng.uniform(-0.0015, 0.0015))) for k in range(20)]
    assert s.runs == 1 and not any(s.counts.values())
    assert verdicts[-1].run.first == 19 * N  # placed by counting, not by the stamp


@pytest.mark.parametrize(
    "bad, reason",
    [
        ((0.1, RATE, "m/s^2", np.zeros(0)), "empty"),
        ((0.05, RATE, "N", np.zeros(N)), "wrong_unit"),
        ((0.05, RATE, "furlongs", np.zeros(N)), "wrong_unit"),
        ((0.05, 10000.0, "m/s^2", np.zeros(N)), "wrong_rate"),
        ((0.05, math.nan, "m/s^2", np.zeros(N)), "wrong_rate"),
        ((math.inf, RATE, "m/s^2", np.zeros(N)), "wrong_rate"),
        ((0.05, RATE, "m/s^2", np.r_[np.zeros(N - 1), np.nan]), "nan"),
        ((0.05, RATE, "m/s^2", np.full(N, np.inf)), "nan"),
        ((0.05, RATE, "m/s^2", np.array(["a"] * N)), "nan"),
    ],
)
def test_each_bad_chunk_is_counted_by_its_reason_and_dropped(bad, reason):
    s = stream()
    s.add(*chunk(0))
    v = s.add(*bad)
    assert v.reason == reason and v.used == 0 and v.run is None
    assert s.counts[reason] == 1 and sum(s.counts.values()) == 1
    assert s.dropped_samples[reason] == np.asarray(bad[3]).size
    v = s.add(*chunk(1 if reason == "empty" else 2))
    if reason == "empty":  # nothing missing: the run goes on
        assert v.reason == "" and v.run.number == 0
    elif not math.isfinite(bad[0]):  # a chunk without a usable stamp: where its samples were is unknown
        assert v.reason == "gapped" and v.run.number == 1
    else:  # the chunk after a dropped one where it was due starts a new run, not counted as gapped
        assert v.reason == "" and v.run.number == 1 and s.counts["gapped"] == 0


def test_clipped_is_full_scale_in_the_channel_unit():
    s = ChannelStream(ChannelConfig("acc", "g", RATE, full_scale=50.0))
    assert s.add(0.0, RATE, "g", np.full(N, 10.0)).reason == ""
    assert s.add(0.05, RATE, "m/s^2", np.full(N, 49.0 * 9.80665)).reason == ""  # just below 50 g in m/s²
    assert s.add(0.10, RATE, "g", np.r_[np.zeros(N - 1), -50.0]).reason == "clipped"
    assert s.counts["clipped"] == 1


def test_late_overlapping_and_gapped():
    s = stream()
    s.add(*chunk(0))
    s.add(*chunk(1))
    assert s.add(*chunk(0)).reason == "late"  # entirely before the next sample
    v = s.add(*chunk(2, offset_s=-0.01))  # starts 200 samples early
    assert v.reason == "overlapping" and v.used == N - 200 and v.run.first == 2 * N
    assert s.dropped_samples["overlapping"] == 200
    v = s.add(*chunk(5))  # two chunks missing
    assert v.reason == "gapped" and v.run.number == 1 and v.run.first == 0
    assert v.run.start_s == pytest.approx(5 * N / RATE)
    assert s.counts["late"] == 1 and s.counts["overlapping"] == 1 and s.counts["gapped"] == 1


def test_units_are_converted_to_si():
    assert unit_scale("g") == ("acceleration", 9.80665)
    assert unit_scale("mm/s^2") == ("acceleration", pytest.approx(1e-3))
    assert unit_scale("kN") == ("force", pytest.approx(1e3))
    s = ChannelStream(ChannelConfig("acc", "g", RATE))
    v = s.add(0.0, RATE, "g", np.ones(N))
    assert np.allclose(v.run.samples, 9.80665)


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"unit": "kelvin"}, "unit"),
        ({"sample_rate_hz": 0.0}, "sample_rate_hz"),
        ({"full_scale": -1.0}, "full_scale"),
        ({"direction": "sideways"}, "direction"),
        ({"direction": "axial"}, "radius_m"),
        ({"member": "planet"}, "member"),
    ],
)
def test_a_bad_channel_configuration_names_the_field(kw, field):
    args = {"name": "acc", "unit": "m/s^2", "sample_rate_hz": RATE, **kw}
    with pytest.raises(ValueError, match=field):
        ChannelConfig(**args)


chunks = st.tuples(
    st.sampled_from([0, 1, 2, 5, 999]),  # chunk slot (with repeats and jumps)
    st.floats(-0.01, 0.01),  # stamp offset [s]
    st.sampled_from([RATE, RATE, RATE, 10000.0]),
    st.sampled_from(["m/s^2", "m/s^2", "g", "N", "?"]),
    st.integers(0, 1500),
    st.sampled_from(["ok", "ok", "ok", "nan", "huge"]),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(chunks, max_size=30))
def test_any_sequence_of_chunks_is_accounted_for_and_never_raises(sequence):
    s = ChannelStream(ChannelConfig("acc", "m/s^2", RATE, full_scale=100.0))
    total = 0
    slot = 0
    for step, offset, rate, unit, n, kind in sequence:
        slot += step
        x = np.ones(n)
        if kind == "nan" and n:
            x[n // 2] = np.nan
        if kind == "huge":
            x *= 1e6
        v = s.add(slot * N / RATE + offset, rate, unit, x)
        assert v.reason in ("",) + CHUNK_REASONS
        assert (v.used == 0) == (v.reason in DROPPED_REASONS or n == 0 or v.used == 0)
        total += n
    dropped = sum(s.dropped_samples[r] for r in DROPPED_REASONS) + s.dropped_samples["overlapping"]
    assert s.samples + dropped == total
    assert s.chunks == len(sequence)


def _runs_by_number(pieces) -> dict:
    """The samples of each run, joined from its pieces (checking that the pieces follow on each other)."""
    out: dict = {}
    for run in pieces:
        start, held = out.setdefault(run.number, (run.start_s, []))
        assert run.start_s == start and run.first == sum(p.size for p in held)
        held.append(run.samples)
    return {k: (start, np.concatenate(held)) for k, (start, held) in out.items()}


#: chunks that mostly continue the previous one (the replay's clean stretches), with every kind of fault among them
following_chunks = st.tuples(
    st.sampled_from(["next"] * 6 + ["gap", "overlap", "late"]),  # where the chunk starts against the previous one's end
    st.floats(-0.0015, 0.0015),  # stamp jitter [s] (the tolerance is 2 ms)
    st.sampled_from([RATE] * 6 + [RATE * (1 + 1e-7), 10000.0, math.nan]),
    st.sampled_from(["m/s^2"] * 6 + ["g", "N", "?"]),
    st.sampled_from([N] * 4 + [0, 1, 37, 1500]),
    st.sampled_from(["ok"] * 5 + ["nan", "huge", "above"]),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(following_chunks, max_size=40), st.sampled_from(["float64", "float32", "int16"]), st.sampled_from([0.0, 100.0]))
def test_add_chunks_takes_a_sequence_exactly_as_add_one_by_one(sequence, dtype, full_scale):
    """The replay's bulk intake (clean stretches checked as arrays) against the node's chunk-by-chunk
    add: the same counts by reason, the same runs with the same samples, bit for bit."""
    config = ChannelConfig("acc", "m/s^2", RATE, full_scale=full_scale)
    one_by_one, bulk = ChannelStream(config), ChannelStream(config)
    starts, rates, units, parts, end = [], [], [], [], 0.0
    for where, jitter, rate, unit, n, kind in sequence:
        # amplitudes below, just above and far above the full scale (100)
        x = np.sin(np.arange(n) * 0.3 + 0.1) * {"ok": 50.0, "nan": 50.0, "huge": 1e6, "above": 150.0}[kind]
        if kind == "nan" and n and dtype != "int16":
            x[n // 2] = np.nan
        start = end + jitter + {"next": 0.0, "gap": 0.01, "overlap": -0.005, "late": -1.0}[where]
        end = start + n / RATE
        starts.append(start)
        rates.append(rate)
        units.append(unit)
        parts.append(x.astype(dtype) if dtype != "int16" else np.clip(x, -3e4, 3e4).astype(dtype))
    verdicts = [one_by_one.add(s, r, u, x) for s, r, u, x in zip(starts, rates, units, parts, strict=True)]
    expected = [v.run for v in verdicts if v.run]
    samples = np.concatenate(parts) if parts else np.zeros(0, dtype)
    offsets = np.concatenate([[0], np.cumsum([p.size for p in parts], dtype=np.int64)])
    got = bulk.add_chunks(np.array(starts), np.array(rates), np.array(units, dtype=object), samples, offsets)
    assert bulk.diagnostics() == one_by_one.diagnostics()
    a, b = _runs_by_number(expected), _runs_by_number(got)
    assert a.keys() == b.keys()
    for k in a:
        assert a[k][0] == b[k][0] and a[k][1].dtype == b[k][1].dtype and np.array_equal(a[k][1], b[k][1], equal_nan=True)


def test_add_chunks_joins_a_clean_stream_into_one_piece_and_stops_at_a_bad_chunk():
    s = stream()
    parts = [chunk(k)[3] for k in range(6)]
    parts[3] = parts[3].copy()
    parts[3][7] = np.nan
    offsets = np.concatenate([[0], np.cumsum([p.size for p in parts])])
    starts = np.arange(6) * N / RATE
    pieces = s.add_chunks(starts, np.full(6, RATE), np.array(["m/s^2"] * 6, dtype=object), np.concatenate(parts), offsets)
    # chunk 0 starts the run (add), 1-2 continue it as one piece, 3 is dropped (nan), 4 starts a new run, 5 continues it
    assert [(p.number, p.first, p.samples.size) for p in pieces] == [(0, 0, N), (0, N, 2 * N), (1, 0, N), (1, N, N)]
    assert s.counts["nan"] == 1 and s.chunks == 6 and s.samples == 5 * N
