"""Global mass and stiffness matrices of the 18(N+3)-DOF model (Eqs. 1-17).

Coordinates (docs/model.md, "Frames and DOF ordering"):

* Global right-handed frame: x horizontal, y vertical, z along the gear-set axis from the
  left side to the right side. Positive rotations follow the right-hand rule, so a
  counter-clockwise rotation seen from +z is a positive θz.
* Planet i sits at (x, y) = r_c (cos α_pi, sin α_pi): this is the frame in which the
  carrier-planet coupling of Eq. (11) reads as printed.
* Members in order sun, ring, carrier, planet 1..N; each member has a left, middle and
  right node (Eq. 16); each node has the paper's six DOFs (y, x, z, θy, θx, θz) (Eq. 17h).
  Global DOF index = 6 * (3 * member + node) + dof.

Every stiffness contribution is an :class:`Element` (a mesh, a planet bearing, a beam
element or a support) so that modal strain energy can be split by element later; the
global K is their sum. Mesh and bearing matrices are built from the gradient vector g of
the relative displacement (δ = g·q, K_e = k g gᵀ), which is exactly the linear form that
Eqs. (4), (9) and (11) write out term by term.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parameters import Body, ConnectingStructure, GearSet

NODE_NAMES = ("left", "middle", "right")
#: positions in the paper DOF order (y, x, z, θy, θx, θz) of the x, y, z translation and
#: the x, y, z rotation components of a vector
_TRANSLATION = np.array([1, 0, 2])
_ROTATION = np.array([4, 3, 5])
_Z = np.array([0.0, 0.0, 1.0])


def member_names(n_planets: int) -> list[str]:
    return ["sun", "ring", "carrier"] + [f"planet-{i + 1}" for i in range(n_planets)]


def node_dofs(member: int, node: int) -> np.ndarray:
    """The six global DOF indices of a node (node 0 left, 1 middle, 2 right)."""
    start = 6 * (3 * member + node)
    return np.arange(start, start + 6)


def dof_labels(n_planets: int) -> list[str]:
    """Human-readable name of every global DOF, e.g. 'planet-2.left.theta_z'."""
    from .parameters import NODE_DOFS

    return [f"{m}.{n}.{d}" for m in member_names(n_planets) for n in NODE_NAMES for d in NODE_DOFS]


def to_dof_order(translation: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """A 6-vector in paper DOF order from (x, y, z) translation and rotation parts."""
    out = np.empty(6)
    out[_TRANSLATION] = translation
    out[_ROTATION] = rotation
    return out


@dataclass(frozen=True)
class Element:
    """One stiffness contribution acting on (up to) 12 global DOFs."""

    name: str
    kind: str  # "sun-planet mesh", "ring-planet mesh", "planet bearing", "beam", "support"
    dofs: np.ndarray  # (12,) global DOF indices
    stiffness: np.ndarray  # (12, 12)


@dataclass(frozen=True)
class Mesh:
    """One of the 4N gear meshes: δ = g·q is its elastic deflection along the tooth normal."""

    name: str  # "sun-planet-3-left", ...
    kind: str  # "sun-planet" or "ring-planet"
    planet: int  # 0-based planet index
    side: int  # 0 left, 1 right
    stiffness: float  # k_sp or k_rp [N/m], along the tooth normal
    gradient: np.ndarray  # (n_dof,) g, so that δ = g·q (full coordinates)
    #: sign of the transmission error in the relative displacement: p = g·q - s e
    #: (Eq. 4 has -e_spi, Eq. 9 has +e_rpi)
    te_sign: float
    #: factor from the TE as given to the TE along the tooth normal (cos β for a
    #: transverse-plane TE, 1 for a normal one; see Options.mesh_stiffness_basis)
    te_to_normal: float = 1.0


@dataclass
class Assembly:
    """Global matrices in full (18(N+3)) coordinates plus the constraint transformation."""

    gearset: GearSet
    mass: np.ndarray  # (n, n)
    stiffness: np.ndarray  # (n, n), K = K_m + K_b
    elements: list[Element]
    meshes: list[Mesh]
    #: q_full = T q_reduced: rigid left-middle-right connections and rigid (grounded) supports
    transform: np.ndarray
    labels: list[str]

    @property
    def n_dof(self) -> int:
        return self.mass.shape[0]

    @property
    def reduced_mass(self) -> np.ndarray:
        return self.transform.T @ self.mass @ self.transform

    @property
    def reduced_stiffness(self) -> np.ndarray:
        return self.transform.T @ self.stiffness @ self.transform

    @property
    def mesh_gradients(self) -> np.ndarray:
        """(4N, n) matrix G with δ = G q for every mesh."""
        return np.array([m.gradient for m in self.meshes])

    @property
    def mesh_stiffnesses(self) -> np.ndarray:
        return np.array([m.stiffness for m in self.meshes])


# --------------------------------------------------------------------------------------
# Mesh geometry: lines of action (Eqs. 1, 6) and relative mesh displacements (Eqs. 4, 9)
# --------------------------------------------------------------------------------------


def line_of_action(gs: GearSet, alpha: float, kind: str) -> np.ndarray:
    """Unit transverse line-of-action direction t (x, y, z) of a mesh at planet angle α.

    Eq. (4) projects onto (sin ψ_spi, cos ψ_spi) with ψ_spi = ±φ_sp - α_pi (Eq. 1); Eq. (9)
    onto (-sin ψ_rpi, cos ψ_rpi) with ψ_rpi = ±φ_rp + α_pi (Eq. 6). Both reduce to the tangent
    direction e_t at the planet, turned by the pressure angle towards (sun-planet) or away
    from (ring-planet) the sun for a counter-clockwise sun torque, and mirrored for clockwise.
    """
    e_c = np.array([np.cos(alpha), np.sin(alpha), 0.0])  # carrier centre -> planet
    e_t = np.array([-np.sin(alpha), np.cos(alpha), 0.0])
    s = gs.sun_torque_sign
    if kind == "sun-planet":
        phi = gs.sun_planet_pressure_angle
        return np.cos(phi) * e_t + s * np.sin(phi) * e_c  # Eq. (1)
    phi = gs.ring_planet_pressure_angle
    return np.cos(phi) * e_t - s * np.sin(phi) * e_c  # Eq. (6)


def mesh_normal_and_arms(gs: GearSet, alpha: float, kind: str, side: int):
    """Tooth normal n and the lever arms from the gear and planet nodes to the contact.

    Returns (n, arm_gear, arm_planet, k_factor): n is the unit normal along which δ is
    measured (gear minus planet), arms are in-plane vectors from each body's node to its
    contact point. The axial component of n carries the helix hand: on a side where the sun
    is right-handed, n_sp = cos β t - sin β z (Eq. 4) and n_rp = cos β t + sin β z (Eq. 9).
    """
    opts = gs.options
    t = line_of_action(gs, alpha, kind)
    beta = gs.base_helix_angle if opts.line_of_action_helix == "base" else gs.helix_angle
    sun_hand = gs.sun_left_hand if side == 0 else -gs.sun_left_hand
    e_c = np.array([np.cos(alpha), np.sin(alpha), 0.0])
    tangent_dir = _cross(t, _Z)  # unit, from a gear centre to its base-circle tangent point
    if kind == "sun-planet":
        n = np.cos(beta) * t - sun_hand * np.sin(beta) * _Z
        phi, r_gear = gs.sun_planet_pressure_angle, gs.sun_base_radius
        if opts.mesh_contact == "base_circle":
            arm_gear = r_gear * tangent_dir
            arm_planet = -gs.planet_base_radius * tangent_dir
        else:
            pitch = r_gear / np.cos(phi) * e_c  # operating pitch point, from the sun centre
            arm_gear, arm_planet = pitch, pitch - gs.carrier_pin_radius * e_c
    else:
        n = np.cos(beta) * t + sun_hand * np.sin(beta) * _Z
        phi, r_gear = gs.ring_planet_pressure_angle, gs.ring_base_radius
        if opts.mesh_contact == "base_circle":
            arm_gear = r_gear * tangent_dir
            arm_planet = gs.planet_base_radius * tangent_dir
        else:
            pitch = r_gear / np.cos(phi) * e_c
            arm_gear, arm_planet = pitch, pitch - gs.carrier_pin_radius * e_c
    k_factor = 1.0
    if opts.mesh_stiffness_basis == "transverse":
        # k_t = F_t / δ_t with F_n = F_t / cos β and δ_n = δ_t cos β: k_n = k_t / cos²β
        k_factor = 1.0 / np.cos(beta) ** 2
    return n, arm_gear, arm_planet, k_factor


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors: np.cross's products and differences in its order (the same bits),
    without its wrapper, which was ~15 ms of every model build (96 calls; `gear-dynamics modes`)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def relative_displacement_gradient(n, arm_a, arm_b) -> np.ndarray:
    """12-vector g with δ = n·(u_a + θ_a × r_a) - n·(u_b + θ_b × r_b) = g·[q_a, q_b].

    This is Eqs. (4) and (9) in vector form: n·(θ × r) = θ·(r × n).
    """
    return np.concatenate([to_dof_order(n, _cross(arm_a, n)), to_dof_order(-n, -_cross(arm_b, n))])


# --------------------------------------------------------------------------------------
# Carrier-planet bearing (Eqs. 11-14)
# --------------------------------------------------------------------------------------


def planet_bearing_stiffness(gs: GearSet, alpha: float) -> np.ndarray:
    """12x12 stiffness on [carrier side node, planet side node] (Eq. 14).

    Bearing deflections (Eq. 11): translation of the carrier point at the pin,
    u_c + θ_c × (r_c e_c), minus the planet centre translation, along radial, tangential and
    axial directions; and θ_c - θ_p about the two in-plane axes. The planet spins freely
    (M_z = 0).
    """
    b = gs.planet_bearing
    e_c = np.array([np.cos(alpha), np.sin(alpha), 0.0])
    e_t = np.array([-np.sin(alpha), np.cos(alpha), 0.0])
    pin = gs.carrier_pin_radius * e_c
    zero = np.zeros(3)
    k = np.zeros((12, 12))
    for direction, stiffness in ((e_c, b.radial), (e_t, b.tangential), (_Z, b.axial)):
        g = relative_displacement_gradient(direction, pin, zero)
        k += stiffness * np.outer(g, g)
    for axis in (e_c, e_t):  # tilting about the two in-plane axes
        g = np.concatenate([to_dof_order(zero, axis), to_dof_order(zero, -axis)])
        k += b.tilt * np.outer(g, g)
    return k


# --------------------------------------------------------------------------------------
# Connecting structures: 3D beam elements (Eqs. 15-16)
# --------------------------------------------------------------------------------------


def shear_coefficient(outer: float, inner: float, poisson: float) -> float:
    """Cowper's shear coefficient of a hollow circular section."""
    m2 = (inner / outer) ** 2
    return 6 * (1 + poisson) * (1 + m2) ** 2 / ((7 + 6 * poisson) * (1 + m2) ** 2 + (20 + 12 * poisson) * m2)


