"""Property-based tests (hypothesis): generated gear sets and generated speed streams.

* Valid gear sets, generated from their geometry (N = 1..8 planets with assemblable teeth,
  equal or unequal assemblable angles, helix 0..30 deg, stiffnesses, masses, materials,
  supports free / elastic / rigid, held member, torque direction, contact option, beam
  theory), written as YAML and read by the loader: the model's K is symmetric and positive
  semi-definite, M (reduced) positive definite, frequencies finite and non-negative, elastic
  ones positive, modes mass-normalised, mesh forces finite.
* The same gear sets with one thing broken: the loader raises GearSetError naming the broken
  field, and nothing else ever escapes; arbitrary edits of the YAML text give a GearSetError
  or a gear set the model can use.
* Speed streams through monitor.speed_checks.SpeedFusion (no ROS): NaN, infinities, negative, zero, absurd
  values, out-of-order times, bursts, two measured members that disagree.

Examples per test are bounded (settings below) and there is no deadline: the machine is shared.
"""

from __future__ import annotations

import math
import re
from functools import cache

import numpy as np
import pytest
import scipy.linalg
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gear_dynamics_ros.model.gearset_file import GearSetError, parse_gearset
from gear_dynamics_ros.model.gearset_model import GearSetModel
from gear_dynamics_ros.model.kinematics import MEMBERS, RPM_PER_RAD_S, mesh_frequency_hz, willis_residual
from gear_dynamics_ros.monitor.config import parameter_specs, validate_config
from gear_dynamics_ros.monitor.speed_checks import (
    IGNORED_HELD_AT_REST,
    REJECT_REASONS,
    ZERO_MESH_FREQUENCY_HZ,
    SpeedFusion,
    value_reject_reasons,
)

MODEL_SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
LOADER_SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
STREAM_SETTINGS = settings(max_examples=400, deadline=None)

STEEL = (206.8e9, 0.3, 7850.0)
ALUMINIUM = (70e9, 0.33, 2700.0)


# --------------------------------------------------------------------------------------
# Valid gear sets, from the geometry
# --------------------------------------------------------------------------------------


def mm(x: float) -> str:
    return f"{x * 1e3:.6g} mm"


def num(draw, lo: float, hi: float) -> float:
    return draw(st.floats(lo, hi, allow_nan=False, allow_infinity=False))


def material(draw) -> tuple[tuple, dict | None]:
    kind = draw(st.sampled_from(["default", "steel", "aluminium"]))
    if kind == "default":
        return STEEL, None
    if kind == "steel":
        return STEEL, "steel"
    e, nu, rho = ALUMINIUM
    return ALUMINIUM, {"youngs_modulus": f"{e / 1e9:g} GPa", "poisson_ratio": nu, "density": f"{rho:g} kg/m^3"}


def annulus_mass(rho: float, r_out: float, r_in: float, width: float) -> float:
    return rho * math.pi * (r_out**2 - r_in**2) * width


