"""Free vibration: invariances, symmetry classes, excitation rules, planar limit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg
from conftest import model_from

from gear_dynamics_ros.model.assembly import assemble
from gear_dynamics_ros.model.gearset_file import load_gearset
from gear_dynamics_ros.model.gearset_model import GearSetModel
from gear_dynamics_ros.model.modal import run_modal


def _frequencies(gs) -> np.ndarray:
    return run_modal(assemble(gs)).frequencies_hz


def test_modes_are_mass_normalised_and_orthogonal(example):
    modal = example.run_modal()
    q, m, k = modal.modes, example.assembly.mass, example.assembly.stiffness
    assert np.allclose(q.T @ m @ q, np.eye(q.shape[1]), atol=1e-9)
    assert np.allclose(q.T @ k @ q, np.diag(modal.omega**2), atol=1e-6 * modal.omega.max() ** 2)


def test_rotating_or_renumbering_the_planets_leaves_frequencies_unchanged(example):
    gs = example.gearset
    base = _frequencies(gs)
    rotated = replace(gs, planet_angles=gs.planet_angles + 0.4321)
    renumbered = replace(gs, planet_angles=gs.planet_angles[[2, 0, 3, 1]])
    for other in (rotated, renumbered):
        assert np.allclose(_frequencies(other), base, rtol=1e-9, atol=1e-6)


def test_renumbering_unequally_spaced_planets_leaves_frequencies_unchanged():
    angles = ["0 deg", f"{360 * 40 / 172} deg", f"{360 * 88 / 172} deg", f"{360 * 130 / 172} deg"]
    model = model_from({"planets.angles": angles})
    gs = model.gearset
    base = _frequencies(gs)
    assert np.allclose(_frequencies(replace(gs, planet_angles=gs.planet_angles[[3, 1, 0, 2]])), base, rtol=1e-9, atol=1e-6)
    # unequal spacing splits the degenerate pairs of the equally spaced set
    assert all(g.multiplicity == 1 for g in model.run_modal().groups[:20])


def test_reversed_torque_with_swapped_hands_is_the_mirror_image(example):
    """The in-plane mirror maps a CCW set with hands h onto a CW set with hands -h (a mirror
    swaps helix hands), so those two have equal frequencies. Reversing the torque alone is
    not a symmetry: it changes whether the chevron's apex leads, and the frequencies move."""
    base = example.modal.frequencies_hz
    mirrored = model_from({"operation.sun_torque": "cw", "tooth_geometry.sun_left_side_hand": "left"})
    assert np.allclose(mirrored.modal.frequencies_hz, base, rtol=1e-9, atol=1e-6)
    reversed_only = model_from({"operation.sun_torque": "cw"})
    assert not np.allclose(reversed_only.modal.frequencies_hz, base, rtol=1e-6)


def test_pairs_and_symmetry_classes_of_the_example(example):
    groups = example.modal.groups
    for g in groups:
        if g.multiplicity > 2:
            # all planets vibrating alone (central members still): one frequency, N modes
            assert g.type == "planet" and g.multiplicity == 4, g
            assert g.member_shares["sun"] + g.member_shares["ring"] < 1e-6
            continue
        # equally spaced planets: k = 1 modes come in degenerate pairs, the others single
        assert g.multiplicity == (2 if g.wavenumber == 1 else 1), g
        # identical sides of opposite hand: every mode is left/right symmetric or antisymmetric
        assert g.sides in ("unison", "opposite"), g
        assert abs(sum(g.energy_shares.values()) - 1) < 1e-9
        assert abs(sum(g.element_shares.values()) - 1) < 1e-9
        meshes = sum(v for k, v in g.element_shares.items() if k.startswith("sun-planet"))
        assert meshes == pytest.approx(g.energy_shares["sun-planet meshes"], abs=1e-12)


def _excited_wavenumbers(model, harmonic, stagger=0.0):
    """The phase indices present in the groups that harmonic l excites."""
    groups = [model.modal.groups[r.group] for r in model.resonances(stagger) if r.harmonic == harmonic]
    assert groups
    return {k for g in groups for k in g.wavenumbers}


def _expected_wavenumber(z_sun, n, harmonic):
    k = (harmonic * z_sun) % n
    return min(k, n - k)


