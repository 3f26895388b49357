"""RerunStream: what lands in the .rrd, and how it copes with missing, dying or frozen viewers and workers.

Files are read back with rerun 0.41's own reader (``rerun.chunk.RrdReader``). The gRPC
receiver is the real rerun binary of the worker's rerun-sdk, run headless on 127.0.0.1 with
``--save`` (``CI=1`` and a private ``HOME``: no analytics, nothing written to ~).

The worker runs under this interpreter and, for the tests taking ``worker_python``, also
under the one ``GEAR_DYNAMICS_TEST_RERUN_PYTHON`` names (e.g. a venv with rerun-sdk 0.23.1
and numpy 1.26: the Ubuntu 24.04 case); without it those cases skip.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from gear_dynamics_ros.model.gearset_model import GearSetModel
from gear_dynamics_ros.monitor.resonance import ResonanceMonitor
from gear_dynamics_ros.viz.rerun_stream import RerunStream, probe, viewer_executable
from gear_dynamics_ros.viz.rerun_worker import names

# rerun-sdk, and the pyarrow it brings, are optional: the floors venvs (scripts/floors.sh) have neither
pa = pytest.importorskip("pyarrow", reason="rerun-sdk is not installed (pyarrow comes with it)")
rr_chunk = pytest.importorskip("rerun.chunk", reason="rerun-sdk is not installed")

ROOT = Path(__file__).resolve().parents[1]
LOGGER = "gear_dynamics_ros.viz.rerun_stream"
SAMPLES = 300
OTHER_PYTHON = os.environ.get("GEAR_DYNAMICS_TEST_RERUN_PYTHON", "")
WORKER_RERUN_VERSION = __import__("rerun").__version__


@dataclass(frozen=True)
class WorkerPython:
    """An interpreter for the worker: the ``python`` argument, its rerun-sdk, its viewer binary."""

    python: str
    rerun_version: str
    viewer: str

    @property
    def footers(self) -> bool:
        return tuple(int(x) for x in self.rerun_version.split(".")[:2]) >= (0, 25)


def other_worker_python() -> WorkerPython:
    code = (
        "import json, os, importlib.util, rerun; s = importlib.util.find_spec('rerun_cli'); "
        "print(json.dumps([rerun.__version__, os.path.join(s.submodule_search_locations[0], 'rerun')]))"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "_ROS_WHEELS_BOOTSTRAP_COMPLETE")}
    out = subprocess.run([OTHER_PYTHON, "-c", code], capture_output=True, text=True, env=env, timeout=120, check=True)
    version, viewer = json.loads(out.stdout)
    return WorkerPython(OTHER_PYTHON, version, viewer)


@pytest.fixture(scope="module", params=["this", "other"])
def worker_python(request) -> WorkerPython:
    if request.param == "this":
        return WorkerPython("", WORKER_RERUN_VERSION, viewer_executable())
    if not OTHER_PYTHON:
        pytest.skip("GEAR_DYNAMICS_TEST_RERUN_PYTHON names no interpreter with another rerun-sdk (e.g. 0.23.1)")
    return other_worker_python()


# ---------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def setup():
    model = GearSetModel.from_file()
    response = model.run_forced_response()
    monitor = ResonanceMonitor(model)
    return model, response, monitor


@pytest.fixture(scope="module")
def ramp(setup):
    """A sun-speed ramp through the first excited resonances, as (t, speeds, status) tuples."""
    model, _, monitor = setup
    sun = np.linspace(10.0, 450.0, SAMPLES)  # rad/s: f_m from 75 Hz to 3.4 kHz
    ev = monitor.evaluate(model.mesh_frequency_hz("sun", sun))
    speeds = model.speeds("sun", sun)
    out = []
    for i in range(SAMPLES):
        t = 1_000.0 + 0.01 * i
        out.append((t, {m: float(speeds[m][i]) for m in speeds}, monitor.describe(ev, i)))
    return out, ev


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(condition, timeout: float = 15.0) -> bool:
    """Poll a condition (not a timing assertion: the timeout only bounds a hang)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


def warnings_from_stream(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == LOGGER and r.levelno >= logging.WARNING]