@st.composite
def valid_gear_sets(draw) -> dict:
    """A gear-set file (as data, units on every value) that must load and build."""
    n = draw(st.integers(1, 8))
    module = round(num(draw, 1.0, 4.0), 3) * 1e-3
    helix_deg = round(num(draw, 0.0, 30.0), 3)
    pressure_deg = round(num(draw, 15.0, 25.0), 3)
    beta = math.radians(helix_deg)
    z_p = draw(st.integers(12, 40))
    # planets must not touch at equal spacing: (z_s + z_p) sin(pi/N) > z_p + 2 cos(beta) (tip circles)
    z_min = 12 if n == 1 else max(12, math.floor((z_p + 2) / math.sin(math.pi / n) - z_p) + 2)
    z_s = draw(st.integers(z_min, z_min + 40))
    equal = n == 1 or draw(st.booleans())
    if equal:
        while (2 * z_s + 2 * z_p) % n:
            z_s += 1
    z_r = z_s + 2 * z_p
    pitch = {k: module * z / (2 * math.cos(beta)) for k, z in (("sun", z_s), ("planet", z_p), ("ring", z_r))}
    pin = pitch["sun"] + pitch["planet"]
    tip = pitch["planet"] + module
    planets: dict = {"count": n}
    if not equal:
        slots = z_s + z_r  # assemblable positions: multiples of 360/(Z_s + Z_r)
        min_gap = 2 * math.asin(tip / pin) * slots / (2 * math.pi)
        gap = math.floor(min_gap * 1.02) + 1
        extra = slots - n * gap
        if extra < 0:
            equal = True
            while (2 * z_s + 2 * z_p) % n:
                z_s += 1
                z_r = z_s + 2 * z_p
        else:
            weights = draw(st.lists(st.integers(0, 100), min_size=n, max_size=n))
            total = sum(weights) or 1
            gaps = [gap + extra * w // total for w in weights]
            gaps[0] += slots - sum(gaps)
            offset = draw(st.integers(0, slots - 1))
            k = [(offset + sum(gaps[:i])) % slots for i in range(n)]
            k = draw(st.permutations(k))
            planets["angles"] = [f"{360.0 * ki / slots!r} deg" for ki in k]
            pitch = {key: module * z / (2 * math.cos(beta)) for key, z in (("sun", z_s), ("planet", z_p), ("ring", z_r))}
    face = round(num(draw, 10.0, 40.0), 2) * 1e-3
    gap_width = round(num(draw, 0.0, 30.0), 2) * 1e-3
    length = face + gap_width

    def gear(key: str, teeth: int) -> dict:
        (e, nu, rho), mat = material(draw)
        root = pitch[key] - 1.25 * module
        out = {"teeth": teeth, "face_width": mm(face), "gap": mm(gap_width)}
        style = draw(st.sampled_from(["flexible", "flexible", "rigid-keyword", "rigid-flag", "explicit-nodes"]))
        if mat is not None and not (style == "rigid-keyword" and key != "ring"):  # a rigid annulus has no material
            out["material"] = mat
        fill = num(draw, 0.3, 1.2)
        if key == "ring":
            d_in = 2 * (pitch["ring"] + 1.25 * module)
            d_out = d_in * num(draw, 1.03, 1.3)
            side = annulus_mass(rho, d_out / 2, pitch["ring"], face) * fill
        else:
            d_out = 2 * root * num(draw, 0.3, 0.95)
            d_in = d_out * num(draw, 0.0, 0.8)
            side = annulus_mass(rho, pitch[key], d_in / 2, face) * fill
        beam = rho * math.pi / 4 * (d_out**2 - d_in**2) * length
        if style == "rigid-keyword" and key != "ring":
            out["connecting_structure"] = "rigid"
            mass = 2 * side
        else:
            cs = {"outer_diameter": mm(d_out), "inner_diameter": mm(d_in)}
            if style == "rigid-flag":
                cs["rigid"] = True
            elif draw(st.booleans()):
                cs["distributed_mass"] = True  # the default, written out
            mass = beam + 2 * side
            out["connecting_structure"] = cs
            if style == "explicit-nodes":  # node masses and inertias given: the beam's own mass optional
                r_out, r_in = (d_out / 2, pitch["ring"]) if key == "ring" else (pitch[key], d_in / 2)
                polar = side * (r_out**2 + r_in**2) / 2

                def node(m, j):
                    return {"mass": f"{m:.6g} kg", "diametral_inertia": f"{j / 2:.6g} kg*m^2", "polar_inertia": f"{j:.6g} kg*m^2"}

                out["nodes"] = {"side": node(side, polar)}
                cs["distributed_mass"] = draw(st.booleans())
                if not cs["distributed_mass"] or draw(st.booleans()):
                    out["nodes"]["middle"] = node(beam, beam * (d_out**2 + d_in**2) / 8)
                # with nodes the member's mass is theirs: left out, or written as their total
                mass = 2 * side + beam * (("middle" in out["nodes"]) + cs["distributed_mass"])
                if draw(st.booleans()):
                    return out
        out["mass"] = f"{mass:.6g} kg"
        return out

    held = draw(st.sampled_from(MEMBERS))

    def support(member: str) -> dict:
        out = {}
        for dof in ("y", "x", "z", "theta_y", "theta_x", "theta_z"):
            rotation = dof.startswith("theta")
            if dof == "theta_z":
                options = ["omit", "rigid", "1e9 N*m/rad"] if member == held else ["omit", "0 N*m/rad", "finite"]
            else:
                options = ["omit", "zero", "finite", "finite", "rigid"]
            kind = draw(st.sampled_from(options))
            if kind == "omit":
                continue
            if kind == "zero":
                out[dof] = "0 N*m/rad" if rotation else "0 N/m"
            elif kind == "finite":
                out[dof] = f"{num(draw, 1e4, 1e8):.4g} N*m/rad" if rotation else f"{num(draw, 1.0, 5000.0):.4g} N/um"
            else:
                out[dof] = kind
        return out

    def mesh_stiffness():
        shape = draw(st.sampled_from(["one", "per-planet", "sides"]))

        def one():
            return f"{num(draw, 100.0, 1500.0):.5g} N/um"

        if shape == "one":
            return one()
        if shape == "per-planet":
            return [one() for _ in range(n)]
        return {"left": [one() for _ in range(n)], "right": [one() for _ in range(n)]}

    harmonics = draw(st.integers(1, 3))

    def te():
        return [
            {"amplitude": f"{num(draw, 0.0, 1.0):.4g} um", "phase": f"{num(draw, -3.2, 3.2):.4g} rad"} for _ in range(harmonics)
        ]

    bearing = {"radial": f"{num(draw, 10.0, 1000.0):.4g} N/um"}
    if draw(st.booleans()):
        bearing["tangential"] = f"{num(draw, 10.0, 1000.0):.4g} N/um"
    bearing["axial"] = draw(st.sampled_from(["0 N/m", f"{num(draw, 5.0, 500.0):.4g} N/um"]))
    bearing["tilt"] = draw(st.sampled_from(["0 N*m/rad", f"{num(draw, 1e4, 1e8):.4g} N*m/rad"]))
    if draw(st.booleans()):
        damping = {"model": "modal", "modal_ratio": round(num(draw, 0.005, 0.2), 4)}
    else:
        damping = {
            "model": "proportional",
            "stiffness_coefficient": f"{num(draw, 1e-8, 1e-5):.3g} s",
            "mass_coefficient": f"{num(draw, 0.0, 100.0):.3g} 1/s",
        }
    operation = {"sun_torque": draw(st.sampled_from(["ccw", "cw"])), "held_member": held}
    if draw(st.booleans()):
        operation["planet_spin"] = draw(st.sampled_from(["ccw", "cw"]))
    return {
        "name": "generated",
        "planets": planets,
        "tooth_geometry": {
            "normal_module": mm(module),
            "helix_angle": f"{helix_deg!r} deg",
            "normal_pressure_angle": f"{pressure_deg!r} deg",
            "sun_left_side_hand": draw(st.sampled_from(["right", "left"])),
        },
        "operation": operation,
        "sun": {**gear("sun", z_s), "support": support("sun")},
        "planet": gear("planet", z_p),
        "ring": {**gear("ring", z_r), "support": support("ring")},
        "carrier": {"mass": f"{num(draw, 1.0, 30.0):.4g} kg", "connecting_structure": "rigid", "support": support("carrier")},
        "planet_bearing": bearing,
        "meshes": {
            "sun_planet_stiffness": mesh_stiffness(),
            "ring_planet_stiffness": mesh_stiffness(),
            "stiffness_basis": draw(st.sampled_from(["normal", "transverse"])),
            "contact_point": draw(st.sampled_from(["pitch_point", "base_circle"])),
            "line_of_action_helix": draw(st.sampled_from(["reference", "base"])),
        },
        "transmission_error": {
            "sun_planet": te(),
            "ring_planet": te(),
            "stagger": f"{num(draw, -3.2, 3.2):.4g} rad",
            "ring_to_sun_phase": f"{num(draw, -3.2, 3.2):.4g} rad",
        },
        "damping": damping,
        "model": {"beam_theory": draw(st.sampled_from(["euler-bernoulli", "timoshenko"]))},
    }


def to_yaml(data: dict) -> str:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True)


