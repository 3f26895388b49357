"""The node's rerun recorder (gear_dynamics_ros.ros.rerun_recorder.RerunRecorder) over a RerunStream.

Moved unchanged from test_rerun_stream.py, whose fixtures and .rrd reader are imported below.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
import test_rerun_stream
from test_rerun_stream import ROOT, Rrd, scalar_series

from gear_dynamics_ros.ros.rerun_recorder import RerunRecorder
from gear_dynamics_ros.viz.rerun_stream import RESONANCE_STATUS_TYPE, RerunStream
from gear_dynamics_ros.viz.rerun_worker.names import E_HARMONICS, E_LEVEL, E_LEVEL_LOG

pytest.importorskip("rerun.chunk")

setup, ramp = test_rerun_stream.setup, test_rerun_stream.ramp  # the fixtures, shared


def _resonance_status_class():
    try:
        from gear_dynamics_msgs.msg import ResonanceStatus
    except ImportError:
        site = ROOT / "install" / "gear_dynamics_msgs" / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
        sys.path.insert(0, str(site / "site-packages"))
        try:
            from gear_dynamics_msgs.msg import ResonanceStatus
        except ImportError:
            pytest.skip("gear_dynamics_msgs is not built (scripts/setup.sh)")
    return ResonanceStatus


def test_recorder_turns_resonance_status_messages_into_statuses(tmp_path, setup, ramp):
    ResonanceStatus = _resonance_status_class()
    model, response, monitor = setup
    statuses, ev = ramp
    path = tmp_path / "recorder.rrd"
    recorder = RerunRecorder(RerunStream("save", path=path))
    assert recorder.on_model(model, response, monitor)
    stamps = []
    for i, (_, speeds, status) in enumerate(statuses[:120]):
        msg = ResonanceStatus(
            sun_speed_rad_s=speeds["sun"],
            ring_speed_rad_s=speeds["ring"],
            carrier_speed_rad_s=speeds["carrier"],
            mesh_frequency_hz=status["mesh_frequency_hz"],
            mode_index=status["mode_index"],
            mode_frequency_hz=status["mode_frequency_hz"],
            mode_type=status["mode_type"],
            harmonic=status["harmonic"],
            margin_percent=status["margin_percent"],
            predicted_mesh_force_n=status["predicted_mesh_force_n"],
            predicted_mesh=status["predicted_mesh"],
            level=status["level"],
        )
        stamp_ns = 1_700_000_000_000_000_000 + i * 10_000_000
        stamps.append(stamp_ns)
        assert recorder.on_message("/gear_dynamics/resonance", RESONANCE_STATUS_TYPE, msg, stamp_ns)
        assert not recorder.on_message("/gear_dynamics/other", "std_msgs/msg/String", msg, stamp_ns)
    assert not recorder.on_message("/gear_dynamics/resonance", RESONANCE_STATUS_TYPE, object(), stamps[-1])
    assert (recorder.statuses, recorder.ignored, recorder.malformed) == (120, 120, 1)
    assert recorder.stream.wait_idle(120.0)  # (a bound on a hang: the worker imports rerun first)
    assert recorder.close()

    rrd = Rrd(path)
    t, values = scalar_series(rrd, f"{E_HARMONICS}/1")
    np.testing.assert_allclose(t, np.array(stamps) * 1e-9, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(values, ev.mesh_frequency_hz[:120])
    np.testing.assert_array_equal(scalar_series(rrd, E_LEVEL)[1], ev.level[:120])
    texts = rrd.series(E_LEVEL_LOG, "TextLog:text")[1]
    assert texts and f"nearest mode {statuses[0][2]['mode_index']} " in texts[0][0]


def test_recorder_sends_at_most_max_rate_but_every_level_change(tmp_path):
    """1 kHz statuses reach the viewer at <= 100 per second; a level change always does."""

    class Status:  # duck-typed ResonanceStatus
        def __init__(self, level):
            self.mesh_frequency_hz, self.margin_percent, self.level = 1000.0, 5.0, level
            self.predicted_mesh_force_n, self.mode_frequency_hz, self.harmonic = 10.0, 1100.0, 1
            self.sun_speed_rad_s = self.ring_speed_rad_s = self.carrier_speed_rad_s = 1.0

    recorder = RerunRecorder(RerunStream("off", path=None), max_rate_hz=100.0)
    change_sent = None
    for i in range(1000):  # 1 kHz; the level changes at sample 500
        recorder.on_message("/s", RESONANCE_STATUS_TYPE, Status(0 if i < 500 else 1), 1_700_000_000_000_000_000 + 1_000_000 * i)
        if i == 500:
            change_sent = recorder._last_sent[0] == 1_700_000_000_000_000_000 + 1_000_000 * i
    sent = recorder.statuses - recorder.decimated
    assert recorder.statuses == 1000
    assert 99 <= sent <= 101  # one per 10 ms, plus the level change
    assert change_sent


def test_recorder_takes_a_batch_of_statuses_at_most_max_rate_and_every_level_change(tmp_path, setup):
    """on_statuses (the node's path): 1 kHz statuses in one batch reach the .rrd decimated to the
    first of every 10 ms and every level change, with the batch's own values."""
    from gear_dynamics_ros.monitor.live import StatusBatch

    model, response, monitor = setup
    f = np.linspace(0.8, 1.2, 1000) * monitor.resonances[0].critical_mesh_frequency_hz  # through a resonance
    ev = monitor.evaluate(f)
    per_rad_s = float(model.mesh_frequency_hz("sun", 1.0))
    speeds = model.speeds("sun", f / per_rad_s)
    t_ns = 1_700_000_000_000_000_000 + np.arange(1000, dtype=np.int64) * 1_000_000
    changed = np.concatenate([[True], ev.level[1:] != ev.level[:-1]])
    batch = StatusBatch(t_ns, speeds, ["sun"], ev, changed)
    path = tmp_path / "batch.rrd"
    recorder = RerunRecorder(RerunStream("save", path=path), max_rate_hz=100.0)
    assert recorder.on_model(model, response, monitor)
    sent = recorder.on_statuses(batch, monitor)
    assert recorder.stream.wait_idle(120.0)  # (a bound on a hang: the worker imports rerun first)
    assert recorder.close()
    kept = np.flatnonzero((t_ns // 10_000_000 != np.concatenate([[-1], t_ns[:-1] // 10_000_000])) | changed)
    assert sent == kept.size and 100 <= sent <= 100 + int(changed.sum())
    assert recorder.statuses == 1000 and recorder.decimated == 1000 - sent
    t, values = scalar_series(Rrd(path), f"{E_HARMONICS}/1")
    np.testing.assert_allclose(t, t_ns[kept] * 1e-9, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(values, ev.mesh_frequency_hz[kept])
    np.testing.assert_array_equal(scalar_series(Rrd(path), E_LEVEL)[1], ev.level[kept])


def test_statuses_one_per_batch_are_decimated_as_in_one_batch(setup):
    """The node at 500 Hz hands on_statuses one status at a time: the statuses kept are the
    same as from the whole run in one batch (the first of every 10 ms and every level change)."""
    from gear_dynamics_ros.monitor.live import StatusBatch

    class Stream:  # records what reaches the stream
        def __init__(self):
            self.t = []

        def log_statuses(self, t_s, speeds, fields):
            self.t.extend(np.asarray(t_s).tolist())

    model, _response, monitor = setup
    f = np.linspace(0.8, 1.2, 600) * monitor.resonances[0].critical_mesh_frequency_hz  # through a resonance
    ev = monitor.evaluate(f)
    speeds = model.speeds("sun", f / float(model.mesh_frequency_hz("sun", 1.0)))
    t_ns = 1_700_000_000_000_000_000 + np.arange(600, dtype=np.int64) * 2_000_000  # 500 Hz
    changed = np.concatenate([[True], ev.level[1:] != ev.level[:-1]])
    whole, single = RerunRecorder(Stream(), max_rate_hz=100.0), RerunRecorder(Stream(), max_rate_hz=100.0)
    whole.on_statuses(StatusBatch(t_ns, speeds, ["sun"], ev, changed), monitor)
    for i in range(600):
        keep = np.array([i])
        single.on_statuses(
            StatusBatch(t_ns[keep], {m: v[keep] for m, v in speeds.items()}, ["sun"], ev.take(keep), changed[keep]), monitor
        )
    assert changed[1:].any()  # the run passes a band edge
    assert single.stream.t == whole.stream.t and len(whole.stream.t) >= 121  # one per 10 ms of the 1.2 s, and the changes
    assert (single.statuses, single.decimated) == (whole.statuses, whole.decimated) == (600, 600 - len(whole.stream.t))