#: model.beam_theory -> (shear flexibility, rotary inertia in the bending mass)
BEAM_THEORIES = {"euler-bernoulli": (False, False), "rayleigh": (False, True), "timoshenko": (True, True)}


def beam_element(section: ConnectingStructure, length: float, timoshenko: bool, rotary_inertia: bool = True):
    """Stiffness and consistent mass (12x12) of a straight hollow beam along z (Eqs. 15-16).

    DOFs per end: (y, x, z, θy, θx, θz). Axial and torsional: linear shape functions.
    Bending in the x-z plane uses (x, θy) with θy = dx/dz; in the y-z plane (y, -θx) since
    a positive θx turns +z towards -y. Timoshenko shear flexibility through
    Φ = 12EI / (κ G A ℓ²) (Φ = 0: no shear flexibility); the bending mass is the
    translational ρA part plus, with ``rotary_inertia``, the rotary ρI part (Przemieniecki).
    Φ = 0 without rotary inertia is the classic Euler-Bernoulli beam, Φ = 0 with it a
    Rayleigh beam, Φ > 0 with it a Timoshenko beam (BEAM_THEORIES).
    """
    mat = section.material
    E, G, rho = mat.youngs_modulus, mat.shear_modulus, mat.density
    A, I, L = section.area, section.second_moment, length
    J = 2.0 * I  # polar second moment of a circular section
    phi = 0.0
    if timoshenko:
        nu = E / (2.0 * G) - 1.0
        kappa = shear_coefficient(section.outer_diameter, section.inner_diameter, nu)
        phi = 12.0 * E * I / (kappa * G * A * L**2)

    kb = (
        E
        * I
        / ((1 + phi) * L**3)
        * np.array(
            [
                [12, 6 * L, -12, 6 * L],
                [6 * L, (4 + phi) * L**2, -6 * L, (2 - phi) * L**2],
                [-12, -6 * L, 12, -6 * L],
                [6 * L, (2 - phi) * L**2, -6 * L, (4 + phi) * L**2],
            ]
        )
    )
    c = 1.0 / (1 + phi) ** 2
    m1 = 13 / 35 + 7 * phi / 10 + phi**2 / 3
    m2 = (11 / 210 + 11 * phi / 120 + phi**2 / 24) * L
    m3 = 9 / 70 + 3 * phi / 10 + phi**2 / 6
    m4 = -(13 / 420 + 3 * phi / 40 + phi**2 / 24) * L
    m5 = (1 / 105 + phi / 60 + phi**2 / 120) * L**2
    m6 = -(1 / 140 + phi / 60 + phi**2 / 120) * L**2
    mt = rho * A * L * c * np.array([[m1, m2, m3, m4], [m2, m5, -m4, m6], [m3, -m4, m1, -m2], [m4, m6, -m2, m5]])
    r1 = 6 / 5
    r2 = (1 / 10 - phi / 2) * L
    r3 = (2 / 15 + phi / 6 + phi**2 / 3) * L**2
    r4 = (-1 / 30 - phi / 6 + phi**2 / 6) * L**2
    mr = rho * I / L * c * np.array([[r1, r2, -r1, r2], [r2, r3, -r2, r4], [-r1, -r2, r1, -r2], [r2, r4, -r2, r3]])
    mb = mt + mr if rotary_inertia else mt

    k = np.zeros((12, 12))
    m = np.zeros((12, 12))
    # bending x-z plane: (x, θy) at both ends
    xz = np.array([1, 3, 7, 9])
    k[np.ix_(xz, xz)] += kb
    m[np.ix_(xz, xz)] += mb
    # bending y-z plane: (y, -θx)
    yz = np.array([0, 4, 6, 10])
    sign = np.diag([1.0, -1.0, 1.0, -1.0])
    k[np.ix_(yz, yz)] += sign @ kb @ sign
    m[np.ix_(yz, yz)] += sign @ mb @ sign
    bar = np.array([[1.0, -1.0], [-1.0, 1.0]])
    bar_mass = np.array([[2.0, 1.0], [1.0, 2.0]]) / 6.0
    ax = np.array([2, 8])
    k[np.ix_(ax, ax)] += E * A / L * bar
    m[np.ix_(ax, ax)] += rho * A * L * bar_mass
    tz = np.array([5, 11])
    k[np.ix_(tz, tz)] += G * J / L * bar
    m[np.ix_(tz, tz)] += rho * J * L * bar_mass
    if not section.distributed_mass:
        m[:] = 0.0
    return k, m


