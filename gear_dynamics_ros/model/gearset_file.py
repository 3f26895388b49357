"""Read, validate and resolve a gear-set YAML file into a :class:`GearSet` (SI units).

Every dimensional value in the file carries its unit, as a string ``"41.8 mm"`` or a
mapping ``{value: 41.8, unit: mm}``; `pint` converts it to SI and checks its dimension.
Values the file leaves out are derived from the geometry (docs/model.md, "Defaults").
Anything wrong raises :class:`GearSetError`, whose message names the field (dotted path),
the value and what is allowed; nothing deeper than this module ever sees an unchecked value.

Reading is defensive: the file must be a regular file of at most :data:`MAX_FILE_BYTES`;
the YAML is read by a ``yaml.SafeLoader`` subclass (plain data only: mappings, lists,
numbers, text), every tag is checked against the safe constructors before anything is
constructed, and a key given twice is an error (PyYAML would silently keep the last).
A quantity's number is read by a regular expression and ``float``, and only its unit by
pint (no expression evaluation of file text: ``10**10**10 kg`` is refused, not computed).
"""

from __future__ import annotations

import logging
import math
import os
import re
import reprlib
import stat
from dataclasses import dataclass, replace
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
    ParameterUncertainty,
    PlanetBearing,
)
from .units import UnitProblem, to_si

log = logging.getLogger(__name__)

PACKAGE_CONFIG = Path(__file__).resolve().parents[2] / "config"
EXAMPLE_NAME = "sondkar_kahraman_2013.yaml"

#: steel, used where a member gives no material
STEEL = {"youngs_modulus": 206.8e9, "poisson_ratio": 0.3, "density": 7850.0}

#: a gear-set file is a few kB; anything larger is not one (and is not read further)
MAX_FILE_BYTES = 1 << 20
#: deepest nesting of mappings and lists accepted (a gear-set file has 4 levels)
MAX_NESTING = 64
#: transmission-error harmonics per mesh type
MAX_HARMONICS = 50


class GearSetError(ValueError):
    """A gear-set file that cannot be used; the message says where and why (one line)."""

    def __init__(self, field: str, message: str, source: str = ""):
        self.field = str(field)
        self.reason = " ".join(str(message).split())
        self.source = source
        super().__init__(self._text())

    def _text(self) -> str:
        where = f"{self.source}: " if self.source else ""
        return f"{where}{self.field}: {self.reason}" if self.field else f"{where}{self.reason}"

    def with_source(self, source: str) -> GearSetError:
        return GearSetError(self.field, self.reason, source)


class MissingSection:
    """Stands in a GearSet for a section the file leaves out that only some analyses need
    (transmission_error, damping: the modes need neither).

    It is falsy, and any use of it (an attribute) raises the GearSetError that names the section,
    what needs it and an example, so that an analysis that needs it says so in one line wherever
    it first looks, instead of failing deep inside.
    """

    def __init__(self, section: str, needed_by: str, example: str, source: str = ""):
        self.section, self.needed_by, self.example, self.source = section, needed_by, example, source

    def error(self) -> GearSetError:
        return GearSetError(
            self.section,
            f"missing: {self.needed_by} need it (e.g. {self.example}); `gear-dynamics modes` does not",
            self.source,
        )

    def __bool__(self) -> bool:
        return False

    def __getattr__(self, name: str):
        if name.startswith("__"):  # copy, pickle and friends probe for these: plain "not here"
            raise AttributeError(name)
        raise self.error()

    def __repr__(self) -> str:
        return f"MissingSection({self.section!r})"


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


_REPR = reprlib.Repr()
_REPR.maxstring = 60
_REPR.maxother = 60
_REPR.maxlist = _REPR.maxtuple = _REPR.maxset = _REPR.maxdict = 6
_REPR.maxlevel = 3


def _show(raw: Any) -> str:
    """A value as it goes into a message: repr, but bounded (an alias bomb has a huge repr)."""
    if type(raw).__name__ in ("date", "datetime"):
        return raw.isoformat()
    text = _REPR.repr(raw)
    return text if len(text) <= 200 else text[:196] + " ..."


# --------------------------------------------------------------------------------------
# Units
# --------------------------------------------------------------------------------------


#: dimension name -> (SI unit the loader converts to, example for messages); the units themselves: units.py
DIMENSIONS = {
    "length": ("m", "41.8 mm"),
    "mass": ("kg", "2.4 kg"),
    "angle": ("rad", "21.5 deg"),
    "stiffness": ("N/m", "564 N/um"),
    "rotational stiffness": ("N*m/rad", "5e6 N*m/rad"),
    "pressure": ("Pa", "206.8 GPa"),
    "density": ("kg/m^3", "7850 kg/m^3"),
    "inertia": ("kg*m^2", "0.002 kg*m^2"),
    "time": ("s", "1.35e-6 s"),
    "rate": ("1/s", "50 1/s"),
    # the units of vibration channels (monitor/vibration.py)
    "acceleration": ("m/s^2", "9.81 m/s^2"),
    "force": ("N", "100 N"),
    "velocity": ("m/s", "0.01 m/s"),
}


def si_unit(dimension: str) -> str:
    """The SI unit a value of this dimension is held in ("" for a dimensionless one)."""
    return DIMENSIONS[dimension][0] if dimension else ""


#: the number at the start of a quantity: decimal, exponent, or nan/inf (refused later)
_MAGNITUDE = re.compile(r"[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?|(?:nan|inf(?:inity)?)(?![A-Za-z_]))", re.I)
#: small integer exponents (m^2, kg*m**2, m^-1) and the "1/" of a rate; what remains must be names and * /
_UNIT_EXPONENT = re.compile(r"(?:\*\*|\^)\s*\(?\s*-?\d{1,2}\s*\)?(?![\d.])")
_UNIT_ONE_OVER = re.compile(r"^\s*1\s*/")
_UNIT_NAME = re.compile(r"^\(?[A-Za-z_]+\)?$")
_MAX_QUANTITY_TEXT = 100
#: the words for an infinite stiffness (a constraint), allowed for supports only ("inf" too, there)
RIGID_WORDS = ("rigid", "infinite")


def _unit_text_is_plain(unit: str) -> bool:
    """Unit names joined by * and /, with small integer exponents: nothing pint would have to compute."""
    rest = _UNIT_EXPONENT.sub(" ", _UNIT_ONE_OVER.sub("", unit, count=1))
    rest = rest.replace("/", " / ").replace("*", " * ")
    tokens = rest.split()
    if not tokens:
        return True  # "1/" alone: pint will refuse it
    for i, tok in enumerate(tokens):
        if tok in ("*", "/"):
            if i == 0 or tokens[i - 1] in ("*", "/"):
                return False
        elif not _UNIT_NAME.match(tok):
            return False
    return tokens[-1] not in ("*", "/")


def _as_float(number: int | float) -> float:
    """float(), with a YAML integer too large for a float as infinity (then refused as not finite)."""
    try:
        return float(number)
    except OverflowError:
        return math.inf if number > 0 else -math.inf


def parse_quantity(raw: Any, field: str, dimension: str, example: str | None = None) -> float:
    """SI value of a quantity written with its unit; GearSetError if not one."""
    si, default_example = DIMENSIONS[dimension]
    example = example or default_example
    if isinstance(raw, (int, float)) and not isinstance(raw, bool) and raw == 0 and dimension != "angle":
        return 0.0  # a bare 0 needs no unit: zero is zero in every unit of a dimension
    magnitude, unit_text, shown = _number_and_unit(raw, field, dimension, example)
    unit_text = unit_text.replace("µ", "u").replace("μ", "u")
    if not _unit_text_is_plain(unit_text):
        raise GearSetError(
            field,
            f"{_show(shown)} is not a plain quantity: {unit_text!r} is not a unit "
            f"(write a number and unit names joined by * and /, e.g. '{example}')",
        )
    try:
        value = to_si(magnitude, unit_text, dimension)
    except UnitProblem as problem:
        raise _unit_error(problem, field, shown, dimension, example) from None
    if not math.isfinite(value):
        raise GearSetError(field, f"{_show(shown)} is not a finite number in {si}: write a finite value, e.g. '{example}'")
    return value