def check_model(model: GearSetModel) -> None:
    """The model's matrices and modes are what a linear vibration model must have."""
    a = model.assembly
    for full in (a.stiffness, a.mass):
        assert np.isfinite(full).all()
        assert np.array_equal(full, full.T) or np.abs(full - full.T).max() <= 1e-12 * np.abs(full).max()
    k, m = a.reduced_stiffness, a.reduced_mass
    k, m = 0.5 * (k + k.T), 0.5 * (m + m.T)
    lam_k = np.linalg.eigvalsh(k)
    assert lam_k.min() >= -1e-9 * lam_k.max(), "K is not positive semi-definite"
    lam_m = np.linalg.eigvalsh(m)
    assert lam_m.min() > 1e-12 * lam_m.max(), "M (reduced) is not positive definite"
    scipy.linalg.cholesky(m)  # raises if not positive definite
    assert np.linalg.eigvalsh(0.5 * (a.mass + a.mass.T)).min() >= -1e-12 * lam_m.max(), "full M not PSD"

    modal = model.run_modal()
    f = modal.frequencies_hz
    assert np.isfinite(f).all() and (f >= 0).all()
    assert (f[~modal.rigid] > 0).all() and (f[modal.rigid] == 0).all()
    assert len(f) == k.shape[0]
    q = modal.modes
    assert np.isfinite(q).all()
    assert np.allclose(q.T @ a.mass @ q, np.eye(q.shape[1]), atol=1e-6), "modes are not mass-normalised"
    modal_k = q.T @ a.stiffness @ q
    omega2 = modal.omega**2
    # eigh is backward stable: errors are relative to the largest eigenvalue, not to each one
    assert np.allclose(np.diag(modal_k), omega2, rtol=1e-6, atol=1e-9 * omega2.max())
    assert np.abs(modal_k - np.diag(np.diag(modal_k))).max() <= 1e-6 * max(omega2.max(), 1.0)

    response = model.run_forced_response(np.array([200.0, 1500.0, 6000.0]))
    assert np.isfinite(response.peak).all() and (response.peak >= 0).all()


