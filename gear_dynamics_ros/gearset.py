"""Read, validate and resolve a gear-set YAML file into a :class:`GearSet` (SI units).

Every dimensional value in the file carries its unit, as a string ``"41.8 mm"`` or a
mapping ``{value: 41.8, unit: mm}``; `pint` converts it to SI and checks its dimension.
Values the file leaves out are derived from the geometry (docs/model.md, "Defaults").
Anything wrong raises :class:`GearSetError`, whose message names the field, the value and
what is allowed; nothing deeper than this module ever sees an unchecked value.
"""

from __future__ import annotations

import difflib
import hashlib
import math
from dataclasses import replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .parameters import (
    MEMBERS,
    NODE_DOFS,
    Body,
    ConnectingStructure,
    Damping,
    Excitation,
    GearSet,
    Harmonic,
    Material,
    NodeInertia,
    Options,
    PlanetBearing,
)

PACKAGE_CONFIG = Path(__file__).resolve().parent.parent / "config"
EXAMPLE_NAME = "sondkar_kahraman_2013.yaml"

#: steel, used where a member gives no material
STEEL = {"youngs_modulus": 206.8e9, "poisson_ratio": 0.3, "density": 7850.0}


class GearSetError(ValueError):
    """A gear-set file that cannot be used; the message says where and why."""

    def __init__(self, field: str, message: str, source: str = ""):
        self.field = field
        self.reason = message
        self.source = source
        super().__init__(self._text())

    def _text(self) -> str:
        where = f"{self.source}: " if self.source else ""
        return f"{where}{self.field}: {self.reason}" if self.field else f"{where}{self.reason}"

    def with_source(self, source: str) -> GearSetError:
        return GearSetError(self.field, self.reason, source)


def example_path() -> Path:
    """The built-in paper example (installed share/ directory, or the source tree)."""
    candidates = [PACKAGE_CONFIG / EXAMPLE_NAME]
    try:
        from ament_index_python.packages import get_package_share_directory  # type: ignore

        candidates.insert(0, Path(get_package_share_directory("gear_dynamics_ros")) / "config" / EXAMPLE_NAME)
    except Exception:  # noqa: BLE001 - no ROS, or package not installed: use the source tree
        pass
    for c in candidates:
        if c.is_file():
            return c
    raise FileNotFoundError(f"built-in example {EXAMPLE_NAME} not found in {[str(c) for c in candidates]}")


# --------------------------------------------------------------------------------------
# Units
# --------------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def _units():
    import pint

    return pint.UnitRegistry()


#: dimension name -> (pint dimensionality check, SI unit to convert to, example for messages)
DIMENSIONS = {
    "length": ("[length]", "m", "41.8 mm"),
    "mass": ("[mass]", "kg", "2.4 kg"),
    "angle": ("", "rad", "21.5 deg"),
    "stiffness": ("[force] / [length]", "N/m", "564 N/um"),
    "rotational stiffness": ("[force] * [length]", "N*m/rad", "5e6 N*m/rad"),
    "pressure": ("[pressure]", "Pa", "206.8 GPa"),
    "density": ("[mass] / [volume]", "kg/m^3", "7850 kg/m^3"),
    "inertia": ("[mass] * [length] ** 2", "kg*m^2", "0.002 kg*m^2"),
    "time": ("[time]", "s", "1.35e-6 s"),
    "rate": ("1 / [time]", "1/s", "50 1/s"),
}
_ANGLE_UNITS = {"radian", "degree", "arcminute", "arcsecond", "turn", "revolution"}