def test_first_harmonic_of_the_example_excites_only_sequentially_phased_modes(example):
    """N = 4, Z_s = 47: l Z_s mod 4 = 3 ≡ -1, so harmonic 1 reaches only k = 1 modes."""
    excited = [example.modal.groups[r.group] for r in example.resonances(0.0) if r.harmonic == 1]
    assert excited
    assert {g.wavenumber for g in excited} == {1}
    assert {g.type for g in excited} <= {"sequentially-phased", "counter-phased"}
    assert _excited_wavenumbers(example, 2) == {_expected_wavenumber(47, 4, 2)} == {2}


@pytest.mark.parametrize(
    "n, z_sun, z_planet, z_ring",
    [(3, 50, 37, 124), (5, 48, 42, 132), (4, 47, 39, 125), (6, 45, 39, 123)],
)
def test_harmonic_selects_the_wavenumber_from_n_and_teeth(n, z_sun, z_planet, z_ring):
    overrides = {
        "planets.count": n,
        "sun.teeth": z_sun,
        "planet.teeth": z_planet,
        "ring.teeth": z_ring,
        "sun.base_radius": None,
        "planet.base_radius": None,
        "ring.base_radius": None,
        "transmission_error.sun_planet": [{"amplitude": "0.4 um", "phase": "0 rad"}] * 4,
        "transmission_error.ring_planet": [{"amplitude": "0.5 um", "phase": "0.3 rad"}] * 4,
    }
    if n == 6:
        overrides["planet.connecting_structure.outer_diameter"] = "60 mm"
    model = model_from(overrides)
    assert (z_sun + z_ring) % n == 0
    for harmonic in range(1, 5):
        expected = _expected_wavenumber(z_sun, n, harmonic)
        groups = [model.modal.groups[r.group] for r in model.resonances(0.0) if r.harmonic == harmonic]
        assert groups
        for g in groups:
            # every excited group holds the predicted pattern; a planet-mode family
            # (2 <= k <= N-2 at one frequency) may hold its other members too
            assert expected in g.wavenumbers, (harmonic, g)
            if g.type != "planet":
                assert g.wavenumbers == (expected,), (harmonic, g)


