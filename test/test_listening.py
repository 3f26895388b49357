"""Issue 12, item 8 as pure-Python tests: a simulated run-up, order tracking, cuts, identification
against the nominal model (0.5 %, the right harmonic, nothing that is not there), and the
expected-absent check with one planet out of place. docs/listening.md states the SNR."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gear_dynamics_ros.model.blas import prefer_single_thread
from gear_dynamics_ros.model.gearset_model import GearSetModel
from gear_dynamics_ros.model.sensor import SensorPlacement
from gear_dynamics_ros.monitor.identify import predicted_pairs
from gear_dynamics_ros.monitor.listening import VibrationListener
from gear_dynamics_ros.monitor.vibration import ChannelConfig
from gear_dynamics_ros.sim.rig import EXAMPLE_TRUE_OVERRIDES, RigSimulator, SimulatedChannel, noise_for_snr, ramp

RATE = 20000.0
RUN_UP = (60.0, 500.0, 12000.0)  # seconds, sun rpm from, to
SNR_DB = 10.0  # broadband: rms of the gear signal over the run / rms of the white noise (0 .. fs/2)
SEED = 1
#: the smallest offset of planet 2 (0.01 to 0.05 deg in steps of 0.005) at which, at SNR_DB, a
#: resonance it makes reachable stands clear of the noise in all of seeds 1-3: 51 µm at the pin
#: radius (bench/study_listen_snr.py; docs/listening.md)
PLANET_OFFSET_DEG = 0.035
SENSOR = SensorPlacement(member="ring", angle_rad=0.0, direction="radial", quantity="acceleration")


def offset_planet(degrees: float) -> dict:
    angles = ["0 deg", f"{90.0 + degrees} deg", "180 deg", "270 deg"]
    return {**EXAMPLE_TRUE_OVERRIDES, "planets.angles": angles, "planets.check_assembly": False}


def run_up_noise(true: GearSetModel, snr_db: float = SNR_DB) -> float:
    """The noise rms that puts the run-up's housing channel at ``snr_db`` (broadband)."""
    t, w = ramp(RUN_UP[0], 1000.0, RUN_UP[1], RUN_UP[2])
    quiet = RigSimulator(true, [SimulatedChannel("ring_radial", SENSOR)])
    quiet.add_speed(t, w)
    return noise_for_snr(quiet, snr_db, int(RUN_UP[0] * RATE))


def simulated_run(true: GearSetModel, snr_db: float = SNR_DB, seed: int = SEED):
    """Chunks of one housing channel over the run-up, the speed samples, and the noise rms used."""
    t, w = ramp(RUN_UP[0], 1000.0, RUN_UP[1], RUN_UP[2])
    noise = run_up_noise(true, snr_db)
    sim = RigSimulator(true, [SimulatedChannel("ring_radial", SENSOR, noise_rms=noise)], seed=seed)
    sim.add_speed(t, w)
    return sim.take_chunks(), t, w, noise


def listen(chunks, t, w, nominal: GearSetModel) -> VibrationListener:
    """The listener fed as the node would be: 50 ms chunks, the speed up to each chunk's end."""
    listener = VibrationListener(nominal, [ChannelConfig("ring_radial", "m/s^2", RATE)], member="sun")
    listener.feed(chunks, t, w)
    return listener


def true_resonances(true: GearSetModel) -> list:
    """The (mode, harmonic) pairs of the true model the excitation reaches and the sensor sees,
    whose resonance the run passes (l f_m crosses f_λ) within the channel's band (0.45 fs)."""
    f_lo, f_hi = (47 * rpm / 60 for rpm in RUN_UP[1:])
    return [
        p
        for p in predicted_pairs(true, SENSOR)
        if p.expected and f_lo <= p.critical_mesh_frequency_hz <= f_hi and p.frequency_hz <= 0.45 * RATE
    ]


@pytest.fixture(scope="module")
def models():
    prefer_single_thread()
    return GearSetModel.from_file(), GearSetModel.from_file(None, overrides=EXAMPLE_TRUE_OVERRIDES)


@pytest.fixture(scope="module")
def run_up(models):
    nominal, true = models
    chunks, t, w, noise = simulated_run(true)
    return listen(chunks, t, w, nominal), noise


def test_every_reachable_resonance_is_found_within_half_a_percent_with_its_harmonic(models, run_up):
    _, true = models
    listener, _ = run_up
    report = listener.identify()["ring_radial"]
    wanted = true_resonances(true)
    assert len(wanted) == 4  # 1.24, 1.96, 2.36, 8.71 kHz: the first harmonic on sequentially phased modes
    for pair in wanted:
        found = [r for r in report.rows if r.observed.harmonic == pair.harmonic]
        errors = [abs(r.observed.natural_frequency_hz / pair.frequency_hz - 1) for r in found]
        assert found and min(errors) <= 0.005, (pair, [r.observed.natural_frequency_hz for r in found])
        best = found[int(np.argmin(errors))]
        assert best.status == "matched" and best.predicted.number == pair.number  # the same mode of the nominal model
        assert best.observed.confidence > 0.9


