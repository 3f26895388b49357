"""CDR (XCDR1, the ROS 2 wire format) of the node's hot messages, with numpy, many at a time.

* :func:`float64_values`: std_msgs/Float64 payloads (12 bytes: the 4-byte encapsulation
  header, then the double) to an array, little- or big-endian, in one pass.
* :class:`StatusEncoder`: gear_dynamics_msgs/ResonanceStatus payloads for a batch of
  statuses. The layout of a status depends only on its strings (measured members, mode
  type, mesh name), so one layout (a numpy structured dtype with the numeric fields at their
  CDR offsets, and a template with the strings) is made per (measured, mode, mesh) the
  first time it occurs; a batch is then filled column by column. The bytes are what
  ``rclpy.serialization.serialize_message`` gives for the same status (test_node_ros checks
  that rclpy and rosbags decode them field for field), published and recorded as they are.

No ROS import: the layouts follow the .msg definitions (msg_defs/msg/ResonanceStatus.msg).
"""

from __future__ import annotations

import struct

import numpy as np

CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: representation CDR little-endian, no options
_FLOAT64_MSG = np.dtype([("representation", ">u2"), ("options", ">u2"), ("data", "V8")])
_REPRESENTATION_CDR_BE, _REPRESENTATION_CDR_LE = 0, 1


class CdrError(ValueError):
    """A payload that is not what its type says."""


def float64_values(payloads: list[bytes]) -> np.ndarray:
    """The ``data`` of std_msgs/Float64 CDR payloads (CdrError if one is not 12 bytes of CDR)."""
    if not payloads:
        return np.zeros(0)
    raw = b"".join(payloads)
    if len(raw) != 12 * len(payloads):
        bad = next(len(p) for p in payloads if len(p) != 12)
        raise CdrError(f"a std_msgs/Float64 payload has {bad} bytes, not 12")
    records = np.frombuffer(raw, dtype=_FLOAT64_MSG)
    representation = records["representation"]
    little = records["data"].view("<f8")
    if np.all(representation == _REPRESENTATION_CDR_LE):
        return little.copy()
    if not np.all((representation == _REPRESENTATION_CDR_LE) | (representation == _REPRESENTATION_CDR_BE)):
        raise CdrError("a std_msgs/Float64 payload is not plain CDR (encapsulation other than CDR_LE / CDR_BE)")
    return np.where(representation == _REPRESENTATION_CDR_LE, little, records["data"].view(">f8"))


class _Writer:
    """Builds one CDR_LE payload; records the offsets of the numeric fields."""

    def __init__(self):
        self.buf = bytearray(CDR_LE)
        self.fields: dict[str, tuple[str, int]] = {}

    def _align(self, n: int) -> None:
        self.buf += b"\x00" * (-(len(self.buf) - 4) % n)  # alignment counts from after the header

    def field(self, name: str, fmt: str) -> None:
        size = struct.calcsize(fmt)
        self._align(size)
        self.fields[name] = (fmt, len(self.buf))
        self.buf += b"\x00" * size

    def string(self, text: str) -> None:
        data = text.encode("utf-8") + b"\x00"
        self._align(4)
        self.buf += struct.pack("<I", len(data)) + data

    def value(self, fmt: str, v) -> None:
        self._align(struct.calcsize(fmt))
        self.buf += struct.pack("<" + fmt, v)


_NUMPY = {"i": "<i4", "I": "<u4", "d": "<f8", "B": "u1"}


class StatusEncoder:
    """ResonanceStatus CDR payloads for a :class:`~gear_dynamics_ros.monitor.live.StatusBatch`."""

    def __init__(self, resonances, mesh_names: list[str]):
        self.resonances = resonances
        self.mesh_names = list(mesh_names)
        self._layouts: dict[tuple, tuple[np.dtype, bytes]] = {}

    def _layout(self, measured: tuple, resonance: int, mesh: int) -> tuple[np.dtype, bytes]:
        key = (measured, resonance, mesh)
        if key not in self._layouts:
            r = self.resonances[resonance]
            w = _Writer()
            w.field("sec", "i")
            w.field("nanosec", "I")
            w.string("")  # frame_id
            for m in ("sun", "ring", "carrier"):
                w.field(f"{m}_speed_rad_s", "d")
            w.value("I", len(measured))
            for m in measured:
                w.string(m)
            w.field("mesh_frequency_hz", "d")
            w.value("I", r.number)
            w.value("d", float(r.frequency_hz))
            w.string(r.type)
            w.value("I", r.harmonic)
            w.field("margin_percent", "d")
            w.field("margin_to_nominal_percent", "d")
            w.field("in_band", "B")
            w.field("predicted_mesh_force_n", "d")
            w.string(self.mesh_names[mesh])
            w.field("level", "B")
            names = list(w.fields)
            dtype = np.dtype(
                {
                    "names": names,
                    "formats": [_NUMPY[w.fields[n][0]] for n in names],
                    "offsets": [w.fields[n][1] for n in names],
                    "itemsize": len(w.buf),
                }
            )
            self._layouts[key] = (dtype, bytes(w.buf))
        return self._layouts[key]

    def encode(self, statuses) -> list[bytes]:
        """One payload per status, in order."""
        n = statuses.size
        if n == 0:
            return []
        ev = statuses.evaluation
        key = ev.resonance_index.astype(np.int64) * len(self.mesh_names) + ev.mesh_index
        if n == 1:  # the node's per-message batches: np.unique is the costliest call of the encoding
            distinct, inverse = key, np.zeros(1, dtype=np.intp)
        else:
            distinct, inverse = np.unique(key, return_inverse=True)
        sec, nanosec = np.divmod(statuses.stamp_ns.astype(np.int64), 1_000_000_000)
        columns = {
            "sec": sec,
            "nanosec": nanosec,
            "sun_speed_rad_s": statuses.speeds["sun"],
            "ring_speed_rad_s": statuses.speeds["ring"],
            "carrier_speed_rad_s": statuses.speeds["carrier"],
            "mesh_frequency_hz": ev.mesh_frequency_hz,
            "margin_percent": ev.margin_percent,
            "margin_to_nominal_percent": ev.margin_to_nominal_percent,
            "in_band": ev.in_band,
            "predicted_mesh_force_n": ev.force_n,
            "level": ev.level,
        }
        out: list[bytes] = [b""] * n
        measured = tuple(statuses.measured)
        for j, k in enumerate(distinct.tolist()):  # the distinct (mode, mesh) pairs of the batch: a few
            rows = (inverse == j).nonzero()[0]
            dtype, template = self._layout(measured, k // len(self.mesh_names), k % len(self.mesh_names))
            buffer = bytearray(template * rows.size)  # (a copy of a structured array would not keep the gaps)
            block = np.frombuffer(buffer, dtype=dtype)
            for name, values in columns.items():
                block[name] = values[rows]
            raw = bytes(buffer)
            size = dtype.itemsize
            # publish() takes one bytes object per message: slicing is all that is left per status
            for i, row in enumerate(rows.tolist()):
                out[row] = raw[i * size : (i + 1) * size]
        return out