def _number_and_unit(raw: Any, field: str, dimension: str, example: str) -> tuple[float, str, Any]:
    """(magnitude, unit text, what to show in messages) of '41.8 mm' or {value: 41.8, unit: mm}."""
    if isinstance(raw, dict):
        extra = set(raw) - {"value", "unit"}
        if extra or "value" not in raw or "unit" not in raw:
            raise GearSetError(field, f"{_show(raw)} is not a quantity: write '{example}' or {{value: ..., unit: ...}}")
        value, unit = raw["value"], raw["unit"]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise GearSetError(field, f"value {_show(value)} is not a number: write e.g. {{value: 41.8, unit: mm}}")
        if not isinstance(unit, str) or not unit.strip():
            raise GearSetError(field, f"unit {_show(unit)} is not a unit name: write e.g. {{value: 41.8, unit: mm}}")
        shown = f"{value!r} {unit}"
        magnitude, unit_text = _as_float(value), unit.strip()
        if not math.isfinite(magnitude):
            raise GearSetError(field, f"{shown!r} is not a finite number: write a finite value with its unit, e.g. '{example}'")
    elif isinstance(raw, bool) or raw is None:
        raise GearSetError(field, f"{_show(raw)} is not a quantity with a unit, e.g. '{example}'")
    elif isinstance(raw, (int, float)):
        if not math.isfinite(_as_float(raw)):
            raise GearSetError(
                field, f"{_show(raw)} is not a finite number: write a finite value with its unit, e.g. '{example}'"
            )
        raise GearSetError(field, f"{_show(raw)} has no unit: write it with its unit, e.g. '{example}'")
    elif not isinstance(raw, str):
        raise GearSetError(field, f"{_show(raw)} is not a quantity with a unit, e.g. '{example}'")
    else:
        shown = raw
        text = raw.strip().replace("µ", "u").replace("μ", "u")
        if text.lower() in RIGID_WORDS:
            raise GearSetError(
                field,
                f"{_show(raw)} is allowed only for the supports of sun, ring and carrier (where it grounds the DOF); "
                f"here give a finite {dimension} such as '{example}' (for a very stiff element, a large one)",
            )
        if len(text) > _MAX_QUANTITY_TEXT:
            raise GearSetError(field, f"{_show(raw)} is not a quantity: too long; write a number and a unit, e.g. '{example}'")
        m = _MAGNITUDE.match(text)
        if not m:
            raise GearSetError(field, f"{_show(raw)} is not a quantity: write a number and its unit, e.g. '{example}'")
        magnitude = float(m.group())
        unit_text = text[m.end() :].strip()
        if not math.isfinite(magnitude):
            raise GearSetError(
                field, f"{_show(raw)} is not a finite number: write a finite value with its unit, e.g. '{example}'"
            )
        if not unit_text:
            raise GearSetError(field, f"{_show(raw)} has no unit: write it with its unit, e.g. '{example}'")
    return magnitude, unit_text, shown


def _unit_error(problem: UnitProblem, field: str, shown: Any, dimension: str, example: str) -> GearSetError:
    """The message for a unit that units.to_si refused."""
    si = DIMENSIONS[dimension][0]
    reason = {
        "unknown": f"has an unknown unit ({problem.detail}); e.g. '{example}'",
        "not_angle": f"is not an angle: use rad or deg, e.g. '{example}'",
        "dimensionless": f"has no unit: write it with its unit, e.g. '{example}'",
        "wrong": f"has the wrong unit: expected a {dimension} such as '{example}' (SI: {si})",
        "convert": f"cannot be converted to {si} ({problem.detail}); e.g. '{example}'",
    }[problem.kind]
    return GearSetError(field, f"{_show(shown)} {reason}")


# --------------------------------------------------------------------------------------
# Reading helpers: each names the field on failure
# --------------------------------------------------------------------------------------


def _yaml_hint(raw: Any) -> str:
    """YAML 1.1 reads yes/no/on/off as booleans and 2024-01-31 as a date: say so."""
    if isinstance(raw, bool):
        return " (YAML reads an unquoted yes/no/on/off/true/false as a boolean: quote it)"
    if type(raw).__name__ in ("date", "datetime"):
        return " (YAML reads an unquoted date as a date: quote it)"
    return ""


class _Reader:
    """Walks one mapping of the file, recording which keys were used."""

    def __init__(self, data: Any, path: str, allowed: dict[str, bool]):
        self.path = path
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise GearSetError(
                path or "(top level)",
                f"expected a mapping of keys ({', '.join(list(allowed)[:4])}, ...), got {_kind(data)} {_show(data)}",
            )
        self.data = data
        unknown = [k for k in data if k not in allowed]
        if unknown:
            key = unknown[0]
            import difflib  # only for a mistake (start-up)

            close = difflib.get_close_matches(str(key), list(allowed), n=1, cutoff=0.5)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise GearSetError(self.at(key), f"unknown key{hint} (allowed here: {', '.join(sorted(allowed))})")
        for key, required in allowed.items():
            if required and key not in data:
                hint = _REQUIRED_HINTS.get(
                    key, "a mapping of keys, as in config/sondkar_kahraman_2013.yaml" if key in _SECTIONS else ""
                )
                raise GearSetError(self.at(key), f"missing: this field is required{f' ({hint})' if hint else ''}")

    def at(self, key: Any) -> str:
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
        example: str | None = None,
    ) -> float:
        field = self.at(key)
        example = example or DIMENSIONS[dimension][1]
        if not self.has(key):
            if default is None:
                raise GearSetError(field, f"missing: this field is required (a {dimension} such as '{example}')")
            return default
        raw = self.data[key]
        if allow_rigid and isinstance(raw, str) and raw.strip().lower() in RIGID_WORDS + ("inf",):
            return math.inf
        try:
            value = parse_quantity(raw, field, dimension, example)
            _check_range(field, raw, value, low, high, low_inclusive, dimension, example)
        except GearSetError as exc:
            if allow_rigid:
                raise GearSetError(exc.field, f"{exc.reason}; or 'rigid'") from None
            raise
        return value

    def integer(self, key: str, *, low: int, high: int, default: int | None = None) -> int:
        field = self.at(key)
        if not self.has(key):
            if default is None:
                raise GearSetError(field, f"missing: this field is required (a whole number, {low} to {high})")
            return default
        raw = self.data[key]
        if isinstance(raw, bool) or not isinstance(raw, int):
            if isinstance(raw, float) and raw.is_integer():
                raw = int(raw)
            else:
                raise GearSetError(field, f"{_show(raw)} is not a whole number (allowed: {low} to {high}){_yaml_hint(raw)}")
        if not low <= raw <= high:
            raise GearSetError(field, f"{_show(raw)} is out of range (allowed: {low} to {high})")
        return raw

    def choice(self, key: str, options: tuple[str, ...], default: str | None = None) -> str:
        field = self.at(key)
        if not self.has(key):
            if default is None:
                raise GearSetError(field, f"missing: one of {', '.join(options)}")
            return default
        raw = self.data[key]
        text = str(raw).strip().lower() if isinstance(raw, str) else None
        if text not in options:
            import difflib

            close = difflib.get_close_matches(text, options, n=1, cutoff=0.4) if text else []
            hint = f"; did you mean '{close[0]}'?" if close else _yaml_hint(raw)
            raise GearSetError(field, f"{_show(raw)} is not allowed (allowed: {', '.join(options)}){hint}")
        return text

    def boolean(self, key: str, default: bool) -> bool:
        if not self.has(key):
            return default
        raw = self.data[key]
        if not isinstance(raw, bool):
            raise GearSetError(self.at(key), f"{_show(raw)} is not allowed (allowed: true, false)")
        return raw

    def text(self, key: str, default: str | None = None) -> str:
        if not self.has(key):
            if default is None:
                raise GearSetError(self.at(key), "missing: this field is required (a text)")
            return default
        raw = self.data[key]
        if not isinstance(raw, (str, int, float)) or isinstance(raw, bool):
            raise GearSetError(self.at(key), f"{_show(raw)} is not a text{_yaml_hint(raw)}")
        return str(raw)

    def sub(self, key: str, allowed: dict[str, bool]) -> _Reader:
        return _Reader(self.data.get(key), self.at(key), allowed)