def _planar_reference(gs):
    """An independent planar (Lin-Parker type) model: x, y, θ of every member.

    Both helix halves lumped into one plane: mesh and bearing stiffnesses doubled, masses
    and polar inertias those of the whole (rigid) member. Lines of action from Eqs. (1)
    and (6); the carrier pin point moves by θ_c z × r_c e_c.
    """
    n = gs.n_planets
    members = [gs.bodies["sun"], gs.bodies["ring"], gs.bodies["carrier"]] + [gs.planet] * n
    size = 3 * len(members)
    m = np.zeros((size, size))
    k = np.zeros((size, size))
    for i, b in enumerate(members):
        mass = 2 * b.side.mass + b.middle.mass
        polar = 2 * b.side.polar_inertia + b.middle.polar_inertia
        m[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = np.diag([mass, mass, polar])

    def spring(coeffs, stiffness):
        g = np.zeros(size)
        for index, c in coeffs:
            g[index] += c
        k[:, :] += stiffness * np.outer(g, g)

    phi_sp, phi_rp = gs.sun_planet_pressure_angle, gs.ring_planet_pressure_angle
    kb = gs.planet_bearing
    for i, a in enumerate(gs.planet_angles):
        p = 3 * (3 + i)
        psi_s = phi_sp - a  # Eq. (1): t = (sin ψ, cos ψ) in (x, y)
        psi_r = phi_rp + a  # Eq. (6): t = (-sin ψ, cos ψ)
        ks = 2 * gs.sun_planet_mesh_stiffness[0, i]
        kr = 2 * gs.ring_planet_mesh_stiffness[0, i]
        ts, tr = (np.sin(psi_s), np.cos(psi_s)), (-np.sin(psi_r), np.cos(psi_r))
        spring(
            [(0, ts[0]), (1, ts[1]), (2, gs.sun_base_radius), (p, -ts[0]), (p + 1, -ts[1]), (p + 2, gs.planet_base_radius)], ks
        )
        spring(
            [(3, tr[0]), (4, tr[1]), (5, gs.ring_base_radius), (p, -tr[0]), (p + 1, -tr[1]), (p + 2, -gs.planet_base_radius)], kr
        )
        rc = gs.carrier_pin_radius
        er, et = (np.cos(a), np.sin(a)), (-np.sin(a), np.cos(a))
        for d, kk in ((er, kb.radial), (et, kb.tangential)):
            # carrier point velocity from θ_c: r_c e_t; projected on d
            spring([(6, d[0]), (7, d[1]), (8, rc * (d[0] * et[0] + d[1] * et[1])), (p, -d[0]), (p + 1, -d[1])], 2 * kk)
    for i, name in enumerate(("sun", "ring", "carrier")):
        sup = gs.supports[name]
        for local, value in ((0, sup[1]), (1, sup[0]), (2, sup[5])):  # x, y, θz
            if np.isfinite(value):
                k[3 * i + local, 3 * i + local] += value
            else:
                k[3 * i + local, 3 * i + local] += 0.0
    grounded = [
        3 * i + local
        for i, name in enumerate(("sun", "ring", "carrier"))
        for local, value in ((0, gs.supports[name][1]), (1, gs.supports[name][0]), (2, gs.supports[name][5]))
        if not np.isfinite(value)
    ]
    keep = [j for j in range(size) if j not in grounded]
    lam = scipy.linalg.eigh(k[np.ix_(keep, keep)], m[np.ix_(keep, keep)], eigvals_only=True)
    return np.sqrt(np.clip(lam, 0, None)) / (2 * np.pi)


def test_zero_helix_rigid_case_is_a_planar_model():
    overrides = {
        "tooth_geometry.helix_angle": "0 deg",
        "sun.base_radius": None,
        "planet.base_radius": None,
        "ring.base_radius": None,
        "sun.connecting_structure.rigid": True,
        "planet.connecting_structure.rigid": True,
        "ring.connecting_structure.rigid": True,
        "planet_bearing.tangential": "150 N/um",
    }
    gs = load_gearset(None, overrides)
    model = GearSetModel(gs)
    a = model.assembly
    # reduced coordinates are the middle nodes: split into in-plane and out-of-plane
    t = a.transform
    middle = np.array([".middle." in lab for lab in a.labels])
    kept = [a.labels[int(np.flatnonzero(middle & (t[:, j] == 1.0))[0])] for j in range(t.shape[1])]
    in_plane = np.array([lab.split(".")[-1] in ("x", "y", "theta_z") for lab in kept])
    k, m = a.reduced_stiffness, a.reduced_mass
    for mat in (k, m):
        cross = mat[np.ix_(in_plane, ~in_plane)]
        assert np.abs(cross).max() <= 1e-9 * np.abs(mat).max()
    lam = scipy.linalg.eigh(k[np.ix_(in_plane, in_plane)], m[np.ix_(in_plane, in_plane)], eigvals_only=True)
    f3d = np.sqrt(np.clip(lam, 0, None)) / (2 * np.pi)
    f2d = _planar_reference(gs)
    assert f3d.shape == f2d.shape
    rigid = f2d < 1.0  # the gear-train rotation (numerically ~1e-4 Hz in both)
    assert rigid.sum() == 1 and (f3d < 1.0).sum() == 1
    assert np.allclose(f3d[~rigid], f2d[~rigid], rtol=1e-8)


def test_the_eigen_solution_is_the_same_whatever_the_blas_threads():
    """The node runs one BLAS thread, a test or a notebook the library default: the modes must
    be the same to rounding (with the PyPI venv's OpenBLAS 0.3.31 the same bits; 0.3.17, the
    22.04 floor's, rounds by alignment too), whatever basis a repeated frequency's vectors
    take, and the eigenvalues equal scipy's generalised ones."""
    from threadpoolctl import threadpool_limits

    from gear_dynamics_ros.model.modal import generalized_eigh

    a = GearSetModel.from_file(None).assembly
    k, m = a.reduced_stiffness, a.reduced_mass
    k, m = 0.5 * (k + k.T), 0.5 * (m + m.T)
    with threadpool_limits(limits=2, user_api="blas"):
        lam2, q2 = generalized_eigh(k, m)
    with threadpool_limits(limits=1, user_api="blas"):
        lam1, q1 = generalized_eigh(k, m)
    np.testing.assert_allclose(lam1, lam2, rtol=0, atol=1e-13 * lam1.max())
    spectral1, spectral2 = (q1 * lam1) @ q1.T, (q2 * lam2) @ q2.T  # basis-free: q diag(λ) qᵀ
    np.testing.assert_allclose(spectral1, spectral2, rtol=0, atol=1e-12 * np.abs(spectral1).max())
    np.testing.assert_allclose(lam1, scipy.linalg.eigh(k, m, eigvals_only=True), rtol=0, atol=1e-13 * lam1.max())
    np.testing.assert_allclose(q1.T @ m @ q1, np.eye(lam1.size), atol=1e-10)