@MODEL_SETTINGS
@given(valid_gear_sets())
def test_generated_valid_gear_sets_build_sound_models(data):
    gs = parse_gearset(to_yaml(data), source="<generated>")
    assert gs.n_planets == data["planets"]["count"]
    assert gs.held_member == data["operation"]["held_member"]
    assert np.isfinite(gs.planet_angles).all() and gs.planet_angles[0] == 0.0
    check_model(GearSetModel(gs))


# --------------------------------------------------------------------------------------
# Broken gear sets: GearSetError naming the field, never another exception
# --------------------------------------------------------------------------------------

QUANTITY = re.compile(r"^-?[\d.]+(?:e[-+]?\d+)? \S+$")


def leaves(node, path=""):
    """(dotted path, parent, key) of every leaf value, named as the loader names fields."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        where = (f"{path}.{key}" if path else key) if isinstance(node, dict) else f"{path}[{key}]"
        if isinstance(value, (dict, list)):
            yield from leaves(value, where)
        else:
            yield where, node, key


def mappings(node, path=""):
    if isinstance(node, dict):
        yield path, node
        for key, value in node.items():
            yield from mappings(value, f"{path}.{key}" if path else key)
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from mappings(value, f"{path}[{i}]")


@st.composite
def broken_gear_sets(draw) -> tuple[dict, str, str]:
    """A valid gear set with one thing that is always wrong, and the field the error must name."""
    data = draw(valid_gear_sets())
    kind = draw(st.sampled_from(["unknown key", "nan", "no unit", "boolean", "wrong unit"]))
    if kind == "unknown key":
        path, mapping = draw(st.sampled_from(list(mappings(data))))
        mapping["zz_not_a_field"] = 1
        return data, (f"{path}.zz_not_a_field" if path else "zz_not_a_field"), kind
    quantities = [
        (p, parent, key) for p, parent, key in leaves(data) if isinstance(parent[key], str) and QUANTITY.match(parent[key])
    ]
    path, parent, key = draw(st.sampled_from(quantities))
    number, unit = parent[key].split(" ", 1)
    if kind == "nan":
        parent[key] = draw(st.sampled_from([f"nan {unit}", f"inf {unit}", f"-inf {unit}", math.nan, math.inf]))
    elif kind == "no unit":
        parent[key] = draw(st.sampled_from([1.5, -3, 2e9])) if float(number) == 0 or draw(st.booleans()) else number
    elif kind == "boolean":
        parent[key] = draw(st.booleans())
    else:
        parent[key] = f"{number} {'kg' if unit != 'kg' else 'm'}"
    return data, path, kind


@LOADER_SETTINGS
@given(broken_gear_sets())
def test_broken_gear_sets_raise_gearset_error_naming_the_field(case):
    data, path, kind = case
    with pytest.raises(GearSetError) as info:
        parse_gearset(to_yaml(data), source="<generated>")
    err = info.value
    assert err.field == path, f"{kind} at {path}, but: {err}"
    assert "\n" not in str(err)


JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["nan mm", "-1 kg", "rigid", "1e400 m", "0", "10**10**10 kg", "1/0 N/m", "2 kg**99", "1 mm mm", "0 deg"]),
    st.lists(st.integers(0, 3), max_size=3),
    st.dictionaries(st.sampled_from(["value", "unit", "x"]), st.sampled_from([1, "mm", None, True]), max_size=3),
)


@st.composite
def mutated_gear_sets(draw) -> dict:
    """A valid gear set with one arbitrary change: a leaf replaced by junk, a key removed, a flag flipped."""
    data = draw(valid_gear_sets())
    kind = draw(st.sampled_from(["junk", "delete leaf", "delete key", "flip a boolean"]))
    flags = [(parent, key) for _, parent, key in leaves(data) if isinstance(parent[key], bool)]
    if kind == "flip a boolean" and flags:  # rigid, distributed_mass: option combinations
        parent, key = draw(st.sampled_from(flags))
        parent[key] = not parent[key]
        return data
    if kind == "delete key":  # any key of any mapping, a whole section or sub-mapping too
        path, mapping = draw(st.sampled_from([(p, m) for p, m in mappings(data) if m]))
        del mapping[draw(st.sampled_from(sorted(mapping)))]
        return data
    path, parent, key = draw(st.sampled_from(list(leaves(data))))
    if kind == "delete leaf" and isinstance(parent, dict):
        del parent[key]
    else:
        parent[key] = draw(JUNK)
    return data


def build_or_refuse(text: str) -> None:
    """The loader either refuses with GearSetError or gives a gear set the model can use; a
    section only the forced response needs (transmission_error, damping: `modes` runs
    without them) is refused with GearSetError when the forced response asks for it."""
    try:
        gs = parse_gearset(text, source="<generated>")
    except GearSetError as exc:
        assert str(exc).startswith("<generated>: ") and "\n" not in str(exc)
        return
    try:
        check_model(GearSetModel(gs))
    except GearSetError as exc:
        message = str(exc)
        assert message.startswith(("<generated>: transmission_error: missing", "<generated>: damping: missing")), message
        assert "\n" not in message


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_gear_sets())
def test_arbitrary_changes_never_raise_anything_but_gearset_error(data):
    build_or_refuse(to_yaml(data))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(valid_gear_sets(), st.data())
def test_arbitrary_yaml_text_edits_never_raise_anything_but_gearset_error(data, edits):
    text = to_yaml(data)
    for _ in range(edits.draw(st.integers(1, 4))):
        at = edits.draw(st.integers(0, len(text)))
        cut = edits.draw(st.integers(0, 8))
        insert = edits.draw(
            st.sampled_from(["", ":", "- ", "{", "]", "&a ", "*a", "!!int ", "\t", "\n  ", "'", ".nan", "\x00", "é"])
        )
        text = text[:at] + insert + text[at + cut :]
    build_or_refuse(text)


# --------------------------------------------------------------------------------------
# Speed streams through SpeedFusion
# --------------------------------------------------------------------------------------


@cache
def held_model(held: str) -> GearSetModel:
    """The paper's example with ``held`` held (no modal solution needed for the speed checks)."""
    overrides = {"operation.held_member": held, f"{held}.support.theta_z": "rigid"}
    overrides.update({f"{m}.support.theta_z": "0 N*m/rad" for m in MEMBERS if m != held})
    return GearSetModel.from_file(None, overrides=overrides)


