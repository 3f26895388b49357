"""Free vibration: the generalised eigenproblem K Q = ω² M Q and the mode classification.

Section 2.4 of the paper: natural frequencies ω_λ and mass-normalised modes Q_λ of the
undamped system. Rigid-body modes are reported apart; repeated frequencies are grouped;
each mode is classified the way Table 3 does, plus left/right symmetry, dominant motion and
the modal strain-energy share of every element (docs/model.md, "Mode classification").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .assembly import Assembly, node_dofs
from .blas import one_blas_thread

#: a mode is rigid when ω² < RIGID_TOLERANCE * ω²_max (numerical noise is ~1e-16 ω²_max)
RIGID_TOLERANCE = 1e-12
#: frequencies within this relative distance are one repeated group (eigenvalues of a
#: symmetric pair agree to ~1e-11 here; accidental near-coincidences are ~1e-7 apart)
REPEAT_TOLERANCE = 1e-8


@dataclass
class ModeGroup:
    """One natural frequency with its multiplicity and classification."""

    number: int  # paper-style mode number: groups counted from 1, ascending
    first_mode: int  # index into ModalResult.frequencies_hz of its first mode
    frequency_hz: float
    multiplicity: int
    type: str  # "in-phase" | "sequentially-phased" | "counter-phased" | "planet"
    wavenumber: int  # planet phase index k (0, 1, ..., N//2) of the dominant pattern
    wavenumbers: tuple  # every k with at least 10 % of the group's planet-pattern power
    sides: str  # "unison" | "opposite" | "mixed"
    dominant_motion: str  # "torsional" | "transverse" | "axial" | "tilting"
    motion_shares: dict = field(default_factory=dict)  # kinetic-energy share per motion
    member_shares: dict = field(default_factory=dict)  # kinetic-energy share per member
    energy_shares: dict = field(default_factory=dict)  # strain-energy share per element group
    element_shares: dict = field(default_factory=dict)  # strain-energy share of every element

    def as_dict(self) -> dict:
        return {
            "number": self.number,
            "frequency_hz": self.frequency_hz,
            "multiplicity": self.multiplicity,
            "type": self.type,
            "wavenumber": self.wavenumber,
            "wavenumbers": list(self.wavenumbers),
            "sides": self.sides,
            "dominant_motion": self.dominant_motion,
            "motion_shares": self.motion_shares,
            "member_shares": self.member_shares,
            "strain_energy_shares": self.energy_shares,
            "element_strain_energy_shares": self.element_shares,
        }


@dataclass
class ModalResult:
    """Natural frequencies and mass-normalised modes of a gear set."""

    assembly: Assembly
    omega: np.ndarray  # rad/s, all modes ascending, rigid-body modes set to exactly 0
    modes: np.ndarray  # (n_dof_full, n_modes) mass-normalised, full coordinates
    rigid: np.ndarray  # bool per mode
    groups: list[ModeGroup]
    element_energy: np.ndarray  # (n_elements, n_modes) strain-energy share per element

    @property
    def frequencies_hz(self) -> np.ndarray:
        return self.omega / (2 * np.pi)

    @property
    def rigid_body_modes(self) -> int:
        return int(self.rigid.sum())

    def group_of_mode(self) -> np.ndarray:
        """Index into ``groups`` of every mode (-1 for rigid-body modes)."""
        out = -np.ones(len(self.omega), dtype=int)
        for gi, g in enumerate(self.groups):
            out[g.first_mode : g.first_mode + g.multiplicity] = gi
        return out

    def as_dict(self) -> dict:
        gs = self.assembly.gearset
        return {
            "gearset": gs.name,
            "gearset_sha256": gs.sha256,
            "dof": gs.dof,
            "independent_dof": int(self.assembly.transform.shape[1]),
            "rigid_body_modes": self.rigid_body_modes,
            "elastic_modes": [g.as_dict() for g in self.groups],
        }

    def save(self, path) -> None:
        """Write the mode table as JSON (``.json``) or CSV (any other suffix)."""
        path = str(path)
        if path.endswith(".json"):
            import json  # here: the model imports nothing it does not compute with (start-up)

            with open(path, "w", encoding="utf-8") as f:
                json.dump(self.as_dict(), f, indent=2)
            return
        with open(path, "w", encoding="utf-8") as f:
            f.write("number,frequency_hz,multiplicity,type,sides,dominant_motion\n")
            for g in self.groups:
                f.write(f"{g.number},{g.frequency_hz:.6f},{g.multiplicity},{g.type},{g.sides},{g.dominant_motion}\n")

    def plot(self, ax=None):
        from ..viz.plotting import plot_modes

        return plot_modes(self, ax=ax)

    def table(self) -> str:
        """The mode table as readable text (Table 3 layout plus the extra columns)."""
        gs = self.assembly.gearset
        lines = [
            f"{gs.name}: {gs.dof} DOF ({self.assembly.transform.shape[1]} independent), "
            f"{self.rigid_body_modes} rigid-body mode(s)",
            f"{'mode':>4} {'freq [Hz]':>10} {'mult':>4}  {'type':<20}{'k':>2}  {'sides':<9}{'dominant':<11} top strain energy",
        ]
        for g in self.groups:
            top = sorted(g.energy_shares.items(), key=lambda kv: -kv[1])[:2]
            energy = ", ".join(f"{k} {100 * v:.0f}%" for k, v in top)
            lines.append(
                f"{g.number:>4} {g.frequency_hz:>10.1f} {g.multiplicity:>4}  {g.type:<20}"
                f"{g.wavenumber:>2}  {g.sides:<9}{g.dominant_motion:<11} {energy}"
            )
        return "\n".join(lines)


def solve_modes(assembly: Assembly) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigen-solution in reduced coordinates; returns ω (rad/s), full modes and rigid mask."""
    t = assembly.transform
    k = assembly.reduced_stiffness
    m = assembly.reduced_mass
    k = 0.5 * (k + k.T)
    m = 0.5 * (m + m.T)
    lam, q = generalized_eigh(k, m)
    lam_max = max(float(lam[-1]), 1e-300)
    rigid = lam < RIGID_TOLERANCE * lam_max
    omega = np.sqrt(np.clip(lam, 0.0, None))
    omega[rigid] = 0.0
    return omega, t @ q, rigid