#: what a required key holds, for the "missing" message
_REQUIRED_HINTS = {
    "name": "a text",
    "count": "a whole number, 1 to 64",
    "teeth": "a whole number",
    "face_width": "a length such as '30 mm'",
    "normal_module": "a length such as '1.81 mm'",
    "helix_angle": "an angle such as '21.5 deg'",
    "normal_pressure_angle": "an angle such as '22.5 deg'",
    "radial": "a stiffness such as '100 N/um'",
    "axial": "a stiffness such as '23 N/um'",
    "tilt": "a rotational stiffness such as '5e6 N*m/rad'",
    "sun_planet_stiffness": "a stiffness such as '564 N/um', a list per planet, or {left: [...], right: [...]}",
    "ring_planet_stiffness": "a stiffness such as '531 N/um', a list per planet, or {left: [...], right: [...]}",
    "sun_planet": "a list of harmonics [{amplitude: 0.405 um, phase: -0.769 rad}, ...]",
    "ring_planet": "a list of harmonics [{amplitude: 0.483 um, phase: -0.709 rad}, ...]",
    "amplitude": "a length such as '0.405 um'",
    "phase": "an angle such as '-0.769 rad'",
    "model": "modal or proportional",
    "youngs_modulus": "a pressure such as '206.8 GPa'",
    "poisson_ratio": "a number such as 0.3",
    "density": "a density such as '7850 kg/m^3'",
    "diametral_inertia": "an inertia such as '0.002 kg*m^2'",
    "polar_inertia": "an inertia such as '0.004 kg*m^2'",
    "side": "a mapping {mass: ..., diametral_inertia: ..., polar_inertia: ...}",
    "outer": "a length such as '75 mm'",
    "inner": "a length such as '30 mm'",
    "left": "a stiffness or a list per planet",
    "right": "a stiffness or a list per planet",
}
_SECTIONS = {
    "planets",
    "tooth_geometry",
    "sun",
    "planet",
    "ring",
    "carrier",
    "planet_bearing",
    "meshes",
    "transmission_error",
    "damping",
    "support",
}


def _kind(data: Any) -> str:
    names = {list: "a list", str: "a text", int: "a number", float: "a number", bool: "a boolean"}
    return names.get(type(data), type(data).__name__)


def _allowed_text(low, high, low_inclusive, dimension) -> str:
    """'more than 0 kg and at most 1e+05 kg', in degrees for angles."""
    unit, scale = ("deg", 180.0 / math.pi) if dimension == "angle" else (DIMENSIONS[dimension][0], 1.0)
    parts = []
    if low is not None:
        parts.append(f"{'at least' if low_inclusive else 'more than'} {low * scale:g} {unit}")
    if high is not None:
        parts.append(f"at most {high * scale:g} {unit}")
    return " and ".join(parts)


def _check_range(field, raw, value, low, high, low_inclusive, dimension, example=None):
    """GearSetError naming the value and the allowed range if value is outside it (NaN is outside)."""
    if low is None and high is None:
        return
    too_small = low is not None and not (value >= low if low_inclusive else value > low)
    too_large = high is not None and not value <= high
    if too_small or too_large:
        allowed = _allowed_text(low, high, low_inclusive, dimension)
        what = "too small" if too_small else "too large"
        example = example or DIMENSIONS[dimension][1]
        raise GearSetError(field, f"{_show(raw)} is {what} (allowed: {allowed}; e.g. '{example}')")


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
    "transmission_error": False,  # needed by the forced response, not by the modes (MissingSection)
    "damping": False,
    "model": False,
    "uncertainty": False,  # distributions of values of this file (studies/: gear-dynamics uncertainty)
    "provenance": False,  # free text/mapping written by gear-dynamics calibrate; not read
}
GEAR_KEYS = {
    "teeth": True,
    "base_radius": False,
    "mass": False,  # required unless nodes: gives the node masses (_body)
    "face_width": False,
    "gap": False,
    "connecting_structure": False,
    "material": False,
    "nodes": False,
    "support": False,
    "inertia_diameters": False,
}
CARRIER_KEYS = {
    "mass": False,
    "pin_radius": False,
    "connecting_structure": False,
    "material": False,
    "nodes": False,
    "support": True,
    "inertia_diameters": False,
    "face_width": False,
}
MESH_KEYS = {
    "sun_planet_stiffness": True,
    "ring_planet_stiffness": True,
    "stiffness_basis": False,
    "contact_point": False,
    "line_of_action_helix": False,
}
STRUCTURE_KEYS = {"outer_diameter": False, "inner_diameter": False, "length": False, "rigid": False, "distributed_mass": False}
SUPPORT_KEYS = {d: False for d in NODE_DOFS}


def load_gearset(path: str | Path | None = None, overrides: dict | None = None) -> GearSet:
    """Read a gear-set YAML file (default: the built-in paper example).

    ``overrides`` replaces values after reading, with dotted keys as in the file, e.g.
    ``{"transmission_error.stagger": "3.14159 rad"}``; they are validated the same way.
    """
    p = Path(path).expanduser() if path is not None else example_path()
    source = str(p)
    return parse_gearset(_read_file(p, source), source=source, overrides=overrides)


def read_gearset_yaml(path: str | Path | None = None) -> Any:
    """The parsed YAML of a gear-set file, read as load_gearset reads it (regular files of at
    most 1 MiB, safe tags only); GearSetError if it cannot be read or parsed."""
    p = Path(path).expanduser() if path is not None else example_path()
    try:
        return _load_yaml(_read_file(p, str(p)))
    except yaml.YAMLError as exc:
        raise _yaml_error(exc).with_source(str(p)) from None