DEFAULTS = {
    s.name: s.default
    for s in parameter_specs(0.0, {"modal_damping_ratio": 0.02, "stiffness_damping_s": 0.0, "mass_damping_per_s": 0.0})
}


@st.composite
def configs(draw):
    values = dict(DEFAULTS)
    values["reversible_members"] = draw(st.lists(st.sampled_from(MEMBERS), unique=True))
    values["max_speed_rpm"] = draw(st.one_of(st.just(100000.0), st.floats(1.0, 1e308), st.sampled_from([1e300, 1.7e308])))
    values["speed_consistency_tolerance"] = draw(st.sampled_from([0.02, 0.3, 1.0]) | st.floats(1e-6, 1.0))
    values["stale_timeout_s"] = draw(st.one_of(st.just(1.0), st.floats(1e-3, 3600.0)))
    return validate_config(values)


def threshold_rad_s(model: GearSetModel, member: str) -> float:
    """The speed of ``member`` at which the mesh frequency is 1 Hz (the 'zero' threshold)."""
    return ZERO_MESH_FREQUENCY_HZ / float(model.mesh_frequency_hz(member, 1.0))


def speeds(member_threshold: float):
    """Member speeds [rad/s]: ordinary, near the zero threshold, and hostile ones."""
    return st.one_of(
        st.floats(-3000.0, 3000.0),
        st.floats(0.9, 1.1).map(lambda x: x * member_threshold),
        st.floats(-1.1, 1.1).map(lambda x: x * member_threshold),
        st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 5e-324, 1e300, -1e300, 1.7e308]),
        st.floats(allow_nan=True, allow_infinity=True),
    )