class Receiver:
    """A real rerun gRPC receiver (the viewer binary, headless, saving to .rrd)."""

    def __init__(self, tmp: Path, port: int, name: str, exe: str | None = None):
        self.path = tmp / name
        self.port = port
        home = tmp / "home"
        home.mkdir(exist_ok=True)
        env = dict(os.environ, CI="1", HOME=str(home), XDG_CONFIG_HOME=str(home / ".config"), XDG_DATA_HOME=str(home))
        self.log = open(tmp / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop()
        exe = exe or viewer_executable()
        assert exe, "rerun binary not found"
        self.proc = subprocess.Popen(
            [exe, "--bind", "127.0.0.1", "--port", str(port), "--save", str(self.path)],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        if not wait_for(lambda: probe("127.0.0.1", port) or self.proc.poll() is not None):
            self.stop()
            pytest.fail("the rerun receiver did not start listening")
        if self.proc.poll() is not None:
            self.stop()
            pytest.fail(f"the rerun receiver exited: {(tmp / f'{name}.log').read_text(errors='replace')[-500:]}")

    def holds(self, prefix: str, rows: int) -> bool:
        """True once the (growing) .rrd has at least ``rows`` rows under ``prefix``."""
        try:
            chunks = rr_chunk.RrdReader(self.path).stream().to_chunks()
        except (OSError, RuntimeError, ValueError):  # not there yet, or cut mid-message
            return False
        return sum(c.num_rows for c in chunks if c.entity_path.lstrip("/").startswith(prefix)) >= rows

    def kill(self) -> None:
        self.proc.kill()  # SIGKILL, this pid only
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)  # the receiver's clean exit (finishes the .rrd)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()
        self.log.close()


# ---------------------------------------------------------------------------- reading back


def _column(rb, field) -> list:
    """A record-batch column as Python values; time columns as int64 nanoseconds."""
    column = rb.column(field.name)
    if pa.types.is_timestamp(field.type) or pa.types.is_duration(field.type):
        column = column.cast(pa.int64())
    return column.to_pylist()


class Rrd:
    """Rows of one .rrd, per entity, through rerun's own reader."""

    def __init__(self, path):
        reader = rr_chunk.RrdReader(path)
        self.recordings = reader.recordings()
        self.blueprints = reader.blueprints()
        self.static: dict[str, dict] = defaultdict(dict)
        self.temporal: dict[str, list] = defaultdict(list)
        for chunk in reader.stream().to_chunks():
            rb = chunk.to_record_batch()
            path = chunk.entity_path.lstrip("/")
            cols = {f.name: _column(rb, f) for f in rb.schema if not f.name.startswith("rerun.")}
            if chunk.is_static:
                for name, values in cols.items():
                    self.static[path][name] = values[-1]
            else:
                for i in range(rb.num_rows):
                    self.temporal[path].append({name: values[i] for name, values in cols.items()})
        self.blueprint_rows = []
        for store in self.blueprints:
            for chunk in reader.stream(store=store).to_chunks():
                rb = chunk.to_record_batch()
                for i in range(rb.num_rows):
                    row = {f.name: _column(rb, f)[i] for f in rb.schema if not f.name.startswith("rerun.")}
                    self.blueprint_rows.append((chunk.entity_path, row))

    def series(self, path: str, component: str = "Scalars:scalars"):
        """(time [s], values) of a temporal entity, sorted by time, rows without it skipped."""
        rows = sorted((r for r in self.temporal[path] if r.get(component) is not None), key=lambda r: r["time"])
        t = np.array([r["time"] for r in rows], dtype=np.int64) * 1e-9
        return t, [r[component] for r in rows]


def scalar_series(rrd: Rrd, path: str):
    t, values = rrd.series(path)
    assert all(len(v) == 1 for v in values), path
    return t, np.array([v[0] for v in values])


# ---------------------------------------------------------------------------- save mode


def check_recording(path, setup, ramp, recording_id: str) -> Rrd:
    """The .rrd holds the model, every status of the ramp, and the blueprint, exactly."""
    model, response, monitor = setup
    statuses, ev = ramp
    rrd = Rrd(path)
    assert [r.recording_id for r in rrd.recordings] == [recording_id]
    assert rrd.recordings[0].application_id == "gear_dynamics"
    times = np.array([t for t, _, _ in statuses])
    f_m = ev.mesh_frequency_hz

    # spectra: one strip per mesh, points = (mesh frequency, response.peak[:, k]) in Hz and N
    curves = {
        p.removeprefix(names.E_SPECTRA_CURVES + "/"): c for p, c in rrd.static.items() if p.startswith(names.E_SPECTRA_CURVES)
    }
    assert sorted(curves) == sorted(response.mesh_names)
    for k, name in enumerate(response.mesh_names):
        (strip,) = curves[name]["LineStrips2D:strips"]
        xy = np.array(strip)
        np.testing.assert_allclose(xy[:, 0], response.mesh_frequency_hz, rtol=1e-6)
        np.testing.assert_allclose(xy[:, 1], response.peak[:, k], rtol=1e-6, atol=1e-6 * response.peak.max())
    left = rrd.static[f"{names.E_SPECTRA_CURVES}/sun-planet-1-left"]["LineStrips2D:colors"]
    right = rrd.static[f"{names.E_SPECTRA_CURVES}/sun-planet-1-right"]["LineStrips2D:colors"]
    ring = rrd.static[f"{names.E_SPECTRA_CURVES}/ring-planet-1-left"]["LineStrips2D:colors"]
    assert len({left[0], right[0], ring[0]}) == 3  # sun/ring and left/right distinguished
    # the plot frame maps the top of the spectra to the view box (y up: negative scale)
    scale = rrd.static[names.E_SPECTRA_PLOT]["Transform3D:scale"][0]
    assert scale[0] > 0 > scale[1]
    assert -scale[1] * 1.05 * response.peak.max() == pytest.approx(600.0, rel=1e-5)

    # natural frequencies: the bar charts together hold every mode group once
    bars = {}
    for p, comps in rrd.static.items():
        if p.startswith(names.E_NATURAL + "/"):
            values = comps["BarChart:values"][0]["buffer"]
            if "BarChart:abscissa" in comps:
                bars.update(zip(comps["BarChart:abscissa"][0]["buffer"], values, strict=True))
            else:  # rerun-sdk 0.23: bars at x = mode number, zeros between
                bars.update((float(k), v) for k, v in enumerate(values) if v != 0)
    # up to the Campbell diagram's top (1.2 x the highest excited mode); the summary has them all
    top = 1.2 * max(r.frequency_hz for r in monitor.resonances)
    groups = [g for g in model.modal.groups if g.frequency_hz <= top]
    assert 10 < len(groups) < len(model.modal.groups)
    assert sorted(bars) == [float(g.number) for g in groups]
    np.testing.assert_allclose([bars[float(g.number)] for g in groups], [g.frequency_hz for g in groups])
    summary = rrd.static[names.E_SUMMARY]["TextDocument:text"][0]
    assert model.gearset.name in summary and summary.count("\n| ") >= len(model.modal.groups)

    # Campbell: one horizontal line per excited mode group, crossings where l f_m = f_mode
    campbell = model.run_campbell(stagger=monitor.stagger, max_frequency_hz=1.2 * max(r.frequency_hz for r in monitor.resonances))
    mode_lines = rrd.static[names.E_CAMPBELL_MODES]["LineStrips2D:strips"]
    assert sorted(s[0][1] for s in mode_lines) == pytest.approx(sorted({r.frequency_hz for r in monitor.resonances}), rel=1e-6)
    assert all(s[0][1] == s[1][1] for s in mode_lines)
    # their labels right of the frame, in the modes' order, never closer than a label's height
    label_xy = np.array(rrd.static[names.E_CAMPBELL_MODE_LABELS]["Points2D:positions"])
    scale_y = -rrd.static["campbell/plot"]["Transform3D:scale"][0][1]
    assert (label_xy[:, 0] > campbell.speed_rpm[-1]).all()
    assert (np.diff(label_xy[:, 1]) * scale_y >= 22.0 * (1 - 1e-4)).all()  # float32 positions
    assert len(rrd.static[names.E_CAMPBELL_MODE_LABELS]["Points2D:labels"]) == len(mode_lines)
    expected = sorted((campbell.crossing_speed_rpm(r), r.frequency_hz) for r in monitor.resonances)
    crossings = sorted(map(tuple, rrd.static[names.E_CAMPBELL_CROSSINGS]["Points2D:positions"]))
    np.testing.assert_allclose(crossings, expected, rtol=1e-6)

    # live series: exactly what was logged, one row per status
    L = model.gearset.excitation.harmonics
    for l in range(1, L + 1):
        t, values = scalar_series(rrd, f"{names.E_HARMONICS}/{l}")
        np.testing.assert_allclose(t, times, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(values, l * f_m)
    np.testing.assert_array_equal(scalar_series(rrd, names.E_MARGIN)[1], ev.margin_percent)
    np.testing.assert_array_equal(scalar_series(rrd, names.E_LEVEL)[1], ev.level)
    np.testing.assert_array_equal(scalar_series(rrd, names.E_FORCE)[1], ev.force_n)

    # reference lines: every excited mode frequency, and the margin bands, as constant series
    t_ref, refs = rrd.series(names.E_MODE_LINES)
    assert len(t_ref) >= 2 and t_ref[0] == pytest.approx(times[0]) and t_ref[-1] >= times[-1] - 1.0
    assert all(r == refs[0] for r in refs)
    assert sorted(refs[0]) == pytest.approx(sorted({r.frequency_hz for r in monitor.resonances}))
    bands = monitor.bands
    assert rrd.series(names.E_BANDS)[1][0] == [-bands.warn_percent, -bands.error_percent, bands.error_percent, bands.warn_percent]

    # the operating point on the Campbell diagram: (sun speed [rpm], f_m [Hz]) per status
    for entity in (names.E_OPERATING_PATH, names.E_OPERATING_POINT):
        t, positions = rrd.series(entity, "Points2D:positions")
        assert len(t) == SAMPLES
        xy = np.array([p[0] for p in positions])
        sun_rpm = np.array([s["sun"] for _, s, _ in statuses]) * 60 / (2 * math.pi)
        np.testing.assert_allclose(xy[:, 0], sun_rpm, rtol=1e-6)
        np.testing.assert_allclose(xy[:, 1], f_m, rtol=1e-6)

    # text log: the initial level and every change, in order
    changes = [0] + [i for i in range(1, SAMPLES) if ev.level[i] != ev.level[i - 1]]
    assert len(changes) > 2  # the ramp does cross resonances
    t_log, texts = rrd.series(names.E_LEVEL_LOG, "TextLog:text")
    np.testing.assert_allclose(t_log, times[changes], atol=1e-6)
    level_names = ("OK", "WARN", "ERROR")
    assert [text[0].split(" ")[0].rstrip(":") for text in texts] == [level_names[ev.level[i]] for i in changes]
    assert [lv[0] for lv in rrd.series(names.E_LEVEL_LOG, "TextLog:level")[1]] == [
        ("INFO", "WARN", "ERROR")[ev.level[i]] for i in changes
    ]

    # the blueprint travelled with the recording
    assert rrd.blueprints and rrd.blueprints[0].application_id == "gear_dynamics"
    views = {
        row["ViewBlueprint:space_origin"][0]: row["ViewBlueprint:class_identifier"][0]
        for _, row in rrd.blueprint_rows
        if "ViewBlueprint:class_identifier" in row
    }
    assert views == {
        "live/frequency": "TimeSeries",
        "live/margin": "TimeSeries",
        "live/level": "TimeSeries",
        "live/force": "TimeSeries",
        "live/speeds": "TimeSeries",
        "campbell": "2D",
        "spectra": "2D",
        "model/natural_frequencies": "BarChart",
        "model/summary": "TextDocument",
        "events": "TextLog",
    }
    overrides = {
        path
        for path, row in rrd.blueprint_rows
        if f"/overrides/{names.E_OPERATING_PATH}" in path and "VisibleTimeRanges:ranges" in row
    }
    assert len(overrides) == 1  # the Campbell view shows the whole operating path
    return rrd


@pytest.mark.parametrize("footer", [True, False], ids=["footer-kept", "footer-at-close"])
def test_save_mode_writes_model_statuses_and_blueprint(tmp_path, setup, ramp, worker_python, footer):
    model, response, monitor = setup
    statuses, ev = ramp
    path = tmp_path / "run.rrd"
    stream = RerunStream("save", path=path, recording_id="test-save", python=worker_python.python, rrd_footer=footer)
    assert stream.log_model(model, response, monitor)
    accepted = [stream.log_status(t, speeds, status) for t, speeds, status in statuses]
    assert all(accepted)
    assert stream.close(timeout=60.0)
    assert stream.stats() | {"queued": 0} == {
        "logged": SAMPLES + 1,
        "dropped": 0,
        "discarded": 0,
        "errors": 0,
        "queued": 0,
        "connect_attempts": 0,
        "state": "closed",
        "mode": "save",
        "last_error": None,
        "problem": None,
        "restarts": 0,
        "rerun_version": worker_python.rerun_version,
    }
    assert stream.files == [str(path)]
    check_recording(path, setup, ramp, "test-save")
    # the file is finished: with its footer (rerun >= 0.25), however it was written
    verify = [viewer_executable(), "rrd", "verify", str(path)]
    if not worker_python.footers:
        verify.insert(3, "--check-footers=false")  # rerun-sdk 0.23 writes no footers at all
    done = subprocess.run(verify, capture_output=True, text=True, timeout=120, env=dict(os.environ, CI="1"))
    assert done.returncode == 0, done.stderr[-2000:]
    assert not list(tmp_path.glob("*tmp*"))


def test_close_returns_in_time_and_the_worker_finishes_the_file(tmp_path, setup, ramp):
    """A close timeout shorter than the footer's rewrite: close returns, the worker completes the file."""
    model, response, monitor = setup
    statuses, ev = ramp
    path = tmp_path / "long.rrd"
    # every status its own frame and chunks (~15 per status): many chunks for the footer to index
    stream = RerunStream("save", path=path, rrd_footer=False, save_chunk_s=0.0, batch_size=1, queue_size=10 * SAMPLES)
    assert stream.log_model(model, response, monitor)
    for _ in range(2):
        for t, speeds, status in statuses:
            assert stream.log_status(t, speeds, status)
    assert stream.wait_idle(300.0) and stream.logged == 2 * SAMPLES + 1
    pid = stream.worker_pid
    t0 = time.monotonic()
    assert stream.close(timeout=0.5)
    assert time.monotonic() - t0 < 0.5 + 10.0  # the timeout, and slack for a loaded machine
    assert wait_for(lambda: not os.path.exists(f"/proc/{pid}"), timeout=300.0)  # the worker ends by itself
    done = subprocess.run([viewer_executable(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    t, f_m = scalar_series(Rrd(path), f"{names.E_HARMONICS}/1")
    assert t.size == 2 * SAMPLES and not list(tmp_path.glob("*tmp*"))


def test_bulk_statuses_write_what_one_at_a_time_writes(tmp_path, setup, ramp, worker_python):
    """log_statuses (arrays, as the replay has them) gives the same recording as log_status."""
    model, response, monitor = setup
    statuses, ev = ramp
    path = tmp_path / "bulk.rrd"
    stream = RerunStream("save", path=path, recording_id="test-bulk", python=worker_python.python)
    assert stream.log_model(model, response, monitor)
    t = np.array([t for t, _, _ in statuses])
    speeds = {m: np.array([s[m] for _, s, _ in statuses]) for m in ("sun", "ring", "carrier")}
    fields = {k: [st[k] for _, _, st in statuses] for k in statuses[0][2]}
    assert stream.log_statuses(t[:100], {m: v[:100] for m, v in speeds.items()}, {k: v[:100] for k, v in fields.items()}) == 100
    assert stream.log_statuses(t[100:], {m: v[100:] for m, v in speeds.items()}, {k: v[100:] for k, v in fields.items()}) == 200
    assert stream.close(timeout=60.0)
    assert (stream.logged, stream.dropped, stream.discarded, stream.errors) == (SAMPLES + 1, 0, 0, 0)
    check_recording(path, setup, ramp, "test-bulk")


def test_bulk_statuses_that_do_not_fit_or_do_not_match_are_dropped(tmp_path, ramp, caplog):
    statuses, _ = ramp
    stream = RerunStream("save", path=tmp_path / "b.rrd", queue_size=100, autostart=False)
    t = np.array([t for t, _, _ in statuses])
    level = np.array([st["level"] for _, _, st in statuses])
    with caplog.at_level(logging.INFO, logger=LOGGER):
        assert stream.log_statuses(t[:101], {}, {"level": level[:101]}) == 0  # more than the queue holds
        assert stream.log_statuses(t[:50], {"sun": t[:49]}, {"level": level[:50]}) == 0
        assert stream.log_statuses(t[:50], {"planet": t[:50]}, {}) == 0
        assert stream.log_statuses(t[:50], {}, {"mode_type": ["x"] * 49}) == 0
        assert stream.log_statuses(t[:100], {}, {"level": level[:100]}) == 100
    assert stream.dropped == 101 + 3 * 50 and stream.stats()["queued"] == 100
    messages = [r.getMessage() for r in caplog.records if r.name == LOGGER]
    assert "speeds['sun'] has shape (49,); it must match t_seconds, (50,)" in messages[0]
    assert messages[0].startswith("rerun stream: log_statuses got malformed columns") and len(messages) == 3
    assert "allowed: ['sun', 'ring', 'carrier']" in messages[1] and "statuses['mode_type'] has 49 values" in messages[2]
    assert stream.close(1.0)


def test_save_mode_opens_no_listening_socket(tmp_path, setup, ramp):
    """save mode writes a file and nothing else: no socket of this process or its worker listens."""

    def listening_inodes() -> set[str]:
        listening = set()
        for table in ("/proc/net/tcp", "/proc/net/tcp6"):
            with open(table) as f:
                for line in f.readlines()[1:]:
                    fields = line.split()
                    if fields[3] == "0A":  # TCP_LISTEN
                        listening.add(fields[9])
        return listening

    def socket_inodes(pid="self") -> set[str]:
        out = set()
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("socket:["):
                out.add(target[8:-1])
        return out

    if not os.path.exists("/proc/net/tcp"):
        pytest.skip("needs Linux /proc")
    model, response, monitor = setup
    before = socket_inodes() & listening_inodes()
    stream = RerunStream("save", path=tmp_path / "x.rrd")
    stream.log_model(model, response, monitor)
    for t, speeds, status in ramp[0][:50]:
        stream.log_status(t, speeds, status)
    assert stream.wait_idle(30.0) and stream.logged == 51
    assert socket_inodes() & listening_inodes() == before
    assert not socket_inodes(stream.worker_pid) & listening_inodes()
    assert stream.close(10.0)


def test_the_worker_runs_at_the_niceness_asked_for_above_this_process(tmp_path, setup, ramp):
    """The node's rerun worker yields to the node (ros/rerun_recorder.RERUN_WORKER_NICENESS)."""
    model, response, monitor = setup
    stream = RerunStream("save", path=tmp_path / "n.rrd", worker_niceness=3)
    stream.log_model(model, response, monitor)
    for t, speeds, status in ramp[0][:20]:
        stream.log_status(t, speeds, status)
    assert stream.wait_idle(30.0) and stream.logged == 21
    expected = min(19, os.getpriority(os.PRIO_PROCESS, 0) + 3)
    assert os.getpriority(os.PRIO_PROCESS, stream.worker_pid) == expected
    assert stream.close(10.0)


def test_save_to_an_unwritable_place_is_a_quiet_no_op(tmp_path, setup, ramp, caplog):
    model, response, monitor = setup
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    stream = RerunStream("save", path=blocker / "run.rrd")
    with caplog.at_level(logging.INFO, logger=LOGGER):
        stream.log_model(model, response, monitor)
        for t, speeds, status in ramp[0][:100]:
            assert stream.log_status(t, speeds, status)
        assert stream.wait_idle(30.0)
        assert stream.close(5.0)
    assert stream.errors == 1 and stream.logged == 0 and stream.discarded == 101
    assert len(warnings_from_stream(caplog)) == 1


def test_replay_rrd_holds_every_timeline_row(tmp_path):
    """The replay writes its timeline in bulk; the .rrd holds every row, finished with its footer."""
    from test_replay import RAMP_RPM, write_bag

    from gear_dynamics_ros.replay import replay, write_outputs

    bag = write_bag(tmp_path / "ramp.mcap", RAMP_RPM)
    paths = write_outputs(replay(bag, "/sun_speed", progress=None), tmp_path / "out", period=0.0)
    assert "rrd_error" not in paths and paths["rrd"] == str(tmp_path / "out" / "replay.rrd")
    line = json.loads((tmp_path / "out" / "timeline.json").read_text())
    rrd = Rrd(paths["rrd"])
    t, f_m = scalar_series(rrd, f"{names.E_HARMONICS}/1")
    np.testing.assert_allclose(t, line["time_s"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(f_m, line["mesh_frequency_hz"], rtol=1e-8)  # timeline.json: 9 significant digits
    np.testing.assert_array_equal(scalar_series(rrd, names.E_LEVEL)[1], line["level"])
    texts = [text[0] for text in rrd.series(names.E_LEVEL_LOG, "TextLog:text")[1]]
    assert len(texts) == 1 + int(np.count_nonzero(np.diff(line["level"])))
    assert all("?" not in text for text in texts)  # mode number and type known for every change
    done = subprocess.run([viewer_executable(), "rrd", "verify", paths["rrd"]], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


def test_the_replay_command_starts_the_rrd_worker_before_the_analysis(tmp_path, monkeypatch, capsys):
    """`gear-dynamics replay` starts the rerun worker (and the drawing process) before it reads
    the bag; the early .rrd, written as replay.partial.rrd, ends as replay.rrd with every row."""
    from test_replay import RAMP_RPM, write_bag

    from gear_dynamics_ros import replay as replay_module
    from gear_dynamics_ros import replay_command
    from gear_dynamics_ros.cli import main

    bag = write_bag(tmp_path / "ramp.mcap", RAMP_RPM)
    out = tmp_path / "out"
    started = []

    class Recorded(replay_command.EarlyOutputs):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            started.append(self)

    analysis = replay_module.replay

    def replay_after_the_start(*args, **kwargs):
        early = started[0]  # made before the replay: IndexError otherwise
        deadline = time.monotonic() + 30.0
        while early.stream.worker_pid is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert early.stream.worker_pid is not None, "no rerun worker before the analysis"
        assert early.png.proc.poll() is None  # the drawing process, importing matplotlib
        assert early.stream.path == str(out / replay_command.PARTIAL_RRD)
        return analysis(*args, **kwargs)

    monkeypatch.setattr(replay_command, "EarlyOutputs", Recorded)
    monkeypatch.setattr(replay_module, "replay", replay_after_the_start)
    argv = ["replay", str(bag), "--speed-topic", "/sun_speed", "--output", str(out), "--timeline-period", "0"]
    assert main([*argv, "--progress", "off"]) == 0
    text = capsys.readouterr().out
    assert f"rrd: {out / 'replay.rrd'}" in text and "rrd_error" not in text
    assert sorted(p.name for p in out.glob("*.rrd")) == ["replay.rrd"]  # the partial one renamed, none left over
    line = json.loads((out / "timeline.json").read_text())
    t, f_m = scalar_series(Rrd(str(out / "replay.rrd")), f"{names.E_HARMONICS}/1")
    np.testing.assert_allclose(t, line["time_s"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(f_m, line["mesh_frequency_hz"], rtol=1e-8)
    verify = [viewer_executable(), "rrd", "verify", str(out / "replay.rrd")]
    done = subprocess.run(verify, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert started[0].png.proc.returncode == 0  # the PNG came from the drawing process


def test_a_failed_replay_command_leaves_an_earlier_rrd_alone(tmp_path, monkeypatch, capsys):
    """The worker started early writes replay.partial.rrd: a replay that fails once that file
    is open (a bag damaged late, say) removes it, and neither touches the replay.rrd already in
    the folder nor leaves a folder it made."""
    from test_replay import RAMP_RPM, write_bag

    from gear_dynamics_ros import replay as replay_module
    from gear_dynamics_ros import replay_command
    from gear_dynamics_ros.cli import main
    from gear_dynamics_ros.recording.bag_reader import BagError

    bag = write_bag(tmp_path / "ramp.mcap", RAMP_RPM)
    started = []

    class Recorded(replay_command.EarlyOutputs):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            started.append(self)

    def fails_late(*args, **kwargs):
        stream = started[-1].stream
        deadline = time.monotonic() + 30.0
        while stream.state != "streaming" and time.monotonic() < deadline:  # the worker has opened its file
            time.sleep(0.01)
        assert stream.state == "streaming" and Path(stream.path).name == "replay.partial.rrd"
        raise BagError("damaged after the first chunk")

    monkeypatch.setattr(replay_command, "EarlyOutputs", Recorded)
    monkeypatch.setattr(replay_module, "replay", fails_late)
    out = tmp_path / "out"
    out.mkdir()
    (out / "replay.rrd").write_bytes(b"an earlier replay")
    assert main(["replay", str(bag), "--output", str(out), "--progress", "off"]) == 2
    assert "damaged after the first chunk" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["replay.rrd"]
    assert (out / "replay.rrd").read_bytes() == b"an earlier replay"
    fresh = tmp_path / "fresh"
    assert main(["replay", str(bag), "--output", str(fresh), "--progress", "off"]) == 2
    assert not fresh.exists()
    assert all(early.png.proc.poll() is not None for early in started)  # no drawing process left


# ---------------------------------------------------------------------------- bounded queue


def test_flooding_a_stalled_worker_drops_and_counts(tmp_path, setup, ramp):
    model, response, monitor = setup
    statuses, ev = ramp
    path = tmp_path / "flood.rrd"
    stream = RerunStream("save", path=path, queue_size=16, autostart=False)  # the worker is not draining
    accepted = [stream.log_status(t, speeds, status) for t, speeds, status in statuses]
    assert accepted == [True] * 16 + [False] * (SAMPLES - 16)
    assert stream.dropped == SAMPLES - 16 and stream.stats()["queued"] == 16
    assert stream.log_model(model, response, monitor)  # the model has its own slot: not pushed out
    assert stream.log_model(model, response, monitor)  # replaces the first one, which counts as dropped
    assert stream.dropped == SAMPLES - 16 + 1
    stream.start()
    assert stream.close(timeout=30.0)
    assert stream.logged == 16 + 1 and stream.errors == 0
    rrd = Rrd(path)
    t, values = scalar_series(rrd, f"{names.E_HARMONICS}/1")
    np.testing.assert_array_equal(values, ev.mesh_frequency_hz[:16])
    assert rrd.static[names.E_SUMMARY]  # the model made it


def test_close_before_start_and_off_mode(tmp_path, ramp):
    t, speeds, status = ramp[0][0]
    stream = RerunStream("save", path=tmp_path / "never.rrd", autostart=False)
    assert stream.log_status(t, speeds, status)
    assert stream.close(1.0)
    assert stream.discarded == 1 and stream.logged == 0
    assert not stream.log_status(t, speeds, status)  # closed
    assert not (tmp_path / "never.rrd").exists()

    off = RerunStream("off")
    assert not off.log_status(t, speeds, status) and not off.log_model(object())
    assert off.close(0.1) and off.stats()["logged"] == 0


def test_malformed_samples_never_raise(tmp_path, ramp):
    stream = RerunStream("save", path=tmp_path / "bad.rrd")
    assert not stream.log_status("not a time", {}, {})
    assert not stream.log_status(1.0, {}, ["not", "a", "mapping"])
    assert stream.log_status(1.0, {"sun": "fast"}, {"level": float("nan"), "mesh_frequency_hz": None})
    assert stream.wait_idle(120.0)  # a bound on a hang: the worker imports rerun first
    assert stream.close(5.0)
    assert stream.dropped == 2 and stream.logged == 1


# ---------------------------------------------------------------------------- connect mode


def test_connect_to_nothing_listening(setup, ramp, caplog, worker_python):
    model, response, monitor = setup
    port = free_port()
    stream = RerunStream(
        "connect", url=f"rerun+http://127.0.0.1:{port}/proxy", reconnect_interval_s=0.05, python=worker_python.python
    )
    with caplog.at_level(logging.INFO, logger=LOGGER):
        assert stream.log_model(model, response, monitor)
        accepted = [stream.log_status(t, speeds, status) for t, speeds, status in ramp[0]]
        assert all(accepted)  # nothing blocked or raised on the caller's side
        assert stream.wait_idle(60.0)
        assert wait_for(lambda: stream.state == "offline")
        assert wait_for(lambda: stream.stats()["connect_attempts"] >= 5)  # retries, each one silent
        assert stream.close(timeout=3.0)
    assert stream.logged == 0 and stream.discarded == SAMPLES + 1
    assert stream.errors == 1 and stream.restarts == 0
    (warning,) = warnings_from_stream(caplog)
    assert f"127.0.0.1:{port}" in warning


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the receiver's --save file: read by whole-file scan
def test_receiver_dies_mid_run_and_comes_back(tmp_path, setup, ramp, caplog, worker_python):
    model, response, monitor = setup
    statuses, ev = ramp
    port = free_port()
    first = Receiver(tmp_path, port, "first.rrd", worker_python.viewer)
    second = None
    stream = RerunStream(
        "connect",
        url=f"rerun+http://127.0.0.1:{port}/proxy",
        recording_id="test-connect",
        health_interval_s=0.1,
        reconnect_interval_s=0.1,
        python=worker_python.python,
    )
    try:
        with caplog.at_level(logging.INFO, logger=LOGGER):
            assert stream.log_model(model, response, monitor)
            for t, speeds, status in statuses[:100]:
                assert stream.log_status(t, speeds, status)
            assert stream.wait_idle(60.0)
            assert stream.state == "streaming" and stream.logged == 101 and stream.errors == 0

            first.kill()  # mid-run
            assert wait_for(lambda: stream.state == "offline")
            for t, speeds, status in statuses[100:200]:
                assert stream.log_status(t, speeds, status)  # still accepted, never blocks
            assert stream.wait_idle(60.0)
            assert stream.errors == 1 and stream.discarded >= 100
            logged_before = stream.logged

            second = Receiver(tmp_path, port, "second.rrd", worker_python.viewer)  # a viewer is back on the same port
            assert wait_for(lambda: stream.state == "streaming", timeout=60.0)
            for t, speeds, status in statuses[200:]:
                assert stream.log_status(t, speeds, status)
            assert stream.wait_idle(60.0)
            assert stream.logged == logged_before + 100
            assert stream.close(timeout=5.0)
        (warning,) = warnings_from_stream(caplog)  # reported once
        assert "lost the viewer" in warning
        assert any("reconnected to" in r.getMessage() for r in caplog.records if r.name == LOGGER)
        # flush() returns once the data is on the socket; the receiver writes it a little later,
        # and drops what it has not written yet on SIGINT: wait until the file holds it all
        wait_for(
            lambda: second.holds(f"{names.E_HARMONICS}/1", 100) and second.holds(names.E_SPECTRA_CURVES, len(response.mesh_names))
        )
    finally:
        stream.close(timeout=1.0)
        first.stop()
        if second is not None:
            second.stop()

    # what the second receiver got: the model again (re-sent on reconnect) and the new samples
    rrd = Rrd(second.path)
    assert [r.recording_id for r in rrd.recordings] == ["test-connect"]
    assert sorted(
        p.removeprefix(names.E_SPECTRA_CURVES + "/") for p in rrd.static if p.startswith(names.E_SPECTRA_CURVES)
    ) == sorted(response.mesh_names)
    t, values = scalar_series(rrd, f"{names.E_HARMONICS}/1")
    np.testing.assert_array_equal(values, ev.mesh_frequency_hz[200:])
    assert rrd.blueprints  # and the blueprint with it


FROZEN_VIEWER_CLIENT = """
import json, logging, sys, time
logging.basicConfig(level=logging.INFO)
from gear_dynamics_ros.viz.rerun_stream import RerunStream
port, python, mid_run = int(sys.argv[1]), sys.argv[2], sys.argv[3] == "mid-run"
stream = RerunStream(
    "connect", url=f"rerun+http://127.0.0.1:{port}/proxy", health_interval_s=0.1, flush_timeout_s=0.5, python=python
)
def log(n):
    for i in range(n):
        assert stream.log_status(1000.0 + 0.01 * i, {"sun": 100.0}, {"mesh_frequency_hz": 748.0, "level": 0})
if mid_run:
    log(100)
    assert stream.wait_idle(60.0) and stream.state == "streaming", stream.stats()
    print("streaming", flush=True)
    assert sys.stdin.readline().strip() == "frozen"
log(100)
deadline = time.monotonic() + 60
while stream.state != "offline" and time.monotonic() < deadline:
    time.sleep(0.05)
assert stream.wait_idle(30.0)
t = time.monotonic()
clean = stream.close(timeout=3.0)
print(json.dumps({**stream.stats(), "clean": clean, "close_s": time.monotonic() - t, "worker_pid": stream.worker_pid}))
"""


@pytest.mark.parametrize("when", ["from-start", "mid-run"])
def test_frozen_viewer_neither_stalls_the_stream_nor_the_exit(tmp_path, worker_python, when):
    """A viewer that accepts connections but never answers (a SIGSTOPped receiver).

    rerun alone would hang in disconnect() and at the interpreter's exit; the worker finds
    the silent viewer with its HTTP/2 probe and ends itself instead. Run in a child process
    so that its exit is part of the test (the timeout only guards against a hang).
    """
    port = free_port()
    frozen = Receiver(tmp_path, port, "frozen.rrd", worker_python.viewer)
    if when == "from-start":
        frozen.proc.send_signal(signal.SIGSTOP)
    try:
        child = subprocess.Popen(
            [sys.executable, "-c", FROZEN_VIEWER_CLIENT, str(port), worker_python.python, when],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        if when == "mid-run":
            assert child.stdout.readline().strip() == "streaming"
            frozen.proc.send_signal(signal.SIGSTOP)
            child.stdin.write("frozen\n")
            child.stdin.flush()
        out, err = child.communicate(timeout=180)
    finally:
        frozen.proc.send_signal(signal.SIGCONT)
        frozen.stop()
    assert child.returncode == 0, err[-2000:]
    stats = json.loads(out.strip().splitlines()[-1])
    assert stats["state"] == "closed" and stats["clean"] is True and stats["close_s"] < 3.5
    assert stats["logged"] + stats["discarded"] == (200 if when == "mid-run" else 100)  # every status accounted for
    if when == "from-start":
        assert stats["logged"] == 0 and "no Rerun viewer answers" in stats["last_error"]
    else:
        assert stats["logged"] >= 100  # handed to rerun before the freeze
        assert "lost the viewer" in stats["last_error"]
    assert stats["errors"] >= 1
    assert err.count("WARNING:gear_dynamics_ros.viz.rerun_stream:") == 1
    assert wait_for(lambda: not os.path.exists(f"/proc/{stats['worker_pid']}"))  # no worker left behind


# ---------------------------------------------------------------------------- the worker process


def test_a_killed_worker_is_replaced_and_the_recording_continues(tmp_path, setup, ramp, caplog):
    model, response, monitor = setup
    statuses, ev = ramp
    path = tmp_path / "run.rrd"
    stream = RerunStream("save", path=path, recording_id="test-kill", rrd_footer=False)
    with caplog.at_level(logging.INFO, logger=LOGGER):
        assert stream.log_model(model, response, monitor)
        for t, speeds, status in statuses[:100]:
            assert stream.log_status(t, speeds, status)
        assert stream.wait_idle(60.0) and stream.logged == 101
        first_pid = stream.worker_pid
        os.kill(first_pid, signal.SIGKILL)
        assert wait_for(lambda: stream.restarts == 1 and stream.worker_pid != first_pid and stream.state == "streaming", 60.0)
        for t, speeds, status in statuses[100:]:
            assert stream.log_status(t, speeds, status)
        assert stream.close(timeout=60.0)
    assert stream.files == [str(path), str(tmp_path / "run.1.rrd")]
    assert (stream.logged, stream.discarded, stream.errors) == (SAMPLES + 1, 0, 1)
    (warning,) = warnings_from_stream(caplog)
    assert f"(pid {first_pid}) ended (signal 9); restarting it" in warning
    with pytest.warns(Warning, match="no footer"):  # killed: complete up to there, but never finished
        before = Rrd(path)
    np.testing.assert_array_equal(scalar_series(before, f"{names.E_HARMONICS}/1")[1], ev.mesh_frequency_hz[:100])
    after = Rrd(tmp_path / "run.1.rrd")  # the same recording, continued, with the model again
    assert [r.recording_id for r in after.recordings] == ["test-kill"] and after.static[names.E_SUMMARY]
    np.testing.assert_array_equal(scalar_series(after, f"{names.E_HARMONICS}/1")[1], ev.mesh_frequency_hz[100:])


def test_a_frozen_worker_is_killed_and_replaced(tmp_path, setup, ramp, caplog):
    model, response, monitor = setup
    statuses, ev = ramp
    stream = RerunStream("save", path=tmp_path / "f.rrd", heartbeat_s=0.2, stall_timeout_s=2.0, save_chunk_s=0.0)
    with caplog.at_level(logging.INFO, logger=LOGGER):
        assert stream.log_model(model, response, monitor)
        assert stream.wait_idle(60.0) and stream.logged == 1
        frozen_pid = stream.worker_pid
        os.kill(frozen_pid, signal.SIGSTOP)  # stops beating and reading
        for t, speeds, status in statuses[:100]:
            assert stream.log_status(t, speeds, status)  # never blocks the caller
        assert wait_for(lambda: stream.restarts == 1 and stream.state == "streaming", 60.0)
        assert stream.wait_idle(60.0)
        for t, speeds, status in statuses[100:]:
            assert stream.log_status(t, speeds, status)
        assert stream.close(timeout=60.0)
    assert stream.logged + stream.discarded == SAMPLES + 1 and stream.logged >= SAMPLES + 1 - 100
    assert not os.path.exists(f"/proc/{frozen_pid}/status") or "zombie" in Path(f"/proc/{frozen_pid}/status").read_text()
    warnings = warnings_from_stream(caplog)
    assert len(warnings) == 2  # one per kind: the silence, and the worker's end
    assert f"the rerun worker (pid {frozen_pid}) sent nothing for 2 s; killed it" in warnings[0]
    assert "ended (stalled); restarting it" in warnings[1]
    after = Rrd(tmp_path / "f.1.rrd")
    np.testing.assert_array_equal(scalar_series(after, f"{names.E_HARMONICS}/1")[1][-200:], ev.mesh_frequency_hz[100:])


def test_an_interpreter_without_rerun_turns_the_stream_off_and_says_why(tmp_path, setup, ramp, caplog):
    """The worker's Python has neither numpy nor rerun-sdk: warned once, and the reason kept."""
    bare = tmp_path / "bare"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True, timeout=120)
    model, response, monitor = setup
    for python, expected in ((bare / "bin" / "python", "No module named 'numpy'"), (tmp_path / "no-such-python", "cannot start")):
        caplog.clear()
        stream = RerunStream("save", path=tmp_path / "x.rrd", python=str(python))
        with caplog.at_level(logging.INFO, logger=LOGGER):
            stream.log_model(model, response, monitor)
            for t, speeds, status in ramp[0][:50]:
                assert stream.log_status(t, speeds, status)
            assert wait_for(lambda s=stream: s.state == "failed", 60.0)
            assert stream.wait_idle(30.0)
            assert stream.close(3.0)
        stats = stream.stats()
        assert expected in stats["problem"] and str(python) in stats["problem"]
        assert (stats["logged"], stats["discarded"], stats["errors"], stats["restarts"]) == (0, 51, 1, 0)
        (warning,) = warnings_from_stream(caplog)
        assert str(python) in warning
    assert not (tmp_path / "x.rrd").exists()


# ---------------------------------------------------------------------------- spawn mode


def test_spawn_without_a_display_fails_softly(monkeypatch, setup, ramp, caplog):
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    model, response, monitor = setup
    port = free_port()
    stream = RerunStream("spawn", port=port)
    with caplog.at_level(logging.INFO, logger=LOGGER):
        assert stream.log_model(model, response, monitor)
        for t, speeds, status in ramp[0][:50]:
            assert stream.log_status(t, speeds, status)
        assert stream.wait_idle(30.0)
        assert stream.close(timeout=3.0)
    assert stream.stats()["errors"] == 1 and stream.logged == 0 and stream.discarded == 51
    (warning,) = warnings_from_stream(caplog)
    assert "no display" in warning
    assert stream.viewer_pid is None and not probe("127.0.0.1", port)  # no viewer, no listener


def test_spawned_viewer_that_cannot_open_a_window_fails_softly(monkeypatch, setup, ramp, caplog):
    """A display that is set but unusable: the real viewer starts, fails, and is reported once."""
    monkeypatch.setenv("DISPLAY", ":987")  # no X server there
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_SOCKET", raising=False)
    model, response, monitor = setup
    port = free_port()
    stream = RerunStream("spawn", port=port, spawn_timeout_s=20.0)
    try:
        with caplog.at_level(logging.INFO, logger=LOGGER):
            assert stream.log_model(model, response, monitor)
            for t, speeds, status in ramp[0][:50]:
                assert stream.log_status(t, speeds, status)
            assert wait_for(lambda: stream.state in ("failed", "streaming"), timeout=30.0)
            assert stream.wait_idle(30.0)
            assert stream.close(timeout=3.0)
    finally:
        if stream.viewer_pid is not None and probe("127.0.0.1", port):
            os.kill(stream.viewer_pid, signal.SIGKILL)  # only if it did come up (it should not)
    assert stream.state == "closed" and stream.viewer_pid is not None
    assert stream.errors == 1 and stream.logged == 0
    (warning,) = warnings_from_stream(caplog)
    assert "exited at start" in warning and "X server" in warning
    assert not probe("127.0.0.1", port)


def test_importing_the_module_needs_neither_rclpy_nor_rerun():
    code = (
        "import sys, gear_dynamics_ros.viz.rerun_stream as m; "
        "print(sorted(n for n in sys.modules if n.split('.')[0] in ('rclpy', 'rerun', 'rerun_bindings')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120, check=True)
    assert out.stdout.strip() == "[]"