def test_nothing_is_reported_that_is_not_there(models, run_up):
    _, true = models
    listener, _ = run_up
    report = listener.identify()["ring_radial"]
    reached = [p for p in predicted_pairs(true, SENSOR) if p.reachable]
    for row in report.rows:
        o = row.observed
        closest = min(abs(o.natural_frequency_hz / p.frequency_hz - 1) for p in reached if p.harmonic == o.harmonic)
        assert closest <= 0.005, row.as_dict()
    assert not report.unexpected and all(r.status == "matched" for r in report.rows)
    assert report.not_observed == []


def test_the_signal_to_noise_ratio_is_what_the_docs_state(run_up):
    listener, noise = run_up
    assert 20.0 < noise < 60.0  # 10 dB below a 127 m/s² rms run-up
    d = listener.diagnostics()["ring_radial"]
    assert d["samples_used"] == int(RUN_UP[0] * RATE) and not any(d["chunks_by_reason"].values())


def test_one_planet_out_of_place_fires_the_expected_absent_check(models):
    """Planet 2 off by PLANET_OFFSET_DEG: the second harmonic now reaches sequentially phased
    modes (k = 1), which the nominal model's phasing says it cannot: reported as unexpected,
    with those modes as the evidence. With the true spacing it stays silent (the test above)."""
    nominal, _ = models
    true = GearSetModel.from_file(None, overrides=offset_planet(PLANET_OFFSET_DEG))
    chunks, t, w, _ = simulated_run(true)
    report = listen(chunks, t, w, nominal).identify()["ring_radial"]
    unexpected = report.unexpected
    assert unexpected, [r.as_dict() for r in report.rows]
    assert all(r.observed.harmonic == 2 for r in unexpected)
    for row in unexpected:
        assert row.candidates and all(p.type == "sequentially-phased" and not p.reachable for p, _ in row.candidates)
        assert row.as_dict()["evidence"][0]["wavenumber"] == 1
        assert row.observed.peak_to_floor >= 6.0
    assert "planet-position" in report.unexpected_hint
    # the first harmonic's resonances are still found and matched
    assert sum(r.status == "matched" for r in report.rows) >= 4
    # and just below, the new resonance does not yet stand clear: the check stays silent
    below = GearSetModel.from_file(None, overrides=offset_planet(PLANET_OFFSET_DEG - 0.005))
    chunks, t, w, _ = simulated_run(below)
    assert not listen(chunks, t, w, nominal).identify()["ring_radial"].unexpected


def test_bad_chunks_never_raise_and_the_summary_is_plain_json(models):
    nominal, _ = models
    listener = VibrationListener(nominal, [ChannelConfig("ring_radial", "m/s^2", RATE)])
    listener.add_speed(np.arange(0, 2.0, 1e-3), np.full(2000, 3000 / 60 * 2 * math.pi))
    for bad in ((0.0, RATE, "m/s^2", np.full(1000, np.nan)), (0.05, 1.0, "m/s^2", np.ones(10)), (0.1, RATE, "??", [1, 2])):
        listener.add_chunk("ring_radial", *bad)
    assert listener.add_chunk("elsewhere", 0.0, RATE, "m/s^2", np.ones(10)).reason == "unknown_channel"
    for k in range(3, 30):
        listener.add_chunk("ring_radial", k * 0.05, RATE, "m/s^2", np.sin(np.arange(1000) * 0.3))
        listener.process()
    listener.flush()
    d = listener.diagnostics()
    assert d["ring_radial"]["chunks_by_reason"]["nan"] == 1 and d["_unknown_channel"]["chunks"] == 1
    text = json.dumps(listener.summary(), allow_nan=False)
    assert '"ring_radial"' in text


def test_loading_the_listening_modules_leaves_scipy_signal_for_the_first_channel():
    """The node imports the listening modules at start whether or not a channel is configured:
    scipy.signal and scipy.fft (about 0.6 s of start-up) must load only when a channel is analysed,
    and the model and the monitor need no scipy at all (scipy.linalg's import is 0.3-0.7 s)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import gear_dynamics_ros.monitor.analysis, gear_dynamics_ros.monitor.config, gear_dynamics_ros.monitor.listening\n"
        "import gear_dynamics_ros.model.gearset_model\n"
        "print(sorted(m for m in ('scipy', 'scipy.linalg', 'scipy.signal', 'scipy.optimize', 'scipy.ndimage', 'scipy.fft')"
        " if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=600).stdout
    assert out.strip() == "[]", out
