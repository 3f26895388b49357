"""The `gear-dynamics` command line: output formats, overrides, errors (no ROS needed)."""

from __future__ import annotations

import ast
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gear_dynamics_ros.cli import main, parse_angle

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, check_status: int = 0) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, "-m", "gear_dynamics_ros.cli", *args], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert proc.returncode == check_status, proc.stderr
    return proc


def test_modes_json_has_the_documented_fields(example):
    out = json.loads(run_cli("modes", "--json").stdout)
    assert out["dof"] == 126
    assert out["rigid_body_modes"] == example.modal.rigid_body_modes == 1
    modes = out["elastic_modes"]
    assert len(modes) == len(example.modal.groups)
    for entry, group in zip(modes, example.modal.groups, strict=True):
        for key in ("frequency_hz", "multiplicity", "type", "sides", "dominant_motion"):
            assert key in entry
        assert entry["frequency_hz"] == pytest.approx(group.frequency_hz)
        assert entry["type"] == group.type


def test_the_gear_set_hash_is_that_of_the_file_bytes(example):
    """The hash is computed when first asked for (start-up), from the bytes the loader read."""
    import hashlib

    from gear_dynamics_ros.model.gearset_file import example_path

    expected = hashlib.sha256(example_path().read_bytes()).hexdigest()
    assert example.gearset.sha256 == expected
    assert example.gearset.with_stagger(1.0).sha256 == expected
    assert json.loads(run_cli("modes", "--json").stdout)["gearset_sha256"] == expected


def test_modes_starts_without_the_modules_it_does_not_need():
    """`gear-dynamics modes` (start-up target <= 0.6 s, docs/performance.md): BLAS limited to
    one thread by the environment before numpy loads (no threadpoolctl), and none of scipy,
    shutil (argparse's help width), hashlib (the file's hash until asked), difflib or json
    beyond what numpy and PyYAML import themselves (numpy 1.21's random imports hashlib)."""
    names = "('scipy', 'threadpoolctl', 'shutil', 'hashlib', 'difflib', 'json')"
    libraries = f"import sys, numpy, yaml; print(sorted(m for m in {names} if m in sys.modules))"
    code = (
        "import io, contextlib, os, sys\n"
        "from gear_dynamics_ros.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    assert main(['modes']) == 0\n"
        "assert 'sequentially-phased' in out.getvalue()\n"
        f"print(os.environ.get('OPENBLAS_NUM_THREADS'), sorted(m for m in {names} if m in sys.modules))\n"
    )
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    runs = [
        subprocess.run([sys.executable, "-c", c], capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)
        for c in (libraries, code)
    ]
    for proc in runs:
        assert proc.returncode == 0, proc.stderr
    threads, _, loaded = runs[1].stdout.strip().partition(" ")
    assert threads == "1"
    assert set(ast.literal_eval(loaded)) <= set(ast.literal_eval(runs[0].stdout)), (loaded, runs[0].stdout)


def test_a_users_blas_threads_are_kept():
    code = "import os; from gear_dynamics_ros.model.blas import prefer_single_thread as p; print(p())"
    env = {**{k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}, "OMP_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env, check=True)
    assert out.stdout.strip() == "BLAS threads as set by OMP_NUM_THREADS=2"


def test_modes_table_lists_every_group(example):
    text = run_cli("modes").stdout
    assert "126 DOF" in text
    assert len([line for line in text.splitlines() if line.strip()[:1].isdigit()]) == len(example.modal.groups)


def test_response_json_matches_the_model(example, capsys):
    assert main(["response", "--stagger", "pi", "--f-min", "500", "--f-max", "9000", "--points", "50", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    grid = np.linspace(500, 9000, 50)
    assert np.allclose(out["mesh_frequency_hz"], grid)
    expected = example.run_forced_response(grid, stagger=math.pi)
    assert set(out["meshes"]) == set(expected.mesh_names)
    assert "sun-planet-1-left" in out["meshes"] and "ring-planet-4-right" in out["meshes"]
    for name in expected.mesh_names:
        # rtol 1e-9: main() limits BLAS to one thread after the fixture's eigen-solution, and the last bits
        # depend on the thread count (~5e-11 near resonance with numpy 1.21's OpenBLAS, the 22.04 floor)
        assert np.allclose(out["meshes"][name], expected.curve(name), rtol=1e-9)
    assert out["stagger_rad"] == pytest.approx(math.pi)


def test_response_overrides_damping_and_held_member(capsys):
    main(["response", "--points", "20", "--json", "--modal-damping", "0.05"])
    modal = json.loads(capsys.readouterr().out)
    assert modal["damping"] == {"model": "modal", "modal_ratio": 0.05}
    main(["response", "--points", "20", "--json", "--held-member", "ring"])
    ring_held = json.loads(capsys.readouterr().out)
    main(["response", "--points", "20", "--json"])
    carrier_held = json.loads(capsys.readouterr().out)
    assert ring_held["meshes"]["sun-planet-1-left"] != carrier_held["meshes"]["sun-planet-1-left"]


def test_response_csv_and_plot(tmp_path):
    csv, png = tmp_path / "r.csv", tmp_path / "r.png"
    run_cli("response", "--points", "30", "--csv", str(csv), "--plot", str(png), "--stagger", "0", "--stagger", "pi/2")
    assert png.stat().st_size > 10_000
    for i in range(2):
        table = np.loadtxt(tmp_path / f"r-stagger{i}.csv", delimiter=",", skiprows=1)
        assert table.shape[0] == 30 and table.shape[1] > 17


def test_campbell_lists_crossings(example, capsys):
    assert main(["campbell", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["member"] == "sun"
    crossing = out["crossings"][0]
    # f_m = Z_s Ω_s for the fixed carrier: the crossing speed reproduces the mode frequency
    rpm = crossing["speed_rpm"]
    assert crossing["harmonic"] * example.gearset.sun_teeth * rpm / 60 == pytest.approx(crossing["frequency_hz"], rel=1e-9)


@pytest.mark.parametrize(
    "text, value",
    [
        ("3.14159", 3.14159),
        ("pi", math.pi),
        ("pi/2", math.pi / 2),
        ("0.5pi", math.pi / 2),
        ("90 deg", math.pi / 2),
        ("-1e-1", -0.1),
    ],
)
def test_parse_angle(text, value):
    assert parse_angle(text) == pytest.approx(value)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["response", "--stagger", "two"], "is not an angle"),
        (["response", "--points", "1"], "out of range"),
        (["response", "--f-min", "5000", "--f-max", "100"], "must be greater"),
        (["modes", "/nonexistent/gearset.yaml"], "cannot read gear-set file"),
    ],
)
def test_bad_arguments_exit_2_without_traceback(args, needle):
    proc = run_cli(*args, check_status=2)
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr
