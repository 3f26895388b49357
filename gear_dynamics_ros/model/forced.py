"""Forced response to transmission-error excitation by modal summation (Eqs. 18-22).

For a mesh frequency ω_m, the 4N transmission errors are Fourier series (Eqs. 18-19)

    e_k(t) = Σ_l ê_l cos(l ω_m t + σ_l + l κ_k) = Re Σ_l E_lk exp(j l ω_m t),

with the phase κ_k of mesh k built from γ_spi, γ_rpi, γ_rs and γ_stg. The transmission
error enters the relative mesh displacement as p_k = g_k·q - s_k e_k (Eq. 4: s = +1,
Eq. 9: s = -1), so it loads the structure with F(t) = Σ_k s_k k_k g_k e_k(t) (Eq. 20).
Each harmonic is solved by modal summation (Eq. 21):

    q_l = Σ_λ Q_λ (Q_λᵀ F_l) / (ω_λ² - l²ω_m² + j 2 l ζ_λ ω_λ ω_m),

summed over harmonics and meshes (Eq. 22), and the dynamic mesh force is
F_k(t) = k_k p_k(t). Everything is vectorised over the frequency grid: the cost is a few
matrix products of size (frequencies x modes) x (modes x meshes) per harmonic.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .assembly import Assembly, node_dofs
from .modal import ModalResult
from .parameters import Damping, Excitation, GearSet

#: points per period of the highest harmonic used to find the waveform's lobes, and the
#: Newton steps (from the parabola vertex) that then refine each lobe (exact to rounding on
#: random waveforms, test_forced)
PEAK_SAMPLES_PER_HARMONIC = 8
PEAK_NEWTON_STEPS = 4


def mesh_phases(gs: GearSet, assembly: Assembly, excitation: Excitation | None = None) -> np.ndarray:
    """Phase κ_k of every mesh relative to the reference s-p1 mesh on the left side.

    Eqs. (18b-d), (19a-d) with the kinematic phasing of this frame (docs/model.md,
    "Mesh phasing"): the sun's tooth pattern reaches planet i later by α_i/(Ω_s - Ω_c), so
    γ_spi = s_p Z_s α_i and γ_rpi = -s_p Z_r α_i, where s_p = +1 when the planets spin
    counter-clockwise relative to the carrier (seen from +z). The paper's Eq. (18c)/(19c)
    have the same two patterns with the rotation labels the other way round.
    """
    ex = excitation or gs.excitation
    s_p = gs.planet_spin_sign
    out = np.empty(len(assembly.meshes))
    for j, mesh in enumerate(assembly.meshes):
        alpha = gs.planet_angles[mesh.planet]
        if mesh.kind == "sun-planet":
            phase = s_p * gs.sun_teeth * alpha  # γ_spi, Eq. (18c)
        else:
            phase = -s_p * gs.ring_teeth * alpha + ex.ring_to_sun_phase  # γ_rpi + γ_rs, Eq. (19)
        if mesh.side == 1:
            phase += ex.stagger  # γ_stg, Eqs. (18d), (19d)
        out[j] = phase
    return out


def excitation_amplitudes(gs: GearSet, assembly: Assembly, excitation: Excitation | None = None) -> np.ndarray:
    """Complex TE amplitudes E[l, k] = ê_l exp(j(σ_l + l κ_k)), shape (L, 4N), metres."""
    ex = excitation or gs.excitation
    kappa = mesh_phases(gs, assembly, ex)
    l = np.arange(1, ex.harmonics + 1)[:, None]
    kinds = np.array([m.kind == "sun-planet" for m in assembly.meshes])
    amp = np.where(
        kinds, np.array([h.amplitude for h in ex.sun_planet])[:, None], np.array([h.amplitude for h in ex.ring_planet])[:, None]
    )
    sigma = np.where(
        kinds, np.array([h.phase for h in ex.sun_planet])[:, None], np.array([h.phase for h in ex.ring_planet])[:, None]
    )
    to_normal = np.array([m.te_to_normal for m in assembly.meshes])
    return to_normal * amp * np.exp(1j * (sigma + l * kappa[None, :]))


def force_vectors(assembly: Assembly, te: np.ndarray) -> np.ndarray:
    """F_l = Σ_k s_k k_k g_k E_lk in full coordinates, shape (L, n_dof) (Eqs. 17c-f, 20)."""
    weights = np.array([m.te_sign * m.stiffness for m in assembly.meshes])
    return (te * weights[None, :]) @ assembly.mesh_gradients


@dataclass
class ModalForcing:
    """Frequency-independent part of the modal summation for one excitation."""

    mesh_modal: np.ndarray  # (4N, modes): g_k·Q_λ, mesh deflection per modal coordinate
    modal_force: np.ndarray  # (L, modes): Q_λᵀ F_l
    te: np.ndarray  # (L, 4N): E_lk
    te_sign: np.ndarray  # (4N,)
    stiffness: np.ndarray  # (4N,)


def modal_forcing(modal: ModalResult, excitation: Excitation | None = None) -> ModalForcing:
    a = modal.assembly
    te = excitation_amplitudes(a.gearset, a, excitation)
    mesh_modal = a.mesh_gradients @ modal.modes
    f = force_vectors(a, te)
    return ModalForcing(
        mesh_modal=mesh_modal,
        modal_force=f @ modal.modes,
        te=te,
        te_sign=np.array([m.te_sign for m in a.meshes]),
        stiffness=a.mesh_stiffnesses,
    )


def modal_receptance(omega_modes: np.ndarray, zeta: np.ndarray, omega: np.ndarray, harmonics: int) -> np.ndarray:
    """1 / (ω_λ² - l²ω² + j 2 l ζ_λ ω_λ ω), shape (F, L, modes) (Eq. 21b).

    In real arithmetic, (a - jb) / (a² + b²), in place: about twice as fast as a complex
    division (the sweep's largest array: every point, harmonic and mode)."""
    lw = (omega[:, None] * np.arange(1, harmonics + 1)[None, :])[:, :, None]  # (F, L, 1)
    re = omega_modes**2 - lw * lw
    minus_im = (-2.0 * zeta * omega_modes) * lw
    scale = re * re
    scale += np.square(minus_im)
    np.reciprocal(scale, out=scale)
    out = np.empty(re.shape, dtype=complex)
    np.multiply(re, scale, out=out.real)
    np.multiply(minus_im, scale, out=out.imag)
    return out


def _refine(re: np.ndarray, im: np.ndarray, t: np.ndarray, half_step: float) -> np.ndarray:
    """Newton steps on dF/dθ from angles t (rows, candidates); returns |F| at the result.

    cos(lθ), sin(lθ) come from cos θ, sin θ by angle addition, so each step costs one
    trigonometric pair per point whatever the number of harmonics L."""
    n_h = re.shape[1]
    res = [re[:, l, None] for l in range(n_h)]
    ims = [im[:, l, None] for l in range(n_h)]

    def harmonic_trig(theta):
        """cos(lθ), sin(lθ) for l = 1..L by angle addition from cos θ, sin θ."""
        c1, s1 = np.cos(theta), np.sin(theta)
        out = [(c1, s1)]
        for _ in range(n_h - 1):
            c, s = out[-1]
            out.append((c * c1 - s * s1, s * c1 + c * s1))
        return out

    for _ in range(PEAK_NEWTON_STEPS):
        d1 = d2 = 0.0
        for l, (c, s) in enumerate(harmonic_trig(t)):
            d1 = d1 - (l + 1) * (res[l] * s + ims[l] * c)  # F'(θ)
            d2 = d2 - (l + 1) ** 2 * (res[l] * c - ims[l] * s)  # F''(θ)
        step = np.divide(d1, d2, out=np.zeros_like(d1), where=d2 != 0)
        t = t - np.clip(step, -half_step, half_step)
    f = 0.0
    for l, (c, s) in enumerate(harmonic_trig(t)):
        f = f + res[l] * c - ims[l] * s
    return np.abs(f)


def waveform_peak(harmonics: np.ndarray) -> np.ndarray:
    """max over one cycle of |Re Σ_l P_l exp(j l θ)|, for P of shape (F, L, k) -> (F, k).

    The waveform is sampled at PEAK_SAMPLES_PER_HARMONIC points per period of the highest
    harmonic and the best sample refined by Newton steps on dF/dθ. A waveform's two largest
    lobes can be nearly equal, so every other sampled local maximum that could still hold the
    true peak (its sample within max|F''| Δθ²/8 of the refined best) is refined too: exact to
    rounding. One harmonic: the peak is |P| itself.
    """
    n_f, n_h, n_k = harmonics.shape
    if n_h == 1:
        return np.abs(harmonics[:, 0, :])
    p = np.ascontiguousarray(np.moveaxis(harmonics, 1, 2)).reshape(n_f * n_k, n_h)  # (F k, L)
    re, im = p.real, p.imag
    l = np.arange(1, n_h + 1)
    n_s = PEAK_SAMPLES_PER_HARMONIC * n_h
    theta = 2 * np.pi * np.arange(n_s) / n_s
    half_step = np.pi / n_s
    signed = re @ np.cos(np.outer(l, theta)) - im @ np.sin(np.outer(l, theta))
    sampled = np.abs(signed)
    rows = np.arange(sampled.shape[0])
    best = np.argmax(sampled, axis=1)

    def vertex(r, i):
        """Newton's start: the vertex of the parabola through sample i and its neighbours."""
        y0, y1, y2 = signed[r, i - 1], signed[r, i], signed[r, (i + 1) % n_s]
        bend = y0 - 2.0 * y1 + y2
        shift = np.clip(np.divide(0.5 * (y0 - y2), bend, out=np.zeros_like(bend), where=bend != 0), -0.5, 0.5)
        return theta[i] + shift * (2.0 * half_step)

    peak = np.maximum(_refine(re, im, vertex(rows, best)[:, None], half_step)[:, 0], sampled[rows, best])
    # a lobe whose sample is lower than the peak by more than its curvature allows cannot
    # win: only rows with such a sample away from the best one (and its two neighbours,
    # which belong to the best lobe) need their other local maxima refined
    curvature = (l**2 * np.abs(p)).sum(1)
    high = sampled >= (peak - 1.01 * curvature * half_step**2 / 2)[:, None]
    for offset in (-1, 0, 1):
        high[rows, (best + offset) % n_s] = False
    doubt = np.flatnonzero(high.any(axis=1))
    if doubt.size:
        s_d = sampled[doubt]
        local = high[doubt] & (s_d >= np.roll(s_d, 1, axis=1)) & (s_d >= np.roll(s_d, -1, axis=1))
        n_c = min(2 * n_h, n_s)
        scores = np.where(local, s_d, -1.0)
        candidates = np.argpartition(scores, n_s - n_c, axis=1)[:, n_s - n_c :]
        refined = _refine(re[doubt], im[doubt], vertex(doubt[:, None], candidates), half_step)
        refined = np.where(np.take_along_axis(scores, candidates, 1) >= 0, refined, 0.0)
        peak[doubt] = np.maximum(peak[doubt], refined.max(axis=1))
    return peak.reshape(n_f, n_k)


def grouped_waveform_peak(
    harmonics: np.ndarray,
    groups: list[np.ndarray],
    lead_groups: list[np.ndarray] | None = None,
    rtol: float = 1e-8,
) -> np.ndarray:
    """waveform_peak, computing once per group of time-shifted copies.

    ``groups`` lists meshes that are often copies of each other (the same mesh type and
    side of every planet: with equally spaced planets each is its neighbour's waveform one
    planet-passing later). A member is a copy of the group's first member (its lead),
    shifted in time by τ, where P_l = P_lead,l e^{j l τ} for every harmonic l; τ is read
    where the lead's first harmonic is largest and the relation is then checked at every
    frequency to ``rtol`` of the waveform's size. Where it holds, the member's peak is the
    lead's; everywhere else it is computed, so unequal spacing simply computes everything.
    ``lead_groups`` (positions in ``groups``) groups the leads the same way (the left and
    right side of one mesh type: copies for γ_stg = 0 and π).
    The leads, and then all the waveforms that are not copies, go through waveform_peak in
    one call each: one call on many waveforms costs far less than many calls on few.
    """
    n_f, n_h, n_k = harmonics.shape
    peak = np.empty((n_f, n_k))
    leads = np.array([members[0] for members in groups], dtype=int)
    lead_harmonics = harmonics[:, :, leads]
    if lead_groups:
        peak[:, leads] = grouped_waveform_peak(lead_harmonics, lead_groups, rtol=rtol)
    else:
        peak[:, leads] = waveform_peak(lead_harmonics)
    members_of = [np.asarray(members[1:], dtype=int) for members in groups]
    followers = np.concatenate(members_of) if members_of else np.zeros(0, dtype=int)
    if not followers.size:
        return peak
    their_lead = np.concatenate([np.full(m.size, members[0]) for m, members in zip(members_of, groups, strict=True)])
    lead = harmonics[:, :, their_lead]  # (F, L, followers)
    follower = harmonics[:, :, followers]
    # e^{j τ} per follower, read where its lead is largest (a zero lead: any τ will do)
    at = np.argmax(np.abs(lead[:, 0]), axis=0)
    column = np.arange(followers.size)
    ratio = follower[at, 0, column] * np.conj(lead[at, 0, column])
    unit = np.divide(ratio, np.abs(ratio), out=np.ones_like(ratio), where=np.abs(ratio) > 0)
    shift = unit[None, :] ** np.arange(1, n_h + 1)[:, None]  # (L, followers): e^{j l τ}
    scale = np.abs(lead).sum(axis=1)  # (F, followers)
    differs = np.abs(follower - lead * shift).sum(axis=1) > rtol * scale
    peak[:, followers] = peak[:, their_lead]
    f_idx, j_idx = np.nonzero(differs)
    if f_idx.size:
        k_idx = followers[j_idx]
        peak[f_idx, k_idx] = waveform_peak(harmonics[f_idx, :, k_idx][:, :, None])[:, 0]
    return peak


@dataclass
class ForcedResponse:
    """Dynamic mesh forces over a mesh-frequency sweep (Figs. 6-9)."""

    gearset: GearSet
    mesh_frequency_hz: np.ndarray  # (F,)
    mesh_names: list[str]
    harmonics: np.ndarray  # (F, L, 4N) complex mesh-force amplitudes [N]
    peak: np.ndarray  # (F, 4N) max |F_k(t)| over a mesh cycle [N]
    support_names: list[str]
    support_harmonics: np.ndarray  # (F, L, n_supports) complex support-spring forces [N or N*m]
    excitation: Excitation
    damping: Damping
    modes_used: int

    @cached_property
    def support_peak(self) -> np.ndarray:
        """(F, n_supports) max |k q(t)| over a mesh cycle [N or N*m], computed when asked."""
        return waveform_peak(self.support_harmonics)

    def curve(self, name: str) -> np.ndarray:
        return self.peak[:, self.mesh_names.index(name)]

    def as_dict(self) -> dict:
        return {
            "gearset": self.gearset.name,
            "gearset_sha256": self.gearset.sha256,
            "stagger_rad": self.excitation.stagger,
            "ring_to_sun_phase_rad": self.excitation.ring_to_sun_phase,
            "harmonics": self.excitation.harmonics,
            "damping": damping_dict(self.damping),
            "modes_used": self.modes_used,
            "amplitude_definition": "peak of |F(t)| over one mesh cycle, dynamic part [N]",
            "mesh_frequency_hz": self.mesh_frequency_hz.tolist(),
            "meshes": {n: self.peak[:, i].tolist() for i, n in enumerate(self.mesh_names)},
            "supports": {n: self.support_peak[:, i].tolist() for i, n in enumerate(self.support_names)},
        }

    def save(self, path) -> None:
        """JSON (``.json``) or CSV (any other suffix): one column per mesh, newtons."""
        path = str(path)
        if path.endswith(".json"):
            import json  # here: the model imports nothing it does not compute with (start-up)

            with open(path, "w", encoding="utf-8") as f:
                json.dump(self.as_dict(), f)
            return
        header = ["mesh_frequency_hz"] + [f"{n} [N]" for n in self.mesh_names] + [f"{n}" for n in self.support_names]
        table = np.column_stack([self.mesh_frequency_hz, self.peak, self.support_peak])
        np.savetxt(path, table, delimiter=",", header=",".join(header), comments="", fmt="%.6g")

    def plot(self, axes=None, label: str | None = None):
        from ..viz.plotting import plot_forced_response

        return plot_forced_response(self, axes=axes, label=label)

    def waveform(self, index: int, mesh: str, samples: int = 256) -> tuple[np.ndarray, np.ndarray]:
        """(mesh-cycle angle, dynamic mesh force) over one mesh cycle at frequency ``index``."""
        p = self.harmonics[index, :, self.mesh_names.index(mesh)]
        theta = 2 * np.pi * np.arange(samples) / samples
        l = np.arange(1, len(p) + 1)
        return theta, (p[:, None] * np.exp(1j * np.outer(l, theta))).sum(0).real


def damping_dict(d: Damping) -> dict:
    if d.model == "modal":
        return {"model": "modal", "modal_ratio": d.modal_ratio}
    return {
        "model": "proportional",
        "stiffness_coefficient_s": d.stiffness_coefficient,
        "mass_coefficient_per_s": d.mass_coefficient,
    }


def _support_dofs(assembly: Assembly) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Finite, non-zero support springs: names, DOF indices, stiffnesses."""
    from .parameters import NODE_DOFS

    names, dofs, ks = [], [], []
    for member, name in enumerate(("sun", "ring", "carrier")):
        values = assembly.gearset.supports[name]
        idx = node_dofs(member, 1)
        for d, (dof_name, k) in enumerate(zip(NODE_DOFS, values, strict=True)):
            if np.isfinite(k) and k > 0:
                unit = "N" if d < 3 else "N*m"
                names.append(f"{name}-support-{dof_name} [{unit}]")
                dofs.append(idx[d])
                ks.append(k)
    return names, np.array(dofs, dtype=int), np.array(ks)


def forced_response(
    modal: ModalResult,
    mesh_frequency_hz: np.ndarray,
    excitation: Excitation | None = None,
    damping: Damping | None = None,
    max_mode_frequency_hz: float | None = None,
) -> ForcedResponse:
    """Steady-state response over a grid of mesh frequencies (Eqs. 20-22)."""
    ex = excitation or modal.assembly.gearset.excitation
    return forced_responses(modal, mesh_frequency_hz, [ex], damping, max_mode_frequency_hz)[0]


def forced_responses(
    modal: ModalResult,
    mesh_frequency_hz: np.ndarray,
    excitations: list[Excitation],
    damping: Damping | None = None,
    max_mode_frequency_hz: float | None = None,
    chunk: int = 1024,
    supports: bool = True,
) -> list[ForcedResponse]:
    """Several excitations (e.g. stagger cases) over one grid, sharing the receptances.

    ``supports=False`` leaves out the support-spring forces (ForcedResponse.support_names
    empty): a third less work when only the mesh forces are wanted."""
    # Long on purpose: the modal summation (Eqs. 18-22) step by step, each step reusing the last one's arrays.
    a = modal.assembly
    gs = a.gearset
    damp = damping or gs.damping
    freqs = np.asarray(mesh_frequency_hz, dtype=float)
    sel = np.arange(modal.omega.size)
    if max_mode_frequency_hz is not None:
        sel = np.flatnonzero(modal.frequencies_hz <= max_mode_frequency_hz)
    w = modal.omega[sel]
    zeta = damp.ratios(w)
    n_h = excitations[0].harmonics
    if any(e.harmonics != n_h for e in excitations):
        raise ValueError("all excitations of one sweep must have the same number of harmonics")
    support_names, support_dofs, support_k = _support_dofs(a)
    if not supports:
        support_names, support_dofs, support_k = [], support_dofs[:0], support_k[:0]
    n_mesh = len(a.meshes)
    kinds = sorted({(m.kind, m.side) for m in a.meshes})
    groups = [np.array([i for i, m in enumerate(a.meshes) if (m.kind, m.side) == key]) for key in kinds]
    # outputs per modal coordinate: mesh deflections g_k·Q_λ, then support-spring forces
    outputs = np.vstack([a.mesh_gradients @ modal.modes[:, sel], support_k[:, None] * modal.modes[support_dofs][:, sel]])
    n_out = outputs.shape[0]
    forcings = [modal_forcing(modal, ex) for ex in excitations]
    # B[l] = diag(Q_λᵀ F_l) outputsᵀ, the frequency-independent factor of Eq. (21a), for
    # every excitation side by side: one matrix product per harmonic serves all of them
    b = np.concatenate([f.modal_force[:, sel, None] * outputs.T[None, :, :] for f in forcings], axis=2)
    stiffness = np.array([f.stiffness for f in forcings])  # (cases, meshes)
    te = np.array([f.te_sign * f.te for f in forcings])  # (cases, L, meshes)
    n_cases = len(excitations)
    # the same mesh type and side of every planet, within each excitation (grouped peaks);
    # the left and right groups of one mesh type, as groups of their leads
    all_groups = [members + c * n_mesh for c in range(n_cases) for members in groups]
    lead_groups = [
        np.array([c * len(kinds) + i for i, key in enumerate(kinds) if key[0] == kind])
        for c in range(n_cases)
        for kind in sorted({key[0] for key in kinds})
    ]
    harm = np.empty((n_cases, freqs.size, n_h, n_mesh), dtype=complex)
    peak = np.empty((n_cases, freqs.size, n_mesh))
    support = np.empty((n_cases, freqs.size, n_h, support_dofs.size), dtype=complex)
    for start in range(0, freqs.size, chunk):
        part = slice(start, start + chunk)
        h = modal_receptance(w, zeta, 2 * np.pi * freqs[part], n_h)  # (F, L, modes)
        out = np.stack([h[:, l] @ b[l] for l in range(n_h)], axis=1).reshape(-1, n_h, n_cases, n_out)
        out = np.moveaxis(out, 2, 0)  # (cases, F, L, outputs)
        mesh = stiffness[:, None, None, :] * (out[..., :n_mesh] - te[:, None])  # Eq. (22)
        harm[:, part] = mesh
        side_by_side = np.moveaxis(mesh, 0, 2).reshape(-1, n_h, n_cases * n_mesh)
        peaks = grouped_waveform_peak(side_by_side, all_groups, lead_groups).reshape(-1, n_cases, n_mesh)
        peak[:, part] = np.moveaxis(peaks, 1, 0)
        support[:, part] = out[..., n_mesh:]
    return [
        ForcedResponse(
            gearset=gs,
            mesh_frequency_hz=freqs,
            mesh_names=[m.name for m in a.meshes],
            harmonics=case_harm,
            peak=case_peak,
            support_names=support_names,
            support_harmonics=case_support,
            excitation=ex,
            damping=damp,
            modes_used=int(sel.size),
        )
        for ex, case_harm, case_peak, case_support in zip(excitations, harm, peak, support, strict=True)
    ]


def output_harmonics(
    modal: ModalResult,
    outputs: np.ndarray,
    mesh_frequency_hz: np.ndarray,
    excitation: Excitation | None = None,
    damping: Damping | None = None,
    chunk: int = 4096,
) -> np.ndarray:
    """Complex amplitude of linear outputs c·q at every harmonic, shape (F, L, outputs).

    Eq. (21) projected on output rows c (shape (outputs, n_dof), real or complex, full
    coordinates): c·q_l = Σ_λ (c·Q_λ)(Q_λᵀ F_l) / (ω_λ² - l²ω_m² + j 2 l ζ_λ ω_λ ω_m), every
    mode kept. A sensor (model/sensor.py) is such an output: a node's displacement in a
    direction, or a support spring's force k_d q_d (Eq. 17g, h).
    """
    damp = damping or modal.assembly.gearset.damping
    forcing = modal_forcing(modal, excitation)
    rows = np.atleast_2d(outputs)
    freqs = np.atleast_1d(np.asarray(mesh_frequency_hz, dtype=float))
    zeta = damp.ratios(modal.omega)
    n_h = forcing.modal_force.shape[0]
    # frequency-independent factor (L, modes, outputs): (Q_λᵀ F_l)(c·Q_λ)
    factor = forcing.modal_force[:, :, None] * (rows @ modal.modes).T[None, :, :]
    out = np.empty((freqs.size, n_h, rows.shape[0]), dtype=complex)
    for start in range(0, freqs.size, chunk):
        part = slice(start, start + chunk)
        h = modal_receptance(modal.omega, zeta, 2 * np.pi * freqs[part], n_h)  # (F, L, modes)
        out[part] = np.stack([h[:, l] @ factor[l] for l in range(n_h)], axis=1)
    return out


def output_participation(
    modal: ModalResult, outputs: np.ndarray, excitation: Excitation | None = None, damping: Damping | None = None
) -> np.ndarray:
    """Amplitude of output c·q that mode λ alone gives at its resonance, (L, modes, outputs).

    |c·Q_λ| |Q_λᵀ F_l| / (2 ζ_λ ω_λ²), the output counterpart of resonant_participation:
    zero (to rounding) where the phasing cannot reach the mode or the output cannot see it.
    Rigid-body modes: 0.
    """
    damp = damping or modal.assembly.gearset.damping
    forcing = modal_forcing(modal, excitation)
    w = modal.omega
    zeta = damp.ratios(w)
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(w > 0, 1.0 / (2.0 * zeta * w**2), 0.0)
    seen = np.abs(np.atleast_2d(outputs) @ modal.modes).T  # (modes, outputs)
    return np.abs(forcing.modal_force)[:, :, None] * (seen * gain[:, None])[None, :, :]


def resonant_participation(
    modal: ModalResult, excitation: Excitation | None = None, damping: Damping | None = None
) -> np.ndarray:
    """How strongly harmonic l drives each elastic mode, shape (L, modes), newtons.

    The largest dynamic mesh force that mode λ alone produces at its own resonance
    (l ω_m = ω_λ): max_k k_k |g_k·Q_λ| |Q_λᵀ F_l| / (2 ζ_λ ω_λ²). Symmetry makes it zero
    (to rounding) for a mode the phasing cannot reach (docs/model.md, "Excited modes").
    """
    gs = modal.assembly.gearset
    damp = damping or gs.damping
    forcing = modal_forcing(modal, excitation)
    w = modal.omega
    zeta = damp.ratios(w)
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(w > 0, 1.0 / (2.0 * zeta * w**2), 0.0)
    mesh = np.abs(forcing.stiffness[:, None] * forcing.mesh_modal).max(axis=0)  # (modes,)
    return np.abs(forcing.modal_force) * (mesh * gain)[None, :]