def rigid_offset_rows(half_length: float, node: int) -> np.ndarray:
    """6x6 map from the middle node's DOFs to a rigidly attached side node's DOFs.

    A side node at z = ∓h moves by u_M + θ_M × (z e_z): x = x_M + z θy, y = y_M - z θx.
    """
    z = -half_length if node == 0 else half_length
    rows = np.eye(6)
    rows[1, 3] = z  # x <- θy
    rows[0, 4] = -z  # y <- θx
    return rows


# --------------------------------------------------------------------------------------
# Global assembly (Eq. 17)
# --------------------------------------------------------------------------------------


def _bodies_in_order(gs: GearSet) -> list[Body]:
    return [gs.bodies["sun"], gs.bodies["ring"], gs.bodies["carrier"]] + [gs.planet] * gs.n_planets


def assemble(gs: GearSet) -> Assembly:
    """Build M, K = K_m + K_b and the constraint transformation for a gear set (Eq. 17a)."""
    # Long on purpose: the paper's elements in the order of Eqs. (1)-(17), one block each; split, the order would be lost.
    n_planets = gs.n_planets
    n = gs.dof
    mass = np.zeros((n, n))
    elements: list[Element] = []
    meshes: list[Mesh] = []
    timoshenko, rotary_inertia = BEAM_THEORIES[gs.options.beam_theory]

    # Bodies: lumped side/middle inertias and the two beam elements of each (Eqs. 15-16)
    for member, body in enumerate(_bodies_in_order(gs)):
        name = member_names(n_planets)[member]
        for node, inertia in enumerate((body.side, body.middle, body.side)):
            idx = node_dofs(member, node)
            mass[idx, idx] += inertia.diagonal()
        if body.connection.rigid:
            continue  # no beam: the loader lumped the connecting structure's mass at the middle node
        for element, (a, b) in enumerate(((0, 1), (1, 2))):
            k_e, m_e = beam_element(body.connection, body.half_length, timoshenko, rotary_inertia)
            dofs = np.concatenate([node_dofs(member, a), node_dofs(member, b)])
            mass[np.ix_(dofs, dofs)] += m_e
            side = "left" if element == 0 else "right"
            elements.append(Element(f"beam-{name}-{side}", "beam", dofs, k_e))

    # Meshes (Eqs. 2-10) and planet bearings (Eqs. 11-14), per side
    for i, alpha in enumerate(gs.planet_angles):
        planet = 3 + i
        for side in (0, 1):
            node = 0 if side == 0 else 2
            side_name = "left" if side == 0 else "right"
            planet_dofs = node_dofs(planet, node)
            for kind, member, k_table, te_sign in (
                ("sun-planet", 0, gs.sun_planet_mesh_stiffness, 1.0),
                ("ring-planet", 1, gs.ring_planet_mesh_stiffness, -1.0),
            ):
                nvec, arm_gear, arm_planet, k_factor = mesh_normal_and_arms(gs, alpha, kind, side)
                g12 = relative_displacement_gradient(nvec, arm_gear, arm_planet)
                dofs = np.concatenate([node_dofs(member, node), planet_dofs])
                k = float(k_table[side, i]) * k_factor
                mesh_name = f"{kind}-{i + 1}-{side_name}"
                elements.append(Element(mesh_name, f"{kind} mesh", dofs, k * np.outer(g12, g12)))
                g = np.zeros(n)
                g[dofs] = g12
                te_to_normal = np.sqrt(1.0 / k_factor)  # cos β for transverse-plane data
                meshes.append(Mesh(mesh_name, kind, i, side, k, g, te_sign, te_to_normal))
            dofs = np.concatenate([node_dofs(2, node), planet_dofs])
            elements.append(
                Element(
                    f"bearing-planet-{i + 1}-{side_name}",
                    "planet bearing",
                    dofs,
                    planet_bearing_stiffness(gs, alpha),
                )
            )

    # Supports on the middle nodes (Eq. 17g, h); rigid (infinite) entries become constraints
    grounded: list[int] = []
    for member, name in enumerate(("sun", "ring", "carrier")):
        values = np.asarray(gs.supports[name], dtype=float)
        idx = node_dofs(member, 1)
        finite = np.where(np.isfinite(values), values, 0.0)
        grounded.extend(idx[~np.isfinite(values)].tolist())
        dofs = np.concatenate([idx, idx])
        k = np.zeros((12, 12))
        k[:6, :6] = np.diag(finite)
        elements.append(Element(f"support-{name}", "support", dofs, k))

    stiffness = np.zeros((n, n))
    for e in elements:  # np.add.at: a support element lists its node twice
        np.add.at(stiffness, np.ix_(e.dofs, e.dofs), e.stiffness)

    transform = constraint_transform(gs, grounded)
    return Assembly(gs, mass, stiffness, elements, meshes, transform, dof_labels(n_planets))


def constraint_transform(gs: GearSet, grounded: list[int]) -> np.ndarray:
    """T with q_full = T q_reduced for rigid connections and grounded DOFs."""
    n = gs.dof
    t = np.eye(n)
    slave: list[int] = []
    for member, body in enumerate(_bodies_in_order(gs)):
        if not body.connection.rigid:
            continue
        middle = node_dofs(member, 1)
        for node in (0, 2):
            idx = node_dofs(member, node)
            t[idx, :] = 0.0
            t[np.ix_(idx, middle)] = rigid_offset_rows(body.half_length, node)
            slave.extend(idx.tolist())
    drop = set(slave) | set(grounded)
    keep = [j for j in range(n) if j not in drop]
    return t[:, keep]