@st.composite
def streams(draw):
    """(held member, config, [(receipt time, {member: rad/s}), ...]) with bursts and out-of-order times."""
    held = draw(st.sampled_from(MEMBERS))
    model = held_model(held)
    cfg = draw(configs())
    events = []
    t = 0.0
    for _ in range(draw(st.integers(1, 25))):
        step = draw(st.one_of(st.just(0.0), st.floats(1e-4, 2.0), st.floats(-5.0, 0.0), st.just(1e4)))
        t += step  # 0: a burst at one instant; negative: out of order
        if draw(st.integers(0, 2)) == 0:
            # two measured members that (nearly) agree: Willis' relation, off by up to ±3 tolerances;
            # the first often just above its own 1 Hz threshold
            a, b = draw(st.permutations([m for m in MEMBERS if m != held]))
            values = {a: draw(st.one_of(st.floats(1.0, 1.1).map(lambda x, a=a: x * threshold_rad_s(model, a)), speeds(1.0)))}
            off = draw(st.floats(-3.0, 3.0)) * cfg.speed_consistency_tolerance
            with np.errstate(all="ignore"):
                values[b] = float(model.speeds(a, values[a])[b] * (1.0 + off))
            if draw(st.booleans()):
                values[held] = 0.0
        else:
            members = draw(st.lists(st.sampled_from(MEMBERS), min_size=1, max_size=3, unique=True))
            values = {m: draw(speeds(threshold_rad_s(model, m) if m != held else 1.0)) for m in members}
        events.append((t, values))
    return held, cfg, events