def parse_quantity(raw: Any, field: str, dimension: str) -> float:
    """SI value of a quantity written with its unit; GearSetError if not one."""
    check, si, example = DIMENSIONS[dimension]
    if isinstance(raw, dict):
        extra = set(raw) - {"value", "unit"}
        if extra or "value" not in raw or "unit" not in raw:
            raise GearSetError(field, f"{raw!r} is not a quantity: write '{example}' or {{value: ..., unit: ...}}")
        raw = f"{raw['value']} {raw['unit']}"
    if isinstance(raw, bool) or raw is None:
        raise GearSetError(field, f"{raw!r} is not a quantity with a unit, e.g. '{example}'")
    if isinstance(raw, (int, float)):
        if raw == 0 and dimension != "angle":
            return 0.0
        raise GearSetError(field, f"{raw!r} has no unit: write it with its unit, e.g. '{example}'")
    if not isinstance(raw, str):
        raise GearSetError(field, f"{raw!r} is not a quantity with a unit, e.g. '{example}'")
    text = raw.strip().replace("µ", "u").replace("μ", "u")
    ureg = _units()
    try:
        q = ureg.Quantity(text)
    except Exception as exc:  # noqa: BLE001 - pint raises several types for bad text
        raise GearSetError(field, f"{raw!r} is not a quantity with a known unit ({exc}); e.g. '{example}'") from None
    if not hasattr(q, "magnitude") or isinstance(q, (int, float)) or q.unitless:
        raise GearSetError(field, f"{raw!r} has no unit: write it with its unit, e.g. '{example}'")
    if dimension == "angle":
        names = {str(u) for u in q.unit_items_names()} if hasattr(q, "unit_items_names") else {str(u) for u, _ in q.unit_items()}
        if not q.dimensionless or not names <= _ANGLE_UNITS:
            raise GearSetError(field, f"{raw!r} is not an angle: use rad or deg, e.g. '{example}'")
        value = float(q.to("radian").magnitude)
    else:
        if not q.check(check):
            raise GearSetError(field, f"{raw!r} has the wrong unit: expected a {dimension} such as '{example}' (SI: {si})")
        value = float(q.to(si).magnitude)
    if not math.isfinite(value):
        raise GearSetError(field, f"{raw!r} is not a finite number")
    return value


# --------------------------------------------------------------------------------------
# Reading helpers: each names the field on failure
# --------------------------------------------------------------------------------------