def generalized_eigh(k: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and M-orthonormal vectors of K q = λ M q, K symmetric, M positive definite.

    Cholesky reduction, M = L Lᵀ, A = L⁻¹ K L⁻ᵀ, A y = λ y, q = L⁻ᵀ y: the algorithm of
    LAPACK's sygvd (scipy.linalg.eigh(k, m)), here in numpy so that the model needs no
    scipy.linalg, whose import is 0.3-0.7 s of `gear-dynamics modes` with scipy >= 1.15
    (docs/performance.md, "Start-up"). Same cost (~6 ms at 108 DOF), eigenvalues equal to
    ~1e-15 of the largest; within a repeated frequency any orthonormal basis is as valid."""
    try:
        lower = np.linalg.cholesky(m)
    except np.linalg.LinAlgError:
        raise ValueError(
            "mass matrix: not positive definite (a node without mass or inertia in a free direction; "
            "give every node a mass and inertia, or hold that direction rigid)"
        ) from None
    with one_blas_thread():  # the same modes whatever the caller's BLAS threads (blas.one_blas_thread)
        inverse = np.linalg.inv(lower)
        a = inverse @ k @ inverse.T
        lam, y = np.linalg.eigh(0.5 * (a + a.T))
        return lam, inverse.T @ y


def run_modal(assembly: Assembly) -> ModalResult:
    omega, modes, rigid = solve_modes(assembly)
    energy = element_strain_energy(assembly, modes)
    groups = classify(assembly, omega, modes, rigid, energy)
    return ModalResult(assembly, omega, modes, rigid, groups, energy)


# --------------------------------------------------------------------------------------
# Classification
# --------------------------------------------------------------------------------------


def element_strain_energy(assembly: Assembly, modes: np.ndarray) -> np.ndarray:
    """Share of each element in the modal strain energy, (n_elements, n_modes)."""
    dofs = np.array([e.dofs for e in assembly.elements])  # (E, 12)
    k = np.array([e.stiffness for e in assembly.elements])  # (E, 12, 12)
    qe = modes[dofs]  # (E, 12, modes)
    u = 0.5 * np.einsum("eim,eij,ejm->em", qe, k, qe)
    total = u.sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(total > 0, u / total, 0.0)


def _energy_group(name: str) -> str:
    """Element name -> the group reported in the tables, e.g. 'sun-planet meshes'."""
    if name.startswith("sun-planet"):
        return "sun-planet meshes"
    if name.startswith("ring-planet"):
        return "ring-planet meshes"
    if name.startswith("bearing"):
        return "planet bearings"
    if name.startswith("support-"):
        return f"{name.split('-')[1]} support"
    member = name.split("-")[1]
    return "planet beams" if member == "planet" else f"{member} beam"


def _local_planet_motion(assembly: Assembly, modes: np.ndarray) -> np.ndarray:
    """Planet DOFs in each planet's own radial/tangential frame, (N, 18, n_modes)."""
    gs = assembly.gearset
    out = []
    for i, a in enumerate(gs.planet_angles):
        c, s = np.cos(a), np.sin(a)
        # (y, x) -> (radial, tangential): radial = x c + y s, tangential = -x s + y c
        rot = np.eye(6)
        rot[0:2, 0:2] = [[s, c], [c, -s]]  # rows: radial, tangential from (y, x)
        rot[3:5, 3:5] = [[s, c], [c, -s]]  # same for (θy, θx)
        blocks = [rot @ modes[node_dofs(3 + i, node)] for node in range(3)]
        out.append(np.vstack(blocks))
    return np.array(out)


def planet_wavenumber_power(assembly: Assembly, modes: np.ndarray) -> np.ndarray:
    """Share of each planet phase index k = 0..N//2 in every mode, shape (K, modes).

    The planets' local motion w_i is transformed over the planets with their actual
    angles, W_k = Σ_i w_i exp(-j k α_i): in-phase modes live at k = 0, sequentially phased
    (translational/rocking) modes at k = 1 (equal spacing: degenerate pairs), planet modes
    at 2 <= k <= N-2. The central members' motion counts too: their in-plane translation
    and tilt belong to k = 1, rotation and axial motion to k = 0.
    """
    gs = assembly.gearset
    n = gs.n_planets
    m = assembly.mass
    w = _local_planet_motion(assembly, modes)  # (N, 18, modes)
    ks = np.arange(n // 2 + 1)
    phase = np.exp(-1j * np.outer(ks, gs.planet_angles))  # (K, N)
    wk = np.einsum("kn,nfm->kfm", phase, w)
    # a real pattern's k and N-k components are conjugate: count both, except k = 0, N/2
    self_conjugate = (ks == 0) | (2 * ks == n)
    power = (np.abs(wk) ** 2).sum(axis=1) * np.where(self_conjugate, 1.0, 2.0)[:, None]  # (K, modes)
    # central members, weighted by their inertia so that units are comparable
    central = np.zeros((2, modes.shape[1]))
    diag = np.diag(m)
    planet_mass = np.mean(diag[node_dofs(3, 0)[:3]]) if n else 1.0
    for member in range(3):
        for node in range(3):
            idx = node_dofs(member, node)
            scale = diag[idx] / max(planet_mass, 1e-30)
            e = scale[:, None] * modes[idx] ** 2
            central[0] += e[[2, 5]].sum(axis=0)  # z, θz  -> k = 0
            central[1] += e[[0, 1, 3, 4]].sum(axis=0)  # y, x, θy, θx -> k = 1
    power = power / max(n, 1)
    power[0] += central[0]
    if len(ks) > 1:
        power[1] += central[1]
    return power / power.sum(axis=0)


def mirror_matrix(assembly: Assembly) -> np.ndarray:
    """Left-right mirror S (z -> -z): swaps left and right nodes, flips z, θx, θy.

    A double-helical set whose two sides are identical but of opposite hand maps onto
    itself under S, so each mode is symmetric (left and right in unison) or antisymmetric
    (equal and opposite), Eqs. (23)-(24).
    """
    n = assembly.n_dof
    s = np.zeros((n, n))
    flip = np.array([1.0, 1.0, -1.0, -1.0, -1.0, 1.0])
    for member in range(n // 18):
        for node, image in ((0, 2), (1, 1), (2, 0)):
            a, b = node_dofs(member, node), node_dofs(member, image)
            s[np.ix_(b, a)] = np.diag(flip)
    return s


def side_symmetry(assembly: Assembly, modes: np.ndarray) -> np.ndarray:
    """+1 for left/right in unison, -1 for opposite, in between for mixed, per mode.

    Measured with the mass inner product: <Q, S Q>_M / <Q, Q>_M.
    """
    s = mirror_matrix(assembly)
    mq = assembly.mass @ modes
    return np.einsum("im,im->m", mq, s @ modes) / np.einsum("im,im->m", mq, modes)


MOTIONS = ("transverse", "axial", "tilting", "torsional")


def motion_shares(assembly: Assembly, modes: np.ndarray) -> np.ndarray:
    """Kinetic-energy share of (transverse, axial, tilting, torsional) DOFs, (4, modes)."""
    n = assembly.n_dof
    dof_type = np.arange(n) % 6  # y, x, z, θy, θx, θz
    groups = [np.isin(dof_type, [0, 1]), dof_type == 2, np.isin(dof_type, [3, 4]), dof_type == 5]
    mq = assembly.mass @ modes
    shares = np.array([np.einsum("im,im->m", modes[g], mq[g]) for g in groups])
    return shares / shares.sum(axis=0)


def member_shares(assembly: Assembly, modes: np.ndarray) -> dict:
    n_members = assembly.n_dof // 18
    mq = assembly.mass @ modes
    out = {}
    for member in range(n_members):
        idx = np.arange(18 * member, 18 * member + 18)
        name = ["sun", "ring", "carrier"][member] if member < 3 else "planets"
        out[name] = out.get(name, 0) + np.einsum("im,im->m", modes[idx], mq[idx])
    return out


def planet_motion_shares(assembly: Assembly, modes: np.ndarray) -> np.ndarray:
    """Kinetic-energy shares (planets total, planets in-plane, planets out-of-plane), (3, modes)."""
    n = assembly.n_dof
    mq = assembly.mass @ modes
    total = np.einsum("im,im->m", modes, mq)
    planet = np.arange(n) >= 54
    dof_type = np.arange(n) % 6
    in_plane = planet & np.isin(dof_type, [0, 1, 5])
    out_of_plane = planet & np.isin(dof_type, [2, 3, 4])
    return np.array([np.einsum("im,im->m", modes[m], mq[m]) / total for m in (planet, in_plane, out_of_plane)])


def _mode_type(k: int, planet_motion: np.ndarray) -> str:
    """Table 3 mode type from the planet wavenumber k and where the kinetic energy is.

    k = 0: in-phase (all planets alike). k = 1: sequentially phased, or counter-phased
    when the planets carry most of the energy and move mainly axially/tilting, so that
    diametrically opposite planets move in opposite axial directions. 2 <= k <= N-2:
    planet mode (central members at rest). docs/model.md, "Mode classification".
    """
    if k == 0:
        return "in-phase"
    if k == 1:
        planets, in_plane, out_of_plane = planet_motion
        return "counter-phased" if planets > 0.5 and out_of_plane > in_plane else "sequentially-phased"
    return "planet"


def classify(assembly, omega, modes, rigid, energy) -> list[ModeGroup]:
    # Long on purpose: the mode-type rules in one place, in the order they are tested.
    elastic = np.flatnonzero(~rigid)
    k_power = planet_wavenumber_power(assembly, modes)
    symmetry = side_symmetry(assembly, modes)
    motions = motion_shares(assembly, modes)
    members = member_shares(assembly, modes)
    planet_motion = planet_motion_shares(assembly, modes)
    names = [e.name for e in assembly.elements]
    group_names = sorted({_energy_group(x) for x in names})
    group_index = np.array([group_names.index(_energy_group(x)) for x in names])
    group_energy = np.zeros((len(group_names), modes.shape[1]))
    np.add.at(group_energy, group_index, energy)

    # repeated frequencies: runs of elastic modes within REPEAT_TOLERANCE of the run's first
    starts = []
    i = 0
    while i < len(elastic):
        starts.append(i)
        j = i + 1
        while j < len(elastic) and omega[elastic[j]] - omega[elastic[i]] <= REPEAT_TOLERANCE * omega[elastic[i]]:
            j += 1
        i = j
    if not starts:
        return []
    counts = np.diff(starts + [len(elastic)])

    def group_mean(values: np.ndarray) -> np.ndarray:
        """Mean over each group's modes, (..., modes) -> (..., groups), in one reduction."""
        return np.add.reduceat(values[..., elastic], starts, axis=-1) / counts

    power = group_mean(k_power)  # (K, groups)
    sym = group_mean(symmetry)
    motion = group_mean(motions)
    planet = group_mean(planet_motion)
    member_mean = {m: group_mean(v).tolist() for m, v in members.items()}
    group_energy_mean = group_mean(group_energy).T.tolist()  # (groups, energy groups)
    element_mean = group_mean(energy).T.tolist()  # (groups, elements)
    frequency_hz = group_mean(omega) / (2 * np.pi)

    groups: list[ModeGroup] = []
    for g, (first, count) in enumerate(zip(starts, counts, strict=True)):
        k = int(np.argmax(power[:, g]))
        present = tuple(int(x) for x in np.flatnonzero(power[:, g] >= 0.1))
        sides = "unison" if sym[g] > 0.9 else "opposite" if sym[g] < -0.9 else "mixed"
        mode_type = _mode_type(k, planet[:, g])
        if count > (2 if k == 1 else 1):
            # more modes than the symmetry of k explains: planets vibrating on their own,
            # every phase pattern at one frequency (Lin & Parker's planet modes, N-3 of
            # them for 2 <= k <= N-2, or all N when the central members do not take part)
            mode_type = "planet"
        groups.append(
            ModeGroup(
                number=g + 1,
                first_mode=int(elastic[first]),
                frequency_hz=float(frequency_hz[g]),
                multiplicity=int(count),
                type=mode_type,
                wavenumber=k,
                wavenumbers=present,
                sides=sides,
                dominant_motion=MOTIONS[int(np.argmax(motion[:, g]))],
                motion_shares=dict(zip(MOTIONS, motion[:, g].tolist(), strict=True)),
                member_shares={m: v[g] for m, v in member_mean.items()},
                energy_shares=dict(zip(group_names, group_energy_mean[g], strict=True)),
                element_shares=dict(zip(names, element_mean[g], strict=True)),
            )
        )
    return groups