@STREAM_SETTINGS
@given(streams())
def test_speed_fusion_verdicts_are_always_sound(case):
    held, cfg, events = case
    model = held_model(held)
    gs = model.gearset
    fusion = SpeedFusion(cfg, model)
    for t, values in events:
        verdict = fusion.evaluate(dict(values), t)
        first_bad = next(
            (fusion.check_value(m, values[m]) for m in MEMBERS if m in values and fusion.check_value(m, values[m])), ""
        )
        if not verdict.accepted:
            assert verdict.reason in REJECT_REASONS or verdict.reason == IGNORED_HELD_AT_REST
            assert verdict.speeds is None
            if first_bad:
                assert verdict.reason == first_bad, "the first bad value (in member order) is the reason"
            continue
        assert verdict.reason == "" and not first_bad
        s = verdict.speeds
        assert set(s) == set(MEMBERS) and all(math.isfinite(v) for v in s.values()), s
        assert s[held] == 0.0
        f = verdict.mesh_frequency_hz
        assert math.isfinite(f) and f >= ZERO_MESH_FREQUENCY_HZ, (f, s)
        assert f == pytest.approx(float(mesh_frequency_hz(gs.sun_teeth, s["sun"], s["carrier"])), rel=1e-12)
        # Willis: the ring side of the mesh agrees with the sun side to the tolerance
        assert willis_residual(gs.sun_teeth, gs.ring_teeth, s) <= cfg.speed_consistency_tolerance * (1 + 1e-9)
        assert set(verdict.measured) <= set(MEMBERS) and any(m in verdict.measured for m in values if m != held)
        for m in values:
            if m != held and m not in cfg.reversible_members:
                assert values[m] > 0, f"{m} ran backwards though it is not reversible"


@STREAM_SETTINGS
@given(st.sampled_from(MEMBERS), st.sampled_from(MEMBERS), configs(), st.data())
def test_value_reject_reasons_on_arrays_equals_check_value(held, member, cfg, data):
    model = held_model(held)
    values = data.draw(st.lists(speeds(threshold_rad_s(model, member) if member != held else 1.0), min_size=1, max_size=40))
    fusion = SpeedFusion(cfg, model)
    vectorised = value_reject_reasons(cfg, model, member, np.array(values, dtype=float))
    assert vectorised.shape == (len(values),)
    assert list(vectorised) == [fusion.check_value(member, v) for v in values]
    assert set(vectorised) <= set(REJECT_REASONS) | {""}
    for v, reason in zip(values, vectorised, strict=True):
        if reason == "" and member != held:  # usable: finite, not too fast, mesh frequency >= 1 Hz
            assert math.isfinite(v) and abs(v) * RPM_PER_RAD_S <= cfg.max_speed_rpm
            assert float(model.mesh_frequency_hz(member, v)) >= ZERO_MESH_FREQUENCY_HZ
            assert math.isfinite(float(model.mesh_frequency_hz(member, v)))


def test_held_models_are_the_example_with_the_held_member_changed():
    for held in MEMBERS:
        gs = held_model(held).gearset
        assert gs.held_member == held and gs.supports[held][5] == math.inf


# --------------------------------------------------------------------------------------
# What the properties found (regressions)
# --------------------------------------------------------------------------------------


def config(**changes):
    return validate_config({**DEFAULTS, **changes})


def test_two_members_each_fast_enough_but_combined_below_1_hz_are_rejected_as_zero():
    """Held ring, tolerance 1: sun 0.25 rad/s (1.36 Hz alone) and carrier 0.137 rad/s (2.72 Hz alone)
    agree within the tolerance, but together give 0.85 Hz: once accepted, now 'zero'."""
    model = held_model("ring")
    fusion = SpeedFusion(config(speed_consistency_tolerance=1.0), model)
    values = {"sun": 0.25, "carrier": 0.13662790697674418}
    assert fusion.check_value("sun", values["sun"]) == "" and fusion.check_value("carrier", values["carrier"]) == ""
    verdict = fusion.evaluate(values, 0.0)
    assert (verdict.accepted, verdict.reason) == (False, "zero")
    assert fusion.latest == {}, "a rejected sample is not remembered"
    assert fusion.evaluate({"sun": 0.25}, 0.0).accepted  # alone, it is a usable (slow) speed


def test_a_speed_whose_mesh_frequency_overflows_is_too_fast():
    """max_speed_rpm 1.7e308 (accepted by the configuration): a ring speed of 1.5e307 rad/s (1.43e308 rpm) is below it,
    but the sun's derived speed gives an infinite mesh frequency: once accepted, now 'too_fast'."""
    model = held_model("carrier")
    cfg = config(max_speed_rpm=1.7e308)
    assert SpeedFusion(cfg, model).check_value("ring", 1.5e307) == "too_fast"
    assert list(value_reject_reasons(cfg, model, "ring", np.array([1.5e307, 100.0]))) == ["too_fast", ""]
