"""The replay listens (issue 12, item 6): a bag of a simulated run-up with vibration topics,
written with the project's own writer, replayed with `gear-dynamics replay`: the true model's
reachable resonances identified (the acceptance of test_listening, through a bag), Dask equal
to serial, bad chunks counted by reason, a channel whose topic is not in the bag refused."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from bag_fixtures import rig_bag
from test_listening import RATE, RUN_UP, SEED, SENSOR, models, run_up_noise, true_resonances  # noqa: F401 - models: fixture

from gear_dynamics_ros.cli import main
from gear_dynamics_ros.model.sensor import SensorPlacement
from gear_dynamics_ros.monitor.listening import VibrationListener
from gear_dynamics_ros.replay import replay
from gear_dynamics_ros.replay_vibration import identification_rows
from gear_dynamics_ros.sim.rig import RigSimulator, SimulatedChannel, ramp

ENTRIES = ["/ring_accel,ring_radial,m/s^2,0,20000", "/ring_accel_90,ring_90,m/s^2,90,20000"]
TOPICS = {"ring_radial": "/ring_accel", "ring_90": "/ring_accel_90"}


def simulator(true, noise: float) -> RigSimulator:
    side = SensorPlacement(member="ring", angle_rad=math.pi / 2, direction="radial", quantity="acceleration")
    channels = [SimulatedChannel("ring_radial", SENSOR, noise_rms=noise), SimulatedChannel("ring_90", side, noise_rms=noise)]
    return RigSimulator(true, channels, sample_rate_hz=RATE, seed=SEED)


@pytest.fixture(scope="module")
def run_up_bag(models, tmp_path_factory):  # noqa: F811
    """The acceptance run-up (60 s, sun 500 -> 12,000 rpm, 10 dB) as a node-recorded bag: two housing channels."""
    _, true = models
    t, w = ramp(*RUN_UP[:1], 1000.0, *RUN_UP[1:])
    folder = tmp_path_factory.mktemp("vib") / "run_up"
    return rig_bag(folder, simulator(true, run_up_noise(true)), TOPICS, t, w, parameters={"vibration_channels": ENTRIES})


def test_the_replay_of_a_run_up_bag_identifies_the_reachable_resonances(models, run_up_bag, tmp_path, capsys):  # noqa: F811
    _, true = models
    out = tmp_path / "out"
    code = main(["replay", str(run_up_bag), "--output", str(out), "--progress", "off", "--no-rrd", "--serial"])
    assert code == 0
    printed = capsys.readouterr().out
    ident = json.loads((out / "identification.json").read_text())["channels"]["ring_radial"]
    wanted = true_resonances(true)
    assert len(wanted) == 4
    for pair in wanted:
        rows = [r for r in ident["table"] if r["harmonic"] == pair.harmonic and r["status"] == "matched"]
        errors = [abs(r["observed_hz"] / pair.frequency_hz - 1) for r in rows]
        assert rows and min(errors) <= 0.005, (pair, rows)
        assert rows[int(np.argmin(errors))]["mode_number"] == pair.number
    assert all(r["status"] == "matched" for r in ident["table"])
    summary = json.loads((out / "summary.json").read_text())
    channel = summary["vibration"]["channels"]["ring_radial"]
    assert channel["diagnostics"]["samples_used"] == int(RUN_UP[0] * RATE)
    assert channel["resonances"] == ident["resonances"]
    assert "vibration ring_radial" in printed and "matched" in printed
    header, *lines = (out / "order_cuts_ring_radial.csv").read_text().splitlines()
    assert header.startswith("mesh_frequency_hz,blocks,amplitude_h1,floor_h1") and len(lines) > 100
    assert (out / "waterfall_ring_radial.png").stat().st_size > 10_000
    assert (out / "waterfall_ring_90.png").is_file()


def assert_same_channels(first: list, second: list) -> None:
    """Two replays' channel results equal, bit for bit: identification, summary, cut curves, waterfall."""
    assert [r.channel for r in second] == [r.channel for r in first] == ["ring_radial", "ring_90"]
    for a, b in zip(first, second, strict=True):
        assert identification_rows(a) and identification_rows(a) == identification_rows(b)
        assert json.dumps(a.summary, sort_keys=True) == json.dumps(b.summary, sort_keys=True)
        for name in ("mesh_frequency_hz", "amplitude", "floor", "cut"):
            assert np.array_equal(getattr(a.curves, name), getattr(b.curves, name), equal_nan=True), name
        for x, y in zip(a.waterfall, b.waterfall, strict=True):
            assert np.array_equal(x, y)


def test_dask_gives_the_serial_results_exactly(run_up_bag):
    assert_same_channels(replay(run_up_bag, serial=True).vibration, replay(run_up_bag, workers=2).vibration)


def test_the_replay_takes_the_chunks_in_bulk_exactly_as_the_node_one_by_one(run_up_bag, monkeypatch):
    """VibrationListener.add_chunks (clean stretches checked as arrays) against add_chunk for each chunk."""
    bulk = replay(run_up_bag, serial=True).vibration

    def one_by_one(self, channel, start_s, rate, units, samples, offsets):
        for i in range(len(start_s)):
            self.add_chunk(channel, float(start_s[i]), float(rate[i]), units[i], samples[offsets[i] : offsets[i + 1]])

    monkeypatch.setattr(VibrationListener, "add_chunks", one_by_one)
    assert_same_channels(bulk, replay(run_up_bag, serial=True).vibration)


def test_bad_chunks_are_counted_by_reason_and_the_rest_analysed(models, tmp_path):  # noqa: F811
    _, true = models
    t, w = ramp(10.0, 1000.0, 3000.0, 6000.0)

    def spoil(channel, stamp, rate, samples):
        samples[20, 100] = np.nan  # a lost sample, as bridges mark it
        rate[60] = RATE / 2  # a wrong rate
        return np.delete(np.arange(samples.shape[0]), 40)  # chunk 40 lost: a gap

    bag = rig_bag(tmp_path / "bad", simulator(true, 5.0), TOPICS, t, w, parameters={"vibration_channels": ENTRIES}, spoil=spoil)
    out = tmp_path / "out"
    assert main(["replay", str(bag), "--output", str(out), "--progress", "off", "--no-rrd", "--serial"]) == 0
    d = json.loads((out / "summary.json").read_text())["vibration"]["channels"]["ring_radial"]["diagnostics"]
    by_reason = {k: v for k, v in d["chunks_by_reason"].items() if v}
    assert by_reason == {"nan": 1, "wrong_rate": 1, "gapped": 1}, by_reason
    assert d["samples_dropped_by_reason"]["nan"] == d["samples_dropped_by_reason"]["wrong_rate"] == 1000
    assert d["chunks"] == 199 and d["samples_used"] == 197 * 1000 and d["blocks"] > 0


def test_a_channel_whose_topic_is_not_in_the_bag_is_one_line_before_any_work(run_up_bag, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["replay", str(run_up_bag), "--output", str(out), "--progress", "off", "--vibration", "/nope,acc,g,0,20000"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "'/nope'" in err and "acc" in err and "/ring_accel" in err  # names it, and what the bag has
    assert not out.exists()
    code = main(["replay", str(run_up_bag), "--output", str(out), "--progress", "off", "--vibration", "/ring_accel,acc,g,0"])
    assert code == 2 and "fields" in capsys.readouterr().err and not out.exists()