def _read_file(p: Path, source: str) -> bytes:
    """The bytes of a regular file of at most MAX_FILE_BYTES; GearSetError otherwise (never blocks on a FIFO)."""

    def fail(why: str) -> GearSetError:
        return GearSetError("", f"cannot read gear-set file: {why}", source)

    try:
        st = os.stat(p)
    except OSError as exc:
        why = exc.strerror or str(exc)
        if isinstance(exc, FileNotFoundError):
            why += f" (looked for {p.absolute()})"
        raise fail(why) from None
    except ValueError as exc:  # an embedded NUL character
        raise fail(f"the path is not usable ({exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise fail("it is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        kind = (
            "a character device"
            if stat.S_ISCHR(st.st_mode)
            else "a block device"
            if stat.S_ISBLK(st.st_mode)
            else "a FIFO"
            if stat.S_ISFIFO(st.st_mode)
            else "a socket"
            if stat.S_ISSOCK(st.st_mode)
            else "not a regular file"
        )
        raise fail(f"it is {kind}, not a regular file")
    too_big = f"it is larger than {MAX_FILE_BYTES} bytes (1 MiB), far more than a gear-set file needs"
    if st.st_size > MAX_FILE_BYTES:
        raise fail(too_big)
    try:
        with open(p, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise fail(exc.strerror or str(exc)) from None
    if len(data) > MAX_FILE_BYTES:
        raise fail(too_big)
    return data


class _GearSetLoader(yaml.SafeLoader):
    """PyYAML's SafeLoader (plain data only), used through :func:`_load_yaml`, which checks
    every node of the composed document before constructing anything."""


class _FastGearSetLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """The same on libyaml's parser where PyYAML has it (pip's wheels and the distributions'
    packages do): the same nodes, ~10x faster (a gear-set file in 5 ms instead of 60-90 ms of
    the node's start-up). Its error messages are vaguer ("found character that cannot start
    any token"), so a file it refuses is read again by the pure-Python loader for the message."""


_MERGE_TAG = "tag:yaml.org,2002:merge"
_SAFE_TAGS = frozenset(tag for tag in _GearSetLoader.yaml_constructors if tag is not None)


def _short_tag(tag: str) -> str:
    return "!!" + tag[len("tag:yaml.org,2002:") :] if tag.startswith("tag:yaml.org,2002:") else tag


def _line(node) -> str:
    return f"line {node.start_mark.line + 1}"


def _load_yaml(data: bytes) -> Any:
    """yaml.safe_load, plus: tags outside the safe set, keys given twice and values that
    their tag cannot construct (``!!int x``) are GearSetErrors naming the dotted path."""
    try:
        return _load_yaml_with(_FastGearSetLoader, data)
    except (yaml.YAMLError, GearSetError, UnicodeDecodeError, RecursionError):
        pass
    return _load_yaml_with(_GearSetLoader, data)  # refuses it again, with the pure-Python loader's message


def _load_yaml_with(loader_class, data: bytes) -> Any:
    loader = loader_class(data)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_nodes(loader, node)
        return loader.construct_document(node)
    finally:
        loader.dispose()


def _check_nodes(loader: _GearSetLoader, root) -> None:
    seen_nodes: set[int] = set()  # aliases: every node once (an alias bomb is a small graph)
    stack = [(root, "", 0)]
    while stack:
        node, path, depth = stack.pop()
        if id(node) in seen_nodes:
            continue
        if depth > MAX_NESTING:  # (the pure-Python parser would stop on RecursionError; libyaml's may not)
            raise GearSetError("", "nested too deeply to be a gear-set file")
        seen_nodes.add(id(node))
        where = path or "(top level)"
        if node.tag not in _SAFE_TAGS:
            raise GearSetError(
                where,
                f"the tag {_short_tag(node.tag)!r} ({_line(node)}) is not allowed: a gear-set file is plain YAML data "
                "(mappings, lists, numbers, text); it is read with safe loading, which constructs no objects",
            )
        if isinstance(node, yaml.ScalarNode):
            try:
                loader.construct_object(node)  # cached: construct_document reuses it
            except (ValueError, TypeError, KeyError, ArithmeticError, yaml.YAMLError) as exc:
                raise GearSetError(
                    where, f"{node.value!r} ({_line(node)}) cannot be read as {_short_tag(node.tag)}: {exc}"
                ) from None
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((item, f"{path}[{i}]", depth + 1) for i, item in reversed(list(enumerate(node.value))))
        elif isinstance(node, yaml.MappingNode):
            first: dict[tuple, Any] = {}
            children = []
            for key_node, value_node in node.value:
                if key_node.tag == _MERGE_TAG:  # <<: *defaults
                    children.append((value_node, path, depth + 1))
                    continue
                if not isinstance(key_node, yaml.ScalarNode):
                    raise GearSetError(where, f"a key at {_line(key_node)} is a {key_node.id}: keys must be plain names")
                name = key_node.value
                dotted = f"{path}.{name}" if path else name
                ident = (key_node.tag, name)
                if ident in first:
                    raise GearSetError(
                        dotted,
                        f"duplicate key: given at {_line(first[ident])} and again at {_line(key_node)}; "
                        "give each key once (YAML would silently keep the last)",
                    )
                first[ident] = key_node
                children.append((key_node, where, depth + 1))
                children.append((value_node, dotted, depth + 1))
            stack.extend(reversed(children))


def _yaml_error(exc: yaml.YAMLError) -> GearSetError:
    if isinstance(exc, yaml.reader.ReaderError):
        char = exc.character[0] if isinstance(exc.character, bytes) else exc.character
        if exc.encoding != "unicode":  # a decoding error: exc.character is the offending byte
            what = f"byte 0x{char:02x} at position {exc.position} is not valid {exc.encoding} ({exc.reason})"
            return GearSetError("", f"not a UTF-8 text file: {what}; save the gear-set file as UTF-8")
        return GearSetError("", f"character #x{char:04x} at position {exc.position} is not allowed in YAML (a control character)")
    mark = getattr(exc, "problem_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "unknown place"
    problem = getattr(exc, "problem", None) or str(exc)
    context = getattr(exc, "context", None)
    if not context:
        detail = problem
    elif str(context).startswith("while"):
        detail = f"{problem} ({context})"
    else:
        detail = f"{context}, {problem}"
    return GearSetError("", f"YAML syntax error at {where}: {detail}")


def parse_gearset(data_bytes: bytes | str, source: str = "<string>", overrides: dict | None = None) -> GearSet:
    """A GearSet from the text of a gear-set file; GearSetError (naming ``source``) if it is not usable."""
    if isinstance(data_bytes, str):
        data_bytes = data_bytes.encode("utf-8", errors="surrogatepass")
    if len(data_bytes) > MAX_FILE_BYTES:
        raise GearSetError("", f"larger than {MAX_FILE_BYTES} bytes (1 MiB), far more than a gear-set file needs", source)
    try:
        data = _load_yaml(data_bytes)
    except GearSetError as exc:
        raise exc.with_source(source) from None
    except yaml.YAMLError as exc:
        raise _yaml_error(exc).with_source(source) from None
    except RecursionError:
        raise GearSetError("", "nested too deeply to be a gear-set file", source) from None
    if data is None:
        raise GearSetError(
            "(top level)", "the file is empty (or only comments): a gear set is a mapping with name:, planets:, sun:, ...", source
        )
    if not isinstance(data, dict):
        raise GearSetError(
            "(top level)", f"expected a mapping of keys (name:, planets:, sun:, ...), got {_kind(data)} {_show(data)}", source
        )
    for key, value in (overrides or {}).items():
        _set_dotted(data, key, value)
    try:
        return _resolve(data, source, data_bytes)
    except GearSetError as exc:
        raise exc.with_source(source) from None
    except RecursionError:  # a self-referencing alias (&a [*a]) shown in a message
        raise GearSetError("", "a value refers to itself (recursive YAML alias)", source) from None


def _set_dotted(data: dict, key: str, value: Any) -> None:
    """data[a][b][c] = value for key "a.b.c"; copies each mapping on the way (YAML aliases share them)."""
    node = data
    parts = key.split(".")
    for part in parts[:-1]:
        node[part] = dict(node[part]) if isinstance(node.get(part), dict) else {}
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
        raise GearSetError(m.at("poisson_ratio"), f"{_show(nu_raw)} is not allowed: a number between -1 and 0.5 (e.g. 0.3)")
    rho = m.quantity("density", "density", low=10.0, high=3e4)
    return Material(e, e / (2 * (1 + float(nu_raw))), rho)


def _support(r: _Reader, member: str, held: bool, notes: list[str]) -> np.ndarray:
    """Middle-node support stiffness, Eq. (17h); 'rigid' grounds the DOF. Warnings go to ``notes``."""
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
            s.at("theta_z"),
            f"'rigid' holds the {member} against rotation, but operation.held_member is not {member} "
            f"(allowed: a rotational stiffness such as '5e6 N*m/rad', or operation.held_member: {member})",
        )
    if held and values[5] == 0.0:  # a free-free set (as on bungees in a modal test) is a use: say it, once
        notes.append(
            f"{s.at('theta_z')}: {_show(s.raw('theta_z'))} leaves the held {member} free to rotate: the model gets one more "
            f"rigid-body mode (a free set); speeds and the Campbell diagram still take the {member} as held "
            f"(for a held {member} leave theta_z out or write 'rigid', or a torsional stiffness > 0)"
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


def _massless_middle(r: _Reader, name: str, middle: NodeInertia, where: str) -> None:
    """A flexible connecting structure whose own mass is left out needs mass and inertia at its middle node."""
    if min(middle.mass, middle.diametral_inertia, middle.polar_inertia) > 0.0:
        return
    raise GearSetError(
        where,
        f"the {name}'s flexible connecting structure carries no mass (distributed_mass: false) and its middle node has "
        f"mass {middle.mass:g} kg, inertias {middle.diametral_inertia:g}/{middle.polar_inertia:g} kg*m^2: the mass matrix "
        "would be singular (allowed: distributed_mass: true, connecting_structure: rigid, or nodes.middle with "
        "mass, diametral_inertia and polar_inertia > 0)",
    )


#: a member's mass given beside nodes: must agree with the nodes' total to this fraction
MASS_AGREEMENT = 0.01


def _refuse_unused(reader: _Reader, keys: tuple[str, ...], why: str) -> None:
    """A key that the member's description makes meaningless is an error, not silently ignored."""
    for key in keys:
        if reader.has(key):
            raise GearSetError(reader.at(key), f"has no effect here: {why} (allowed: leave it out)")


def _connecting_structure(r: _Reader) -> tuple[_Reader, bool]:
    """The connecting_structure mapping (or the word 'rigid') and whether it is rigid."""
    raw = r.raw("connecting_structure")
    rigid_keyword = isinstance(raw, str) and raw.strip().lower() == "rigid"
    if isinstance(raw, str) and not rigid_keyword:
        raise GearSetError(
            r.at("connecting_structure"),
            f"{_show(raw)} is not allowed: 'rigid' or a mapping with outer_diameter, inner_diameter",
        )
    cs = _Reader({} if rigid_keyword else raw, r.at("connecting_structure"), STRUCTURE_KEYS)
    return cs, rigid_keyword or cs.boolean("rigid", False)


def _inertia_radii(r: _Reader, side_radii: tuple[float, float]) -> tuple[float, float]:
    if not r.has("inertia_diameters"):
        return side_radii
    d = r.sub("inertia_diameters", {"outer": True, "inner": True})
    radii = (
        d.quantity("outer", "length", **LENGTH) / 2,
        d.quantity("inner", "length", low=0.0, high=20.0, low_inclusive=True) / 2,
    )
    if radii[1] >= radii[0]:
        raise GearSetError(d.at("inner"), f"{2 * radii[1] * 1e3:g} mm must be smaller than outer {2 * radii[0] * 1e3:g} mm")
    return radii


def _structure_diameters(cs: _Reader, default_outer: float) -> tuple[float, float]:
    outer = cs.quantity("outer_diameter", "length", default=default_outer, **LENGTH)
    inner = cs.quantity("inner_diameter", "length", default=0.0, low=0.0, high=20.0, low_inclusive=True)
    if inner >= outer:
        raise GearSetError(cs.at("inner_diameter"), f"{inner * 1e3:g} mm must be smaller than outer_diameter {outer * 1e3:g} mm")
    return outer, inner


def _body(r: _Reader, name: str, side_radii: tuple[float, float], length: float, face_width: float, annulus_width: float) -> Body:
    """One member: connecting structure (Fig. 5) and the mass split between its nodes.

    Unless node inertias are given, the member's total mass is partitioned as the paper
    describes: the connecting structure is a beam with its own consistent mass, and the
    rest is split equally between the left and right halves, each a uniform annulus of the
    side radii and the face width. A rigid connection keeps the same partition, with the
    connecting structure's mass lumped at the middle node. A rigid member without
    connecting-structure diameters (a carrier) is one rigid annulus of ``annulus_width`` at the
    middle node.
    """
    material = _material(r, "material")
    cs, rigid = _connecting_structure(r)
    length = cs.quantity("length", "length", default=length, **LENGTH)
    explicit = _node_inertias(r)
    if explicit is not None:
        return _body_from_nodes(r, name, cs, rigid, length, material, explicit, side_radii)
    if not r.has("mass"):
        raise GearSetError(r.at("mass"), "missing: this field is required (a mass such as '2.4 kg'), unless nodes: gives them")
    total = r.quantity("mass", "mass", **MASS)
    radii = _inertia_radii(r, side_radii)
    if rigid and not cs.has("outer_diameter"):
        why = f"the {name} is one rigid annulus (connecting_structure: rigid without outer_diameter): nothing of it bends"
        _refuse_unused(cs, ("inner_diameter", "distributed_mass"), f"{why} and its mass is the given mass")
        _refuse_unused(r, ("material",), why)
        structure = ConnectingStructure(2 * radii[0], 2 * radii[1], length, material, rigid=True, distributed_mass=False)
        zero = NodeInertia(0.0, 0.0, 0.0)
        return Body(name, zero, _annulus_inertia(total, radii[0], radii[1], annulus_width), structure, total)
    if not cs.has("outer_diameter"):
        raise GearSetError(
            cs.at("outer_diameter"),
            "missing: the connecting structure needs outer_diameter and inner_diameter (Fig. 5), "
            "or write connecting_structure: rigid",
        )
    outer, inner = _structure_diameters(cs, 2 * radii[0])
    structure = ConnectingStructure(
        outer, inner, length, material, rigid=rigid, distributed_mass=cs.boolean("distributed_mass", True)
    )
    if not rigid and not structure.distributed_mass:
        _massless_middle(r, name, NodeInertia(0.0, 0.0, 0.0), cs.at("distributed_mass"))
    beam_mass = structure.mass if structure.distributed_mass else 0.0
    side_mass = (total - beam_mass) / 2.0
    if side_mass <= 0.0:
        raise GearSetError(
            r.at("connecting_structure"),
            f"its mass {beam_mass:.3g} kg (diameters {outer * 1e3:g}/{inner * 1e3:g} mm, length {length * 1e3:g} mm) "
            f"is not less than the {name}'s mass {total:g} kg (allowed: a connecting structure lighter than the {name}: "
            "smaller outer_diameter, larger inner_diameter, or nodes: given explicitly)",
        )
    side = _annulus_inertia(side_mass, radii[0], radii[1], face_width)
    middle = NodeInertia(0.0, 0.0, 0.0)
    if rigid and structure.distributed_mass:
        middle = _annulus_inertia(beam_mass, outer / 2, inner / 2, length)
        structure = replace(structure, distributed_mass=False)
    return Body(name, side, middle, structure, total)


def _body_from_nodes(
    r: _Reader, name: str, cs: _Reader, rigid: bool, length: float, material: Material, explicit, side_radii
) -> Body:
    """A member whose node masses and inertias the file gives (nodes:): its mass is theirs."""
    _refuse_unused(r, ("inertia_diameters",), "nodes: gives the inertias")
    if name == "carrier":
        _refuse_unused(r, ("face_width",), "nodes: gives the carrier's inertias")
    side, middle = explicit["side"], explicit["middle"]
    if rigid:
        why = "a rigid connecting structure with nodes: the nodes carry all the mass and nothing bends"
        _refuse_unused(cs, ("outer_diameter", "inner_diameter", "distributed_mass"), why)
        _refuse_unused(r, ("material",), why)
        structure = ConnectingStructure(2 * side_radii[0], 0.0, length, material, rigid=True, distributed_mass=False)
        beam = 0.0
    else:
        outer, inner = _structure_diameters(cs, 2 * side_radii[0])
        structure = ConnectingStructure(outer, inner, length, material, distributed_mass=cs.boolean("distributed_mass", False))
        if not structure.distributed_mass:
            _massless_middle(r, name, middle, r.at("nodes.middle"))
        beam = structure.mass if structure.distributed_mass else 0.0
    total = 2 * side.mass + middle.mass + beam
    if r.has("mass"):
        given = r.quantity("mass", "mass", **MASS)
        if abs(given - total) > MASS_AGREEMENT * total:
            beam_text = f" + {beam:.4g} kg (connecting structure)" if beam else ""
            raise GearSetError(
                r.at("mass"),
                f"{_show(r.raw('mass'))} disagrees with nodes: 2 x {side.mass:g} kg (side) + {middle.mass:g} kg (middle)"
                f"{beam_text} = {total:.4g} kg (allowed: within {MASS_AGREEMENT:.0%} of that, or leave mass out: with "
                "nodes: the member's mass is theirs)",
            )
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
        _check_range(where, value, v, MESH_STIFFNESS["low"], MESH_STIFFNESS["high"], False, "stiffness")
        return v

    def per_planet(value, where):
        if isinstance(value, list):
            if len(value) != n_planets:
                raise GearSetError(
                    where,
                    f"has {len(value)} values but planets.count is {n_planets} (allowed: one value, or a list of {n_planets})",
                )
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
        raise GearSetError(field, f"{_show(raw)} is not a list of harmonics [{{amplitude: 0.405 um, phase: -0.769 rad}}, ...]")
    if len(raw) > MAX_HARMONICS:
        raise GearSetError(field, f"has {len(raw)} harmonics (allowed: 1 to {MAX_HARMONICS})")
    out = []
    for i, h in enumerate(raw):
        hr = _Reader(h, f"{field}[{i}]", {"amplitude": True, "phase": True})
        out.append(
            Harmonic(
                hr.quantity("amplitude", "length", low=0.0, high=1e-3, low_inclusive=True, example="0.405 um"),
                hr.quantity("phase", "angle", low=-1e3, high=1e3, example="-0.769 rad"),
            )
        )
    return tuple(out)


#: an angle is assemblable when it is this close to a multiple of 360/(Z_s + Z_r), in multiples:
#: angles written to 4 decimals of a degree pass for up to ~3000 teeth
ASSEMBLY_TOLERANCE = 1e-4


def _planet_angles(r: _Reader, z_sun: int, z_ring: int, pin_radius: float, planet_tip_radius: float) -> np.ndarray:
    p = r.sub("planets", {"count": True, "angles": False, "check_assembly": False})
    n = p.integer("count", low=1, high=64)
    if not p.has("angles"):
        angles = 2 * np.pi * np.arange(n) / n
    else:
        raw = p.raw("angles")
        if not isinstance(raw, list):
            raise GearSetError(p.at("angles"), f"{_show(raw)} is not a list of angles like ['0 deg', '90 deg', ...]")
        if len(raw) != n:
            raise GearSetError(p.at("angles"), f"has {len(raw)} angles but count is {n} (allowed: {n} angles, one per planet)")
        angles = np.array([parse_quantity(a, f"{p.at('angles')}[{i}]", "angle") for i, a in enumerate(raw)])
    wrapped = np.mod(angles - angles[0], 2 * np.pi)
    _check_planets_apart(p, angles, wrapped, pin_radius, planet_tip_radius)
    if p.boolean("check_assembly", True) and n > 1:
        _check_assembly(p, angles, wrapped, z_sun, z_ring)
    return np.asarray(angles - angles[0], dtype=float)


def _check_planets_apart(p: _Reader, angles, wrapped, pin_radius: float, planet_tip_radius: float) -> None:
    """Neighbouring planets: distinct, and their centre distance more than a tip diameter."""
    n = len(angles)
    order = np.argsort(wrapped, kind="stable")
    # overlap: the centre distance between neighbouring planets must exceed a tip diameter
    min_gap = 2 * np.degrees(np.arcsin(min(1.0, planet_tip_radius / pin_radius)))
    for a, b in zip(order, np.roll(order, -1), strict=True):
        if n < 2:
            break
        a, b = sorted((int(a), int(b)))
        gap = abs(np.mod(wrapped[b] - wrapped[a] + np.pi, 2 * np.pi) - np.pi)
        chord = 2 * pin_radius * np.sin(gap / 2)
        if gap < 1e-9:
            raise GearSetError(
                p.at("angles"),
                f"planets {a + 1} and {b + 1} are at the same angle {np.degrees(angles[a]):g} deg "
                f"(allowed: distinct angles, at least {min_gap:.2f} deg apart)",
            )
        if chord < 2 * planet_tip_radius:
            raise GearSetError(
                p.at("angles"),
                f"planets {a + 1} and {b + 1} overlap: {np.degrees(gap):.2f} deg apart, "
                f"less than the {min_gap:.2f} deg their tip circles need",
            )


def _check_assembly(p: _Reader, angles, wrapped, z_sun: int, z_ring: int) -> None:
    """Planet angles at multiples of 360/(Z_s + Z_r) from planet 1, so that the teeth mesh."""
    n = len(angles)
    step = 2 * np.pi / (z_sun + z_ring)
    k = wrapped / step
    bad = np.flatnonzero(np.abs(k - np.round(k)) > ASSEMBLY_TOLERANCE)
    if bad.size and not p.has("angles"):
        total = z_sun + z_ring
        counts = [c for c in range(2, 65) if total % c == 0]
        raise GearSetError(
            p.at("count"),
            f"{n} equally spaced planets cannot be assembled with {z_sun} sun and {z_ring} ring teeth: "
            f"{z_sun} + {z_ring} = {total} is not a multiple of {n} (allowed: a count that divides {total}"
            f"{' (' + ', '.join(map(str, counts)) + ')' if counts else ''}, planets.angles at multiples of "
            f"{np.degrees(step):.4f} deg, or planets.check_assembly: false)",
        )
    if bad.size:
        i = int(bad[0])
        # the two assemblable angles either side of the one written, in the same turn as it
        lo = np.degrees(angles[i] + (np.floor(k[i]) - k[i]) * step)
        hi = np.degrees(angles[i] + (np.ceil(k[i]) - k[i]) * step)
        raise GearSetError(
            f"{p.at('angles')}[{i}]",
            f"{np.degrees(angles[i]):g} deg cannot be assembled with {z_sun} sun and {z_ring} ring teeth: "
            f"planet angles must be multiples of 360/({z_sun}+{z_ring}) = {np.degrees(step):.4f} deg from planet 1; "
            f"nearest: {lo:.10g} deg or {hi:.10g} deg (or set planets.check_assembly: false)",
        )


#: operating pressure angles a gear set can have
PRESSURE_ANGLE_RANGE = (np.radians(5.0), np.radians(45.0))


def _check_pin_radius(pin, pin_given, base, carrier, ring, geo, transverse_pressure) -> None:
    """r_c cos φ_sp = r_s + r_p and r_c cos φ_rp = r_r - r_p need 5 deg < φ < 45 deg at both meshes."""
    lo, hi = PRESSURE_ANGLE_RANGE
    sums = {"sun-planet": base["sun"] + base["planet"], "ring-planet": base["ring"] - base["planet"]}
    for what, b in sums.items():
        c = b / pin
        if np.cos(hi) < c < np.cos(lo):
            continue
        if c < 1:
            angle = f"{np.degrees(np.arccos(c)):.1f} deg"
        else:
            names = "sun + planet" if what == "sun-planet" else "ring - planet"
            angle = f"none (it is not more than the {b * 1e3:g} mm of the {names} base radii)"
        if pin_given:
            pin_lo = max(sums.values()) / np.cos(lo)
            pin_hi = min(sums.values()) / np.cos(hi)
            allowed = f"{pin_lo * 1e3:.2f} to {pin_hi * 1e3:.2f} mm" if pin_lo < pin_hi else "none: the base radii do not fit"
            raise GearSetError(
                carrier.at("pin_radius"),
                f"{pin * 1e3:g} mm gives a {what} operating pressure angle of {angle} "
                f"(allowed: a pin radius of {allowed}, i.e. 5 to 45 deg at both meshes)",
            )
        if what == "sun-planet":
            raise GearSetError(
                geo.path,
                f"the transverse pressure angle {np.degrees(transverse_pressure):.1f} deg (from normal_pressure_angle and "
                "helix_angle) is more than 45 deg (allowed: 5 to 45 deg)",
            )
        b_planet = base["planet"]
        raise GearSetError(
            ring.at("base_radius"),
            f"{base['ring'] * 1e3:g} mm gives a ring-planet operating pressure angle of {angle} with the pin radius "
            f"{pin * 1e3:.2f} mm derived from the sun and planet base radii (allowed: "
            f"{(b_planet + pin * np.cos(hi)) * 1e3:.2f} to {(b_planet + pin * np.cos(lo)) * 1e3:.2f} mm, "
            "or give carrier.pin_radius)",
        )


def _resolve(data: dict, source: str, source_bytes: bytes) -> GearSet:
    """The GearSet a file describes: each section read by its own function below, in file order."""
    top = _Reader(data, "", TOP_KEYS)
    name = top.text("name")
    tooth = _tooth_geometry(top)
    torque, held, spin = _operation(top)
    sun, ring, carrier = top.sub("sun", GEAR_KEYS), top.sub("ring", GEAR_KEYS), top.sub("carrier", CARRIER_KEYS)
    planet = top.sub("planet", {k: v for k, v in GEAR_KEYS.items() if k != "support"})
    teeth = _teeth(sun, planet, ring)
    pitch, base, pin, phi_sp, phi_rp = _radii(tooth, teeth, sun, planet, ring, carrier)
    angles = _planet_angles(top, teeth["sun"], teeth["ring"], pin, pitch["planet"] + tooth.module)
    bodies = _bodies({"sun": sun, "planet": planet, "ring": ring, "carrier": carrier}, pitch, tooth.module, pin)
    notes: list[str] = []  # one WARN line each, once the file has loaded
    supports = {m: _support({"sun": sun, "ring": ring, "carrier": carrier}[m], m, held == m, notes) for m in MEMBERS}
    bearing = _planet_bearing(top)
    mesh = top.sub("meshes", MESH_KEYS)
    gearset = GearSet(
        name=name,
        source=source,
        source_bytes=source_bytes,
        planet_angles=angles,
        sun_teeth=teeth["sun"],
        planet_teeth=teeth["planet"],
        ring_teeth=teeth["ring"],
        normal_module=tooth.module,
        helix_angle=tooth.helix,
        normal_pressure_angle=tooth.pressure,
        sun_base_radius=base["sun"],
        planet_base_radius=base["planet"],
        ring_base_radius=base["ring"],
        carrier_pin_radius=pin,
        sun_planet_pressure_angle=phi_sp,
        ring_planet_pressure_angle=phi_rp,
        sun_torque_sign=1 if torque == "ccw" else -1,
        planet_spin_sign=1 if spin == "ccw" else -1,
        sun_left_hand=tooth.sun_hand,
        sun_planet_mesh_stiffness=_mesh_stiffness(mesh, "sun_planet_stiffness", len(angles)),
        ring_planet_mesh_stiffness=_mesh_stiffness(mesh, "ring_planet_stiffness", len(angles)),
        planet_bearing=bearing,
        supports=supports,
        held_member=held,
        bodies={"sun": bodies["sun"], "ring": bodies["ring"], "carrier": bodies["carrier"]},
        planet=bodies["planet"],
        excitation=_excitation(top, source),
        damping=parse_damping(top.raw("damping"), top.at("damping")) if top.has("damping") else _missing_damping(source),
        options=_options(top, mesh),
        uncertainty=parse_uncertainty(top.raw("uncertainty"), data),
    )
    for note in notes:
        log.warning("%s: %s", source, note)
    return gearset


@dataclass(frozen=True)
class _ToothGeometry:
    reader: _Reader
    module: float  # m, normal module
    helix: float  # rad, reference helix angle β
    pressure: float  # rad, normal pressure angle
    sun_hand: int  # +1: the sun's left side is right-handed

    @property
    def transverse_pressure(self) -> float:
        return float(np.arctan(np.tan(self.pressure) / np.cos(self.helix)))


def _tooth_geometry(top: _Reader) -> _ToothGeometry:
    geo = top.sub(
        "tooth_geometry",
        {"normal_module": True, "helix_angle": True, "normal_pressure_angle": True, "sun_left_side_hand": False},
    )
    return _ToothGeometry(
        geo,
        geo.quantity("normal_module", "length", low=5e-5, high=0.1, example="1.81 mm"),
        geo.quantity("helix_angle", "angle", low=0.0, high=np.radians(50), low_inclusive=True),
        geo.quantity("normal_pressure_angle", "angle", low=np.radians(5), high=np.radians(45)),
        1 if geo.choice("sun_left_side_hand", ("right", "left"), default="right") == "right" else -1,
    )


def _operation(top: _Reader) -> tuple[str, str, str]:
    """Sun torque direction, held member, planet spin (default: the sun drives, planets spin against it)."""
    op = top.sub("operation", {"sun_torque": False, "planet_spin": False, "held_member": False})
    torque = op.choice("sun_torque", ("ccw", "cw"), default="ccw")
    held = op.choice("held_member", MEMBERS, default="carrier")
    spin = op.choice("planet_spin", ("cw", "ccw"), default="cw" if torque == "ccw" else "ccw")
    return torque, held, spin


def _teeth(sun: _Reader, planet: _Reader, ring: _Reader) -> dict[str, int]:
    z = {
        "sun": sun.integer("teeth", low=3, high=2000),
        "planet": planet.integer("teeth", low=3, high=2000),
        "ring": ring.integer("teeth", low=6, high=5000),
    }
    if z["ring"] <= z["sun"] + z["planet"]:
        raise GearSetError(
            ring.at("teeth"),
            f"{z['ring']} is too few: an internal ring needs more than sun + planet = {z['sun'] + z['planet']} teeth",
        )
    return z


def _radii(tooth: _ToothGeometry, teeth: dict, sun: _Reader, planet: _Reader, ring: _Reader, carrier: _Reader):
    """Pitch and base radii (base defaults from module, helix and pressure angle), the pin radius and the
    operating pressure angles: r_c cos φ_sp = r_s + r_p, r_c cos φ_rp = r_r - r_p."""
    pitch = {k: tooth.module * z / (2 * np.cos(tooth.helix)) for k, z in teeth.items()}
    base = {}
    for key, reader in (("sun", sun), ("planet", planet), ("ring", ring)):
        base[key] = reader.quantity("base_radius", "length", default=pitch[key] * np.cos(tooth.transverse_pressure), **LENGTH)
        if not 0.5 * pitch[key] < base[key] <= 1.05 * pitch[key]:
            raise GearSetError(
                reader.at("base_radius"),
                f"{base[key] * 1e3:g} mm does not fit {reader.path}'s pitch radius {pitch[key] * 1e3:.2f} mm "
                f"(allowed: {0.5 * pitch[key] * 1e3:.1f} to {1.05 * pitch[key] * 1e3:.1f} mm)",
            )
    pin_given = carrier.has("pin_radius")
    pin_default = (base["sun"] + base["planet"]) / np.cos(tooth.transverse_pressure)
    pin = carrier.quantity("pin_radius", "length", default=pin_default, **LENGTH)
    _check_pin_radius(pin, pin_given, base, carrier, ring, tooth.reader, tooth.transverse_pressure)
    phi_sp = float(np.arccos((base["sun"] + base["planet"]) / pin))
    phi_rp = float(np.arccos((base["ring"] - base["planet"]) / pin))
    return pitch, base, pin, phi_sp, phi_rp


def _side_radii(key: str, reader: _Reader, pitch: dict, module: float) -> tuple[float, float]:
    """(outer, inner) radius of a gear's side annuli (Fig. 5): the ring from its pitch circle to D_o,
    the sun and planets from the bore D_b to the pitch circle."""
    structure, _ = _connecting_structure(reader)
    if key == "ring":
        outer = structure.quantity("outer_diameter", "length", default=2.2 * pitch["ring"], **LENGTH) / 2
        if outer <= pitch["ring"]:
            raise GearSetError(
                structure.at("outer_diameter"),
                f"{2 * outer * 1e3:g} mm is not larger than the ring's pitch diameter {2 * pitch['ring'] * 1e3:.2f} mm "
                "(allowed: an outer diameter D_o outside the ring's teeth, Fig. 5)",
            )
        return outer, pitch["ring"]
    bore = structure.quantity("inner_diameter", "length", default=0.0, low=0.0, high=20.0, low_inclusive=True) / 2
    tip = 2 * (pitch[key] + module)
    shaft = structure.quantity("outer_diameter", "length", default=0.0, **LENGTH)
    if shaft > tip:
        raise GearSetError(
            structure.at("outer_diameter"),
            f"{shaft * 1e3:g} mm is larger than the {key}'s tip diameter {tip * 1e3:.2f} mm "
            f"(allowed: up to {tip * 1e3:.2f} mm: the connecting structure lies inside the gear, Fig. 5)",
        )
    return pitch[key], bore


def _bodies(readers: dict[str, _Reader], pitch: dict, module: float, pin: float) -> dict[str, Body]:
    """Every member (Fig. 5). The face width and the gap between the helices set the length of the
    connecting structure (mid-face to mid-face), the same for every member so that the left and
    right mesh planes coincide; the carrier's side nodes sit in those planes too."""
    bodies = {}
    planes = None  # (field that set it, length)
    for key in ("sun", "planet", "ring"):
        reader = readers[key]
        fw = reader.quantity("face_width", "length", **LENGTH)
        gap = reader.quantity("gap", "length", default=0.0, low=0.0, high=20.0, low_inclusive=True)
        if planes is not None and abs(fw + gap - planes[1]) > 1e-9:
            raise GearSetError(
                reader.at("face_width"),
                f"face_width + gap = {(fw + gap) * 1e3:g} mm differs from {planes[0]} + gap = "
                f"{planes[1] * 1e3:g} mm (allowed: the same for every member, so that the left and right "
                "mesh planes of all members coincide)",
            )
        bodies[key] = _body(reader, key, _side_radii(key, reader, pitch, module), fw + gap, fw, fw + gap)
        planes = planes or (reader.at("face_width"), fw + gap)
    carrier = readers["carrier"]
    width = carrier.quantity("face_width", "length", default=planes[1], **LENGTH)
    radii = (pin + pitch["planet"], max(pin - pitch["planet"], 0.0))
    bodies["carrier"] = _body(carrier, "carrier", radii, planes[1], width, width)
    for key, body in bodies.items():
        if abs(body.connection.length - planes[1]) > 1e-9:
            raise GearSetError(
                readers[key].at("connecting_structure.length"),
                f"{body.connection.length * 1e3:g} mm differs from {planes[0]} + gap = {planes[1] * 1e3:g} mm: "
                "the left and right mesh planes of all members must coincide (allowed: leave it out, or the same)",
            )
    return bodies


def _planet_bearing(top: _Reader) -> PlanetBearing:
    b = top.sub("planet_bearing", {"radial": True, "tangential": False, "axial": True, "tilt": True})
    radial = b.quantity("radial", "stiffness", example="100 N/um", **STIFFNESS)
    return PlanetBearing(
        radial,
        b.quantity("tangential", "stiffness", default=radial, example="100 N/um", **STIFFNESS),
        b.quantity("axial", "stiffness", example="23 N/um", **STIFFNESS),
        b.quantity("tilt", "rotational stiffness", **ROT_STIFFNESS),
    )


def _options(top: _Reader, mesh: _Reader) -> Options:
    """The modelling choices where the paper is ambiguous (docs/model.md, "Interpretation")."""
    model = top.sub("model", {"beam_theory": False})
    return Options(
        mesh_contact=mesh.choice("contact_point", ("pitch_point", "base_circle"), default="pitch_point"),
        mesh_stiffness_basis=mesh.choice("stiffness_basis", ("normal", "transverse"), default="normal"),
        line_of_action_helix=mesh.choice("line_of_action_helix", ("reference", "base"), default="reference"),
        beam_theory=model.choice("beam_theory", ("euler-bernoulli", "rayleigh", "timoshenko"), default="euler-bernoulli"),
    )


def _excitation(top: _Reader, source: str) -> Excitation | MissingSection:
    """Transmission error (Eqs. 18-19, Table 2); a file without it still gives the modes."""
    if not top.has("transmission_error"):
        return MissingSection(
            "transmission_error",
            "the forced response, the excited resonances (Campbell diagram, replay) and the node",
            "sun_planet: [{amplitude: 0.405 um, phase: -0.769 rad}, ...], ring_planet: [...]",
            source,
        )
    te = top.sub("transmission_error", {"sun_planet": True, "ring_planet": True, "ring_to_sun_phase": False, "stagger": False})
    sp, rp = _harmonics(te, "sun_planet"), _harmonics(te, "ring_planet")
    if len(sp) != len(rp):
        raise GearSetError(
            te.at("ring_planet"),
            f"has {len(rp)} harmonics but sun_planet has {len(sp)}: give the same number (use amplitude 0 um for a missing one)",
        )
    return Excitation(
        sp,
        rp,
        te.quantity("ring_to_sun_phase", "angle", default=0.0, low=-1e3, high=1e3),
        te.quantity("stagger", "angle", default=0.0, low=-1e3, high=1e3),
    )


def _missing_damping(source: str) -> MissingSection:
    return MissingSection(
        "damping",
        "the forced response and the excited resonances (Campbell diagram, replay, node)",
        "{model: modal, modal_ratio: 0.02} or {model: proportional, stiffness_coefficient: 1.35e-6 s}",
        source,
    )


def parse_damping(raw: Any, field: str = "damping") -> Damping:
    """Damping block: {model: modal, ratio: 0.02} or {model: proportional, ...} (Eq. 21c)."""
    d = _Reader(raw, field, {"model": True, "modal_ratio": False, "stiffness_coefficient": False, "mass_coefficient": False})
    model = d.choice("model", ("modal", "proportional"))
    if model == "modal":
        ratio_raw = d.raw("modal_ratio")
        if isinstance(ratio_raw, bool) or not isinstance(ratio_raw, (int, float)) or not 0.0 < ratio_raw < 1.0:
            raise GearSetError(
                d.at("modal_ratio"), f"{_show(ratio_raw)} is not allowed: a damping ratio between 0 and 1 (e.g. 0.02)"
            )
        return Damping("modal", modal_ratio=float(ratio_raw))
    eps = d.quantity("stiffness_coefficient", "time", default=0.0, low=0.0, high=1.0, low_inclusive=True)
    eta = d.quantity("mass_coefficient", "rate", default=0.0, low=0.0, high=1e6, low_inclusive=True)
    if eps == 0.0 and eta == 0.0:
        raise GearSetError(
            field,
            "proportional damping needs stiffness_coefficient (ε) or mass_coefficient (η) > 0 (given: both 0; "
            "e.g. stiffness_coefficient: 1.35e-6 s)",
        )
    return Damping("proportional", stiffness_coefficient=eps, mass_coefficient=eta)


# --------------------------------------------------------------------------------------
# uncertainty: distributions of the file's own values (propagated by studies/, not the model)
# --------------------------------------------------------------------------------------

#: largest relative spread: a normal value stays 4 standard deviations from zero, a uniform one above zero
MAX_RELATIVE_SPREAD = {"normal": 0.25, "uniform": 0.9}


def fraction(raw: Any) -> float | None:
    """A fraction written as a number (0.1) or a percentage ('10 %'); None if it is neither."""
    if isinstance(raw, str) and raw.strip().endswith("%"):
        try:
            return float(raw.strip()[:-1]) / 100.0
        except ValueError:
            return None
    if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
        return None
    return float(raw)


def value_at(data: dict, path: str) -> Any:
    """The raw value of a dotted key in a gear-set file's data; KeyError if it is not there."""
    node: Any = data
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(path)
        node = node[part]
    return node


def value_dimension(raw: Any, field: str) -> tuple[str | None, float]:
    """(dimension name, SI value) of a file value: a quantity with its unit, or a plain number
    (dimension None); GearSetError if it is neither (a list, a text, a whole-number count)."""
    if isinstance(raw, float):
        return None, raw
    if isinstance(raw, (str, dict)):
        for dimension in DIMENSIONS:
            try:
                return dimension, parse_quantity(raw, field, dimension)
            except GearSetError:
                continue
    raise GearSetError(
        field, f"{_show(raw)} is not a value that can vary (allowed: a quantity with its unit, or a decimal number; not a count)"
    )


def parse_uncertainty(raw: Any, data: dict) -> tuple[ParameterUncertainty, ...]:
    """The ``uncertainty:`` block: {PATH[, PATH...]: {distribution: normal|uniform, relative: R | absolute: Q}}.

    PATH is a dotted key of this file holding a value (``planet_bearing.axial``); paths joined
    by commas vary together (``sun.face_width, planet.face_width, ring.face_width``). normal:
    the spread is the standard deviation, uniform: the half-width; ``relative`` is a fraction
    of the value (0.1 or '10 %'), ``absolute`` a quantity of the value's dimension."""
    # Long on purpose: one check per field of the uncertainty block, each with its own message.
    if raw is None:
        return ()
    if not isinstance(raw, dict) or not raw:
        raise GearSetError(
            "uncertainty",
            f"{_show(raw)} is not allowed: a mapping of dotted keys of this file to distributions, "
            "e.g. {planet_bearing.axial: {distribution: uniform, relative: 0.3}}",
        )
    out = []
    for key, spec in raw.items():
        field = f"uncertainty.{key}"
        paths = tuple(p.strip() for p in str(key).split(","))
        d = _Reader(spec, field, {"distribution": True, "relative": False, "absolute": False})
        distribution = d.choice("distribution", ("normal", "uniform"))
        if d.has("relative") == d.has("absolute"):
            raise GearSetError(
                field, "give exactly one of relative (a fraction, e.g. 0.1) or absolute (a quantity, e.g. '5 N/um')"
            )
        nominals, dimensions = [], set()
        for path in paths:
            if path.split(".")[0] in ("uncertainty", "provenance", "name", "description"):
                raise GearSetError(
                    field, f"{path!r} is not a value of the gear set (allowed: a dotted key such as planet_bearing.axial)"
                )
            try:
                nominal_raw = value_at(data, path)
            except KeyError:
                raise GearSetError(
                    field, f"the file gives no value at {path!r} (allowed: the dotted key of a value written in this file)"
                ) from None
            dimension, nominal = value_dimension(nominal_raw, path)
            nominals.append(nominal)
            dimensions.add(dimension)
        if len(dimensions) > 1:
            raise GearSetError(field, f"the linked values have different dimensions ({', '.join(map(str, dimensions))})")
        dimension = dimensions.pop()
        limit = MAX_RELATIVE_SPREAD[distribution]
        if d.has("relative"):
            rel_raw = d.raw("relative")
            rel = fraction(rel_raw)
            if rel is None or not 0.0 < rel <= limit:
                raise GearSetError(
                    d.at("relative"),
                    f"{_show(rel_raw)} is not allowed for a {distribution} distribution (allowed: more than 0 and at most "
                    f"{limit:g}, e.g. 0.1 or '10 %')",
                )
            spreads = tuple(float(rel) * abs(v) for v in nominals)
        else:
            if dimension is None:
                value = d.raw("absolute")
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise GearSetError(
                        d.at("absolute"), f"{_show(value)} is not a number (the value {paths[0]} is a plain number)"
                    )
                spread = float(value)
            else:
                spread = d.quantity("absolute", dimension)
            spreads = (spread,) * len(paths)
            for v in nominals:
                if not 0.0 < spread or (v > 0 and dimension != "angle" and spread > limit * v):
                    unit = si_unit(dimension)
                    raise GearSetError(
                        d.at("absolute"),
                        f"{_show(d.raw('absolute'))} is not allowed for a {distribution} distribution of {v:g} {unit} "
                        f"(allowed: more than 0 and at most {limit * v:g} {unit}, {limit:g} of the value)",
                    )
        unit = si_unit(dimension)
        out.append(ParameterUncertainty(paths, distribution, tuple(nominals), spreads, unit))
    return tuple(out)
