"""Resolved gear-set parameters: the in-memory object the model is built from.

Everything here is SI (m, kg, s, rad, N/m, N*m/rad) and fully resolved: defaults derived
from geometry have already been filled in by :mod:`gear_dynamics_ros.model.gearset_file`, which reads
and validates the YAML file. The model core never sees a unit string or a missing value.

Naming follows the paper (Sondkar & Kahraman, MMT 70, 2013) where it has a name for the
quantity, spelled out in words.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

MEMBERS = ("sun", "ring", "carrier")
#: paper DOF order of every node (Eq. 17h): three translations, three rotations
NODE_DOFS = ("y", "x", "z", "theta_y", "theta_x", "theta_z")
SIDES = ("left", "right")


@dataclass(frozen=True)
class Material:
    youngs_modulus: float  # Pa
    shear_modulus: float  # Pa
    density: float  # kg/m^3


@dataclass(frozen=True)
class ConnectingStructure:
    """The hollow beam joining the left and right halves of a member (Fig. 5).

    It spans mid-face of the left side to mid-face of the right side and is split into two
    finite beam elements at the middle node (Eqs. 15-16). ``rigid`` replaces the beam by a
    rigid connection (the three nodes move as one body).
    """

    outer_diameter: float  # m (D_g for sun and planets, D_o for the ring)
    inner_diameter: float  # m (D_b for sun and planets, D_g for the ring)
    length: float  # m, mid-face to mid-face
    material: Material
    rigid: bool = False
    #: include the connecting structure's own distributed mass (consistent mass matrix)
    distributed_mass: bool = True

    @property
    def area(self) -> float:
        return np.pi / 4.0 * (self.outer_diameter**2 - self.inner_diameter**2)

    @property
    def second_moment(self) -> float:
        """Area second moment about a diametral axis [m^4]."""
        return np.pi / 64.0 * (self.outer_diameter**4 - self.inner_diameter**4)

    @property
    def mass(self) -> float:
        return self.material.density * self.area * self.length


@dataclass(frozen=True)
class NodeInertia:
    """Lumped mass and inertia of one node, in the node's own principal axes."""

    mass: float  # kg
    diametral_inertia: float  # kg m^2 (I, about x and y)
    polar_inertia: float  # kg m^2 (J, about z)

    def diagonal(self) -> np.ndarray:
        """Diagonal of the 6x6 node mass matrix in paper DOF order (y, x, z, θy, θx, θz)."""
        m, i, j = self.mass, self.diametral_inertia, self.polar_inertia
        return np.array([m, m, m, i, i, j])


@dataclass(frozen=True)
class Body:
    """One member (sun, ring, carrier, or a planet) as left, middle and right nodes."""

    name: str
    side: NodeInertia  # lumped at each of the left and right nodes
    middle: NodeInertia  # lumped at the middle node (zero when the beam carries it)
    connection: ConnectingStructure
    total_mass: float  # kg, for reporting and checks

    @property
    def half_length(self) -> float:
        """Axial distance from the middle node to each side node [m]."""
        return self.connection.length / 2.0


@dataclass(frozen=True)
class PlanetBearing:
    """Carrier-planet bearing of one side (Eq. 11), in the planet's local frame.

    The paper writes it as Diag(k_y, k_x, k_z, k_θy, k_θx, 0) in the global frame; with a
    radial/tangential split it stays correct when a planet is not on an axis, and it reduces
    to the paper's form when radial = tangential.
    """

    radial: float  # N/m
    tangential: float  # N/m
    axial: float  # N/m
    tilt: float  # N*m/rad, about both in-plane axes


@dataclass(frozen=True)
class Harmonic:
    amplitude: float  # m (ê_l)
    phase: float  # rad (σ_l)


@dataclass(frozen=True)
class Excitation:
    """Transmission-error excitation (Eqs. 18-19), Table 2."""

    sun_planet: tuple[Harmonic, ...]
    ring_planet: tuple[Harmonic, ...]
    ring_to_sun_phase: float  # γ_rs [rad]
    stagger: float  # γ_stg [rad], right side relative to left side

    @property
    def harmonics(self) -> int:
        return len(self.sun_planet)