class _Reader:
    """Walks one mapping of the file, recording which keys were used."""

    def __init__(self, data: Any, path: str, allowed: dict[str, bool]):
        self.path = path
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise GearSetError(path or "(top level)", f"expected a mapping of keys, got {type(data).__name__} {data!r}")
        self.data = data
        unknown = [k for k in data if k not in allowed]
        if unknown:
            key = unknown[0]
            close = difflib.get_close_matches(str(key), list(allowed), n=1, cutoff=0.5)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise GearSetError(self.at(key), f"unknown key{hint} (allowed here: {', '.join(sorted(allowed))})")
        for key, required in allowed.items():
            if required and key not in data:
                raise GearSetError(self.at(key), "missing: this field is required")

    def at(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else str(key)

    def has(self, key: str) -> bool:
        return key in self.data and self.data[key] is not None

    def raw(self, key: str, default: Any = None) -> Any:
        return self.data.get(key, default)

    def quantity(
        self,
        key: str,
        dimension: str,
        *,
        low: float | None = None,
        high: float | None = None,
        low_inclusive: bool = False,
        default: float | None = None,
        allow_rigid: bool = False,
    ) -> float:
        field = self.at(key)
        if not self.has(key):
            if default is None:
                raise GearSetError(field, "missing: this field is required")
            return default
        raw = self.data[key]
        if allow_rigid and isinstance(raw, str) and raw.strip().lower() in ("rigid", "inf", "infinite"):
            return math.inf
        value = parse_quantity(raw, field, dimension)
        _check_range(field, raw, value, low, high, low_inclusive, DIMENSIONS[dimension][1])
        return value

    def integer(self, key: str, *, low: int, high: int, default: int | None = None) -> int:
        field = self.at(key)
        if not self.has(key):
            if default is None:
                raise GearSetError(field, "missing: this field is required")
            return default
        raw = self.data[key]
        if isinstance(raw, bool) or not isinstance(raw, int):
            if isinstance(raw, float) and raw.is_integer():
                raw = int(raw)
            else:
                raise GearSetError(field, f"{raw!r} is not a whole number (allowed: {low} to {high})")
        if not low <= raw <= high:
            raise GearSetError(field, f"{raw} is out of range (allowed: {low} to {high})")
        return raw

    def choice(self, key: str, options: tuple[str, ...], default: str | None = None) -> str:
        field = self.at(key)
        if not self.has(key):
            if default is None:
                raise GearSetError(field, f"missing: one of {', '.join(options)}")
            return default
        raw = self.data[key]
        text = str(raw).strip().lower()
        if text not in options:
            close = difflib.get_close_matches(text, options, n=1, cutoff=0.4)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise GearSetError(field, f"{raw!r} is not allowed (allowed: {', '.join(options)}){hint}")
        return text

    def boolean(self, key: str, default: bool) -> bool:
        if not self.has(key):
            return default
        raw = self.data[key]
        if not isinstance(raw, bool):
            raise GearSetError(self.at(key), f"{raw!r} is not true or false")
        return raw

    def text(self, key: str, default: str | None = None) -> str:
        if not self.has(key):
            if default is None:
                raise GearSetError(self.at(key), "missing: this field is required")
            return default
        raw = self.data[key]
        if not isinstance(raw, (str, int, float)) or isinstance(raw, bool):
            raise GearSetError(self.at(key), f"{raw!r} is not a text")
        return str(raw)

    def sub(self, key: str, allowed: dict[str, bool]) -> _Reader:
        return _Reader(self.data.get(key), self.at(key), allowed)


def _check_range(field, raw, value, low, high, low_inclusive, si):
    if low is not None:
        bad = value < low if low_inclusive else value <= low
        if bad:
            op = ">=" if low_inclusive else ">"
            raise GearSetError(field, f"{raw!r} is not allowed: must be {op} {low:g} {si}")
    if high is not None and value > high:
        raise GearSetError(field, f"{raw!r} is out of range: must be <= {high:g} {si}")


# Plausibility ranges (SI): a value outside is a typo or a unit slip, not a gearbox
MASS = dict(low=0.0, high=1.0e5)
LENGTH = dict(low=0.0, high=20.0)
STIFFNESS = dict(low=0.0, high=1.0e13, low_inclusive=True)
ROT_STIFFNESS = dict(low=0.0, high=1.0e12, low_inclusive=True)
MESH_STIFFNESS = dict(low=1.0e5, high=1.0e12)


# --------------------------------------------------------------------------------------
# The file layout
# --------------------------------------------------------------------------------------

TOP_KEYS = {
    "name": True,
    "description": False,
    "planets": True,
    "tooth_geometry": True,
    "operation": False,
    "sun": True,
    "planet": True,
    "ring": True,
    "carrier": True,
    "planet_bearing": True,
    "meshes": True,
    "transmission_error": True,
    "damping": True,
    "model": False,
}
GEAR_KEYS = {
    "teeth": True,
    "base_radius": False,
    "mass": True,
    "face_width": False,
    "gap": False,
    "connecting_structure": False,
    "material": False,
    "nodes": False,
    "support": False,
    "inertia_diameters": False,
}
CARRIER_KEYS = {
    "mass": True,
    "pin_radius": False,
    "connecting_structure": False,
    "material": False,
    "nodes": False,
    "support": True,
    "inertia_diameters": False,
    "face_width": False,
}
STRUCTURE_KEYS = {"outer_diameter": False, "inner_diameter": False, "length": False, "rigid": False, "distributed_mass": False}
SUPPORT_KEYS = {d: False for d in NODE_DOFS}


def load_gearset(path: str | Path | None = None, overrides: dict | None = None) -> GearSet:
    """Read a gear-set YAML file (default: the built-in paper example).

    ``overrides`` replaces values after reading, with dotted keys as in the file, e.g.
    ``{"transmission_error.stagger": "3.14159 rad"}``; they are validated the same way.
    """
    p = Path(path) if path is not None else example_path()
    source = str(p)
    try:
        data_bytes = p.read_bytes()
    except OSError as exc:
        raise GearSetError("", f"cannot read gear-set file: {exc.strerror or exc}", source) from None
    return parse_gearset(data_bytes, source=source, overrides=overrides)


def parse_gearset(data_bytes: bytes | str, source: str = "<string>", overrides: dict | None = None) -> GearSet:
    if isinstance(data_bytes, str):
        data_bytes = data_bytes.encode()
    digest = hashlib.sha256(data_bytes).hexdigest()
    try:
        data = yaml.safe_load(data_bytes)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "unknown place"
        problem = getattr(exc, "problem", None) or str(exc)
        raise GearSetError("", f"YAML syntax error at {where}: {problem}", source) from None
    if not isinstance(data, dict):
        raise GearSetError("", f"expected a mapping at the top level, got {type(data).__name__}", source)
    for key, value in (overrides or {}).items():
        _set_dotted(data, key, value)
    try:
        return _resolve(data, source, digest)
    except GearSetError as exc:
        raise exc.with_source(source) from None


def _set_dotted(data: dict, key: str, value: Any) -> None:
    node = data
    parts = key.split(".")
    for part in parts[:-1]:
        if not isinstance(node.get(part), dict):
            node[part] = {}
        node = node[part]
    node[parts[-1]] = value


def _material(r: _Reader, key: str) -> Material:
    if not r.has(key):
        e, nu, rho = STEEL["youngs_modulus"], STEEL["poisson_ratio"], STEEL["density"]
        return Material(e, e / (2 * (1 + nu)), rho)
    raw = r.raw(key)
    if isinstance(raw, str) and raw.strip().lower() == "steel":
        return _material(_Reader({}, r.at(key), {}), "none")
    m = r.sub(key, {"youngs_modulus": True, "poisson_ratio": True, "density": True})
    e = m.quantity("youngs_modulus", "pressure", low=1e6, high=2e12)
    nu_raw = m.raw("poisson_ratio")
    if isinstance(nu_raw, bool) or not isinstance(nu_raw, (int, float)) or not -0.99 < nu_raw < 0.5:
        raise GearSetError(m.at("poisson_ratio"), f"{nu_raw!r} is not allowed: a number between -1 and 0.5")
    rho = m.quantity("density", "density", low=10.0, high=3e4)
    return Material(e, e / (2 * (1 + float(nu_raw))), rho)


def _support(r: _Reader, member: str, held: bool) -> np.ndarray:
    """Middle-node support stiffness, Eq. (17h); 'rigid' grounds the DOF."""
    s = r.sub("support", SUPPORT_KEYS)
    values = []
    for dof in NODE_DOFS:
        dim = "stiffness" if dof in ("y", "x", "z") else "rotational stiffness"
        rng = STIFFNESS if dim == "stiffness" else ROT_STIFFNESS
        default = 0.0
        if dof == "theta_z" and held:
            default = math.inf  # the held member: "very high k_θz" (Eq. 17h text), as a constraint
        values.append(s.quantity(dof, dim, default=default, allow_rigid=True, **rng))
    if not held and values[5] == math.inf:
        raise GearSetError(
            s.at("theta_z"), f"'rigid' holds the {member} against rotation, but operation.held_member is not {member}"
        )
    return np.array(values)


def _node_inertias(r: _Reader) -> dict[str, NodeInertia] | None:
    if not r.has("nodes"):
        return None
    nodes = r.sub("nodes", {"side": True, "middle": False})
    out = {}
    for which in ("side", "middle"):
        if which == "middle" and not nodes.has("middle"):
            out[which] = NodeInertia(0.0, 0.0, 0.0)
            continue
        n = nodes.sub(which, {"mass": True, "diametral_inertia": True, "polar_inertia": True})
        out[which] = NodeInertia(
            n.quantity("mass", "mass", low=0.0, high=1e5, low_inclusive=which == "middle"),
            n.quantity("diametral_inertia", "inertia", low=0.0, high=1e5, low_inclusive=which == "middle"),
            n.quantity("polar_inertia", "inertia", low=0.0, high=1e5, low_inclusive=which == "middle"),
        )
    return out


def _annulus_inertia(mass: float, outer_radius: float, inner_radius: float, width: float) -> NodeInertia:
    """A uniform hollow cylinder about its own centre: J = m(ro²+ri²)/2, I = J/2 + m w²/12."""
    polar = mass * (outer_radius**2 + inner_radius**2) / 2.0
    return NodeInertia(mass, polar / 2.0 + mass * width**2 / 12.0, polar)


def _body(r: _Reader, name: str, side_radii: tuple[float, float], length: float, face_width: float) -> Body:
    """One member: connecting structure (Fig. 5) and the mass split between its nodes.

    Unless node inertias are given, the member's total mass is partitioned as the paper
    describes: the connecting structure is a beam with its own consistent mass, and the
    rest is split equally between the left and right halves, each a uniform annulus of the
    side radii and the face width. A rigid connection keeps the same partition, with the
    connecting structure's mass lumped at the middle node. A rigid member without
    connecting-structure diameters (a carrier) is one rigid annulus at the middle node.
    """
    total = r.quantity("mass", "mass", **MASS)
    material = _material(r, "material")
    cs_raw = r.raw("connecting_structure")
    rigid_keyword = isinstance(cs_raw, str) and cs_raw.strip().lower() == "rigid"
    if isinstance(cs_raw, str) and not rigid_keyword:
        raise GearSetError(
            r.at("connecting_structure"), f"{cs_raw!r} is not allowed: 'rigid' or a mapping with outer_diameter, inner_diameter"
        )
    cs = _Reader({} if rigid_keyword else cs_raw, r.at("connecting_structure"), STRUCTURE_KEYS)
    rigid = rigid_keyword or cs.boolean("rigid", False)
    length = cs.quantity("length", "length", default=length, **LENGTH)
    radii = side_radii
    if r.has("inertia_diameters"):
        d = r.sub("inertia_diameters", {"outer": True, "inner": True})
        radii = (
            d.quantity("outer", "length", **LENGTH) / 2,
            d.quantity("inner", "length", low=0.0, high=20.0, low_inclusive=True) / 2,
        )
        if radii[1] >= radii[0]:
            raise GearSetError(d.at("inner"), f"{2 * radii[1] * 1e3:g} mm must be smaller than outer {2 * radii[0] * 1e3:g} mm")
    explicit = _node_inertias(r)
    if rigid and not cs.has("outer_diameter") and explicit is None:
        structure = ConnectingStructure(2 * radii[0], 2 * radii[1], length, material, rigid=True, distributed_mass=False)
        zero = NodeInertia(0.0, 0.0, 0.0)
        return Body(name, zero, _annulus_inertia(total, radii[0], radii[1], length), structure, total)
    if explicit is None and not cs.has("outer_diameter"):
        raise GearSetError(
            cs.at("outer_diameter"),
            "missing: the connecting structure needs outer_diameter and inner_diameter (Fig. 5), "
            "or write connecting_structure: rigid",
        )
    outer = cs.quantity("outer_diameter", "length", default=2 * radii[0], **LENGTH)
    inner = cs.quantity("inner_diameter", "length", default=0.0, low=0.0, high=20.0, low_inclusive=True)
    if inner >= outer:
        raise GearSetError(cs.at("inner_diameter"), f"{inner * 1e3:g} mm must be smaller than outer_diameter {outer * 1e3:g} mm")
    if explicit is not None:
        structure = ConnectingStructure(
            outer, inner, length, material, rigid=rigid, distributed_mass=cs.boolean("distributed_mass", False)
        )
        side, middle = explicit["side"], explicit["middle"]
        beam = structure.mass if structure.distributed_mass and not rigid else 0.0
        return Body(name, side, middle, structure, 2 * side.mass + middle.mass + beam)
    structure = ConnectingStructure(
        outer, inner, length, material, rigid=rigid, distributed_mass=cs.boolean("distributed_mass", True)
    )
    beam_mass = structure.mass if structure.distributed_mass else 0.0
    side_mass = (total - beam_mass) / 2.0
    if side_mass <= 0.0:
        raise GearSetError(
            r.at("connecting_structure"),
            f"its mass {beam_mass:.3g} kg (diameters {outer * 1e3:g}/{inner * 1e3:g} mm, length {length * 1e3:g} mm) "
            f"is not less than the {name}'s mass {total:g} kg: shorten it, or give nodes: explicitly",
        )
    side = _annulus_inertia(side_mass, radii[0], radii[1], face_width)
    middle = NodeInertia(0.0, 0.0, 0.0)
    if rigid and structure.distributed_mass:
        middle = _annulus_inertia(beam_mass, outer / 2, inner / 2, length)
        structure = replace(structure, distributed_mass=False)
    return Body(name, side, middle, structure, total)


def _mesh_stiffness(r: _Reader, key: str, n_planets: int) -> np.ndarray:
    """k per mesh: one value for all, a list per planet, or {left: [...], right: [...]}."""
    field = r.at(key)
    raw = r.raw(key)
    if raw is None:
        raise GearSetError(field, "missing: this field is required")

    def one(value, where):
        return parse_and_check(value, where)

    def parse_and_check(value, where):
        v = parse_quantity(value, where, "stiffness")
        _check_range(where, value, v, MESH_STIFFNESS["low"], MESH_STIFFNESS["high"], False, "N/m")
        return v

    def per_planet(value, where):
        if isinstance(value, list):
            if len(value) != n_planets:
                raise GearSetError(where, f"has {len(value)} values but planets.count is {n_planets}")
            return [one(v, f"{where}[{i}]") for i, v in enumerate(value)]
        return [one(value, where)] * n_planets

    if isinstance(raw, dict):
        sides = _Reader(raw, field, {"left": True, "right": True})
        return np.array([per_planet(sides.raw("left"), sides.at("left")), per_planet(sides.raw("right"), sides.at("right"))])
    row = per_planet(raw, field)
    return np.array([row, row])


def _harmonics(r: _Reader, key: str) -> tuple[Harmonic, ...]:
    raw = r.raw(key)
    field = r.at(key)
    if not isinstance(raw, list) or not raw:
        raise GearSetError(field, f"{raw!r} is not a list of harmonics [{{amplitude: 0.405 um, phase: -0.769 rad}}, ...]")
    out = []
    for i, h in enumerate(raw):
        hr = _Reader(h, f"{field}[{i}]", {"amplitude": True, "phase": True})
        out.append(
            Harmonic(
                hr.quantity("amplitude", "length", low=0.0, high=1e-3, low_inclusive=True),
                hr.quantity("phase", "angle", low=-1e3, high=1e3),
            )
        )
    return tuple(out)


def _planet_angles(r: _Reader, z_sun: int, z_ring: int, pin_radius: float, planet_tip_radius: float) -> np.ndarray:
    p = r.sub("planets", {"count": True, "angles": False, "check_assembly": False})
    n = p.integer("count", low=1, high=64)
    if not p.has("angles"):
        angles = 2 * np.pi * np.arange(n) / n
    else:
        raw = p.raw("angles")
        if not isinstance(raw, list):
            raise GearSetError(p.at("angles"), f"{raw!r} is not a list of angles like ['0 deg', '90 deg', ...]")
        if len(raw) != n:
            raise GearSetError(p.at("angles"), f"has {len(raw)} angles but count is {n}")
        angles = np.array([parse_quantity(a, f"{p.at('angles')}[{i}]", "angle") for i, a in enumerate(raw)])
    wrapped = np.mod(angles - angles[0], 2 * np.pi)
    order = np.argsort(wrapped)
    # overlap: the centre distance between neighbouring planets must exceed a tip diameter
    for a, b in zip(order, np.roll(order, -1), strict=True):
        if n < 2:
            break
        gap = np.mod(wrapped[b] - wrapped[a], 2 * np.pi) if a != b else 2 * np.pi
        chord = 2 * pin_radius * np.sin(gap / 2)
        if gap < 1e-9:
            raise GearSetError(p.at("angles"), f"planets {a + 1} and {b + 1} are at the same angle {np.degrees(angles[a]):g} deg")
        if chord < 2 * planet_tip_radius:
            min_gap = 2 * np.degrees(np.arcsin(min(1.0, planet_tip_radius / pin_radius)))
            raise GearSetError(
                p.at("angles"),
                f"planets {a + 1} and {b + 1} overlap: {np.degrees(gap):.2f} deg apart, "
                f"less than the {min_gap:.2f} deg their tip circles need",
            )
    if p.boolean("check_assembly", True) and n > 1:
        step = 2 * np.pi / (z_sun + z_ring)
        k = wrapped / step
        bad = np.flatnonzero(np.abs(k - np.round(k)) > 1e-6)
        if bad.size:
            i = int(bad[0])
            lo = np.degrees(angles[0] + np.floor(k[i]) * step)
            hi = np.degrees(angles[0] + np.ceil(k[i]) * step)
            raise GearSetError(
                f"{p.at('angles')}[{i}]",
                f"{np.degrees(angles[i]):g} deg cannot be assembled with {z_sun} sun and {z_ring} ring teeth: "
                f"planet angles must be multiples of 360/({z_sun}+{z_ring}) = {np.degrees(step):.4f} deg from planet 1; "
                f"nearest: {lo:.4f} deg or {hi:.4f} deg (or set planets.check_assembly: false)",
            )
    return np.asarray(angles - angles[0], dtype=float)


def _resolve(data: dict, source: str, digest: str) -> GearSet:
    top = _Reader(data, "", TOP_KEYS)
    name = top.text("name")
    geo = top.sub(
        "tooth_geometry",
        {"normal_module": True, "helix_angle": True, "normal_pressure_angle": True, "sun_left_side_hand": False},
    )
    module = geo.quantity("normal_module", "length", low=5e-5, high=0.1)
    helix = geo.quantity("helix_angle", "angle", low=0.0, high=np.radians(50), low_inclusive=True)
    pressure = geo.quantity("normal_pressure_angle", "angle", low=np.radians(5), high=np.radians(45))
    sun_hand = 1 if geo.choice("sun_left_side_hand", ("right", "left"), default="right") == "right" else -1

    op = top.sub("operation", {"sun_torque": False, "planet_spin": False, "held_member": False})
    torque = op.choice("sun_torque", ("ccw", "cw"), default="ccw")
    held = op.choice("held_member", MEMBERS, default="carrier")
    spin_default = "cw" if torque == "ccw" else "ccw"  # the sun drives: planets spin against it
    spin = op.choice("planet_spin", ("cw", "ccw"), default=spin_default)

    sun = top.sub("sun", GEAR_KEYS)
    planet = top.sub("planet", {k: v for k, v in GEAR_KEYS.items() if k != "support"})
    ring = top.sub("ring", GEAR_KEYS)
    carrier = top.sub("carrier", CARRIER_KEYS)
    z_s = sun.integer("teeth", low=3, high=2000)
    z_p = planet.integer("teeth", low=3, high=2000)
    z_r = ring.integer("teeth", low=6, high=5000)
    if z_r <= z_s + z_p:
        raise GearSetError(
            ring.at("teeth"), f"{z_r} is too few: an internal ring needs more than sun + planet = {z_s + z_p} teeth"
        )

    # Base radii (defaults from module, helix and pressure angle) and the pin radius
    transverse_pressure = float(np.arctan(np.tan(pressure) / np.cos(helix)))
    pitch = {k: module * z / (2 * np.cos(helix)) for k, z in (("sun", z_s), ("planet", z_p), ("ring", z_r))}
    base = {}
    for key, reader in (("sun", sun), ("planet", planet), ("ring", ring)):
        base[key] = reader.quantity("base_radius", "length", default=pitch[key] * np.cos(transverse_pressure), **LENGTH)
        if not 0.5 * pitch[key] < base[key] <= 1.05 * pitch[key]:
            raise GearSetError(
                reader.at("base_radius"),
                f"{base[key] * 1e3:g} mm does not fit {reader.path}'s pitch radius {pitch[key] * 1e3:.2f} mm "
                f"(allowed: {0.5 * pitch[key] * 1e3:.1f} to {1.05 * pitch[key] * 1e3:.1f} mm)",
            )
    pin = carrier.quantity("pin_radius", "length", default=(base["sun"] + base["planet"]) / np.cos(transverse_pressure), **LENGTH)
    cos_sp = (base["sun"] + base["planet"]) / pin
    cos_rp = (base["ring"] - base["planet"]) / pin
    for what, c in (("sun-planet", cos_sp), ("ring-planet", cos_rp)):
        if not np.cos(np.radians(45)) < c < np.cos(np.radians(5)):
            raise GearSetError(
                carrier.at("pin_radius"),
                f"{pin * 1e3:g} mm gives a {what} operating pressure angle of "
                f"{np.degrees(np.arccos(min(1, c))):.1f} deg from the base radii (allowed: 5 to 45 deg)",
            )
    phi_sp, phi_rp = float(np.arccos(cos_sp)), float(np.arccos(cos_rp))
    planet_tip = pitch["planet"] + module
    angles = _planet_angles(top, z_s, z_r, pin, planet_tip)
    n = len(angles)

    # Bodies (Fig. 5): the face width and the gap between the helices set the length of the
    # connecting structure (mid-face to mid-face), the same for every member so that the
    # left and right mesh planes coincide
    bodies = {}
    half_planes = None
    for key, reader in (("sun", sun), ("planet", planet), ("ring", ring)):
        fw = reader.quantity("face_width", "length", **LENGTH)
        gp = reader.quantity("gap", "length", default=0.0, low=0.0, high=20.0, low_inclusive=True)
        if key == "ring":
            outer = _Reader(
                reader.raw("connecting_structure") if isinstance(reader.raw("connecting_structure"), dict) else {},
                reader.at("connecting_structure"),
                STRUCTURE_KEYS,
            )
            side_radii = (outer.quantity("outer_diameter", "length", default=2.2 * pitch["ring"], **LENGTH) / 2, pitch["ring"])
        else:
            inner = _Reader(
                reader.raw("connecting_structure") if isinstance(reader.raw("connecting_structure"), dict) else {},
                reader.at("connecting_structure"),
                STRUCTURE_KEYS,
            )
            side_radii = (
                pitch[key],
                inner.quantity("inner_diameter", "length", default=0.0, low=0.0, high=20.0, low_inclusive=True) / 2,
            )
        bodies[key] = _body(reader, key, side_radii, fw + gp, fw)
        if half_planes is None:
            half_planes = (reader.at("face_width"), fw + gp)
        elif abs(bodies[key].connection.length - half_planes[1]) > 1e-9:
            raise GearSetError(
                reader.at("face_width"),
                f"face_width + gap = {bodies[key].connection.length * 1e3:g} mm differs from {half_planes[0]} + gap = "
                f"{half_planes[1] * 1e3:g} mm: the left and right mesh planes of all members must coincide",
            )
    carrier_radii = (pin + pitch["planet"], max(pin - pitch["planet"], 0.0))
    bodies["carrier"] = _body(carrier, "carrier", carrier_radii, half_planes[1], half_planes[1])

    supports = {m: _support({"sun": sun, "ring": ring, "carrier": carrier}[m], m, held == m) for m in MEMBERS}

    b = top.sub("planet_bearing", {"radial": True, "tangential": False, "axial": True, "tilt": True})
    radial = b.quantity("radial", "stiffness", **STIFFNESS)
    bearing = PlanetBearing(
        radial,
        b.quantity("tangential", "stiffness", default=radial, **STIFFNESS),
        b.quantity("axial", "stiffness", **STIFFNESS),
        b.quantity("tilt", "rotational stiffness", **ROT_STIFFNESS),
    )

    mesh = top.sub(
        "meshes",
        {
            "sun_planet_stiffness": True,
            "ring_planet_stiffness": True,
            "stiffness_basis": False,
            "contact_point": False,
            "line_of_action_helix": False,
        },
    )
    k_sp = _mesh_stiffness(mesh, "sun_planet_stiffness", n)
    k_rp = _mesh_stiffness(mesh, "ring_planet_stiffness", n)
    model = top.sub("model", {"beam_theory": False})
    options = Options(
        mesh_contact=mesh.choice("contact_point", ("pitch_point", "base_circle"), default="pitch_point"),
        mesh_stiffness_basis=mesh.choice("stiffness_basis", ("normal", "transverse"), default="normal"),
        line_of_action_helix=mesh.choice("line_of_action_helix", ("reference", "base"), default="reference"),
        beam_theory=model.choice("beam_theory", ("euler-bernoulli", "timoshenko"), default="euler-bernoulli"),
    )

    te = top.sub("transmission_error", {"sun_planet": True, "ring_planet": True, "ring_to_sun_phase": False, "stagger": False})
    sp, rp = _harmonics(te, "sun_planet"), _harmonics(te, "ring_planet")
    if len(sp) != len(rp):
        raise GearSetError(
            te.at("ring_planet"),
            f"has {len(rp)} harmonics but sun_planet has {len(sp)}: give the same number (use amplitude 0 um for a missing one)",
        )
    excitation = Excitation(
        sp,
        rp,
        te.quantity("ring_to_sun_phase", "angle", default=0.0, low=-1e3, high=1e3),
        te.quantity("stagger", "angle", default=0.0, low=-1e3, high=1e3),
    )
    damping = parse_damping(top.raw("damping"), top.at("damping"))

    return GearSet(
        name=name,
        source=source,
        sha256=digest,
        planet_angles=angles,
        sun_teeth=z_s,
        planet_teeth=z_p,
        ring_teeth=z_r,
        normal_module=module,
        helix_angle=helix,
        normal_pressure_angle=pressure,
        sun_base_radius=base["sun"],
        planet_base_radius=base["planet"],
        ring_base_radius=base["ring"],
        carrier_pin_radius=pin,
        sun_planet_pressure_angle=phi_sp,
        ring_planet_pressure_angle=phi_rp,
        sun_torque_sign=1 if torque == "ccw" else -1,
        planet_spin_sign=1 if spin == "ccw" else -1,
        sun_left_hand=sun_hand,
        sun_planet_mesh_stiffness=k_sp,
        ring_planet_mesh_stiffness=k_rp,
        planet_bearing=bearing,
        supports=supports,
        held_member=held,
        bodies={"sun": bodies["sun"], "ring": bodies["ring"], "carrier": bodies["carrier"]},
        planet=bodies["planet"],
        excitation=excitation,
        damping=damping,
        options=options,
    )


def parse_damping(raw: Any, field: str = "damping") -> Damping:
    """Damping block: {model: modal, ratio: 0.02} or {model: proportional, ...} (Eq. 21c)."""
    d = _Reader(raw, field, {"model": True, "modal_ratio": False, "stiffness_coefficient": False, "mass_coefficient": False})
    model = d.choice("model", ("modal", "proportional"))
    if model == "modal":
        ratio_raw = d.raw("modal_ratio")
        if isinstance(ratio_raw, bool) or not isinstance(ratio_raw, (int, float)) or not 0.0 < ratio_raw < 1.0:
            raise GearSetError(d.at("modal_ratio"), f"{ratio_raw!r} is not allowed: a damping ratio between 0 and 1 (e.g. 0.02)")
        return Damping("modal", modal_ratio=float(ratio_raw))
    eps = d.quantity("stiffness_coefficient", "time", default=0.0, low=0.0, high=1.0, low_inclusive=True)
    eta = d.quantity("mass_coefficient", "rate", default=0.0, low=0.0, high=1e6, low_inclusive=True)
    if eps == 0.0 and eta == 0.0:
        raise GearSetError(field, "proportional damping needs stiffness_coefficient (ε) or mass_coefficient (η) > 0")
    return Damping("proportional", stiffness_coefficient=eps, mass_coefficient=eta)