@dataclass(frozen=True)
class Damping:
    """Constant modal damping (ζ) or proportional damping C = εK + ηM (Eq. 21c)."""

    model: str  # "modal" or "proportional"
    modal_ratio: float = 0.0  # ζ [-]
    stiffness_coefficient: float = 0.0  # ε [s]
    mass_coefficient: float = 0.0  # η [1/s]

    def ratios(self, natural_frequencies_rad_s: np.ndarray) -> np.ndarray:
        """Modal damping ratio ζ_λ of each mode (zero for rigid-body modes)."""
        w = np.asarray(natural_frequencies_rad_s, dtype=float)
        if self.model == "modal":
            return np.where(w > 0.0, self.modal_ratio, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            zeta = (self.mass_coefficient + self.stiffness_coefficient * w**2) / (2.0 * w)
        return np.where(w > 0.0, zeta, 0.0)


@dataclass(frozen=True)
class Options:
    """Modelling choices where the paper is ambiguous (docs/model.md, 'Interpretation')."""

    #: "pitch_point": one contact point per mesh at the operating pitch point (rigid-body
    #: motions are strain-free); "base_circle": each body's lever arm to its own base-circle
    #: tangent point, as Eqs. (4) and (9) are printed.
    mesh_contact: str = "pitch_point"
    #: "normal": k_sp, k_rp act along the tooth normal (paper assumption ii);
    #: "transverse": the given value is the transverse-plane stiffness, k_n = k_t / cos²β.
    mesh_stiffness_basis: str = "normal"
    #: inclination of the line of action out of the transverse plane: the base helix angle
    #: ("base", geometrically exact) or the reference helix angle β as printed ("reference").
    line_of_action_helix: str = "reference"
    #: connecting-structure beams: "euler-bernoulli" (the paper's "Euler beam elements":
    #: translational mass only), "rayleigh" (plus rotary inertia) or "timoshenko" (plus shear)
    beam_theory: str = "euler-bernoulli"


@dataclass(frozen=True)
class ParameterUncertainty:
    """One uncertain value of a gear-set file (its ``uncertainty:`` block), in SI units.

    ``paths`` are the dotted keys of the file it sets (several when linked, e.g. the face
    widths of sun, planet and ring, which must stay equal): each is varied as
    nominal + ξ spread with one standard variable ξ, normal (spread = standard deviation)
    or uniform on [-1, 1] (spread = half-width).
    """

    paths: tuple[str, ...]
    distribution: str  # "normal" | "uniform"
    nominals: tuple[float, ...]  # SI, the file's value at each path
    spreads: tuple[float, ...]  # SI, standard deviation (normal) or half-width (uniform)
    unit: str  # SI unit of nominals and spreads ("" for a plain number)

    @property
    def name(self) -> str:
        return ", ".join(self.paths)


@dataclass(frozen=True)
class GearSet:
    """A double-helical planetary gear set, every value resolved and in SI units."""

    name: str
    source: str  # file path or "<built-in>"
    #: the file's bytes as read (its hash is :attr:`sha256`); not part of the gear set's equality
    source_bytes: bytes = field(repr=False, compare=False)
    planet_angles: np.ndarray  # rad, α_pi, α_p1 = 0 by convention of the phasing (Eq. 18)
    sun_teeth: int
    planet_teeth: int
    ring_teeth: int
    normal_module: float  # m
    helix_angle: float  # rad, β (reference)
    normal_pressure_angle: float  # rad
    sun_base_radius: float  # m
    planet_base_radius: float  # m
    ring_base_radius: float  # m
    carrier_pin_radius: float  # m, r_c
    sun_planet_pressure_angle: float  # rad, transverse operating φ_sp
    ring_planet_pressure_angle: float  # rad, transverse operating φ_rp
    #: +1: the sun's torque is counter-clockwise (Eq. 1, 6 upper branch), -1: clockwise
    sun_torque_sign: int
    #: +1: planets spin counter-clockwise relative to the carrier, -1: clockwise (Eq. 18c, 19c)
    planet_spin_sign: int
    #: helix hand of the sun's left side: +1 right hand, -1 left hand (right side is opposite)
    sun_left_hand: int
    sun_planet_mesh_stiffness: np.ndarray  # N/m, shape (2, N): [left, right] x planet
    ring_planet_mesh_stiffness: np.ndarray  # N/m, shape (2, N)
    planet_bearing: PlanetBearing
    supports: dict  # member -> array(6) of N/m, N*m/rad on the middle node (Eq. 17h); inf = rigid
    held_member: str
    bodies: dict  # "sun", "ring", "carrier" -> Body
    planet: Body
    excitation: Excitation
    damping: Damping
    options: Options = field(default_factory=Options)
    #: the file's ``uncertainty:`` block (the model ignores it; studies/ propagates it)
    uncertainty: tuple[ParameterUncertainty, ...] = ()

    @cached_property
    def sha256(self) -> str:
        """SHA-256 of the file bytes it was read from, computed when first asked for: hashlib
        (OpenSSL) is ~10 ms of a start that `gear-dynamics modes` does not need."""
        import hashlib

        return hashlib.sha256(self.source_bytes).hexdigest()

    @property
    def n_planets(self) -> int:
        return len(self.planet_angles)

    @property
    def dof(self) -> int:
        return 18 * (self.n_planets + 3)

    @property
    def base_helix_angle(self) -> float:
        return float(np.arctan(np.tan(self.helix_angle) * np.cos(self.sun_planet_pressure_angle)))

    def with_changes(self, **changes) -> GearSet:
        """A copy with some fields replaced (stagger and damping overrides use this)."""
        return replace(self, **changes)

    def with_stagger(self, stagger: float) -> GearSet:
        return replace(self, excitation=replace(self.excitation, stagger=float(stagger)))
