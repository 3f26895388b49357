"""Draw one PNG file in a child process, which imports matplotlib while this one works.

The replay's Campbell PNG takes a few tenths of a second to draw and more than a second to
import matplotlib for. Started at the beginning of the replay, the child imports matplotlib
on the machine's other core while this process reads the bag, builds the model and
analyses; it draws when it is given the data, and the replay waits for it only at the end.

    >>> png = PngProcess()                                  # the child starts importing
    >>> png.draw("campbell_png", "campbell.png", **data)    # hands over; never blocks
    >>> png.wait(timeout=120.0)                             # True: written; False: see .problem
    >>> png.close()                                         # not needed after all: ended

The child is this interpreter with this package's folder first on ``sys.path`` (so the same
code draws), started as ``python -c BOOTSTRAP``. It reads one frame of the rerun worker's wire
format (``rerun_worker/wire.py``: a JSON header, numpy arrays as raw buffers with dtype and
shape; never a pickle) from its standard input: the name of a function of ``viz.plotting``
(of :data:`FUNCTIONS`), the path and the keyword arguments, made of JSON values, arrays and the
plain dataclasses of :data:`DATACLASSES`; it calls the function and prints one JSON line:
``{"ok": true}`` or ``{"error": "..."}``. A caller that gets False draws in its own process
(the replay does), so a failed child costs time, never the file.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import threading

import numpy as np

from .rerun_worker import wire

#: the functions of viz.plotting the child may be asked to call
FUNCTIONS = ("campbell_png",)
#: the dataclasses of viz.plotting the arguments may hold
DATACLASSES = ("CampbellLines", "CampbellMark")

#: the folder holding the gear_dynamics_ros package this module belongs to
PACKAGE_PARENT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BOOTSTRAP = """\
import sys
if sys.path and sys.path[0] == "":
    del sys.path[0]
sys.path.insert(0, sys.argv[1])
from gear_dynamics_ros.viz.png_process import child_main
sys.exit(child_main())
"""
#: the child draws and never solves: one BLAS thread is plenty (and starts faster)
_CHILD_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


class PngProcess:
    """One child process that draws one PNG file (module docstring)."""

    def __init__(self, python: str | None = None):
        self.problem: str | None = None
        self._writer: threading.Thread | None = None
        self.proc: subprocess.Popen | None = None
        env = dict(os.environ)
        for name in _CHILD_THREADS:
            env.setdefault(name, "1")
        try:
            self.proc = subprocess.Popen(
                [python or sys.executable, "-c", BOOTSTRAP, PACKAGE_PARENT],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                env=env,
                close_fds=True,
            )
        except OSError as exc:
            self.problem = f"cannot start the drawing process ({exc})"

    def draw(self, function: str, path, **kwargs) -> None:
        """Hand the figure over; a thread writes it (the child reads once matplotlib is in)."""
        if self.proc is None or self._writer is not None:
            return
        if function not in FUNCTIONS:
            raise ValueError(f"{function!r} is not one of the drawing process's functions {FUNCTIONS}")
        arrays: dict[str, np.ndarray] = {}
        header = {"function": function, "path": os.fspath(path), "kwargs": _encode(kwargs, arrays)}
        self._writer = threading.Thread(target=self._send, args=(header, arrays), name="png-process", daemon=True)
        self._writer.start()

    def _send(self, header: dict, arrays: dict) -> None:
        try:
            wire.write_frame(self.proc.stdin, header, arrays)
            self.proc.stdin.close()
        except (OSError, ValueError):
            pass  # it ended early: wait() reports why

    def wait(self, timeout: float) -> bool:
        """True once the child has written the file; False (and why in ``problem``) otherwise."""
        if self.proc is None:
            return False
        if self._writer is None:
            self.problem = "nothing was given to draw"
            self.close()
            return False
        self._writer.join(timeout)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.close()
            self.problem = f"the drawing process did not finish within {timeout:g} s; ended it"
            return False
        answer = self.proc.stdout.read().decode("utf-8", "replace").strip().splitlines()
        self.proc.stdout.close()
        try:
            event = json.loads(answer[-1]) if answer else {}
        except json.JSONDecodeError:
            event = {}
        if self.proc.returncode == 0 and event.get("ok"):
            return True
        self.problem = event.get("error") or f"the drawing process ended with status {self.proc.returncode}"
        return False

    def close(self) -> None:
        """End the child if it is still running (this child's pid only)."""
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.kill()
        self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stdout):
            try:
                pipe.close()
            except OSError:
                pass


def child_main() -> int:
    """The child: import matplotlib at once, then draw what the parent sends."""
    answer = os.fdopen(os.dup(1), "w", encoding="utf-8")
    os.dup2(2, 1)  # whatever a library prints goes to stderr, not into the answer

    def reply(event: dict, code: int) -> int:
        answer.write(json.dumps(event) + "\n")
        answer.flush()
        return code

    try:
        from matplotlib import figure  # noqa: F401
        from matplotlib.backends import backend_agg  # noqa: F401 - the import this process exists for

        from . import plotting
    except ImportError as exc:
        return reply({"error": f"cannot import matplotlib ({exc})"}, 1)
    try:
        frame = wire.read_frame(sys.stdin.buffer)
        if frame is None:  # the parent needed nothing after all
            return 0
        header, arrays = frame
        if header.get("function") not in FUNCTIONS:
            raise ValueError(f"{header.get('function')!r} is not one of {FUNCTIONS}")
        getattr(plotting, header["function"])(header["path"], **_decode(header["kwargs"], arrays, plotting))
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which draws it itself
        return reply({"error": f"{type(exc).__name__}: {exc}"}, 1)
    return reply({"ok": True}, 0)


def _encode(value, arrays: dict):
    """JSON of ``value``: arrays into ``arrays`` by name, the dataclasses of DATACLASSES by
    name and fields, lists and tuples as lists, dicts with text keys, numbers, text, None."""
    if isinstance(value, np.ndarray):
        name = f"a{len(arrays)}"
        arrays[name] = np.ascontiguousarray(value)
        return {"array": name}
    if dataclasses.is_dataclass(value) and type(value).__name__ in DATACLASSES:
        fields = {f.name: _encode(getattr(value, f.name), arrays) for f in dataclasses.fields(value)}
        return {"dataclass": type(value).__name__, "fields": fields}
    if isinstance(value, (list, tuple)):
        return {"list": [_encode(v, arrays) for v in value]}
    if isinstance(value, dict):
        return {"dict": {str(k): _encode(v, arrays) for k, v in value.items()}}
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return {"value": value}
    raise ValueError(f"the drawing process takes no {type(value).__name__}")


def _decode(value: dict, arrays: dict, plotting):
    if "array" in value:
        return arrays[value["array"]]
    if "dataclass" in value:
        if value["dataclass"] not in DATACLASSES:
            raise ValueError(f"{value['dataclass']!r} is not one of {DATACLASSES}")
        fields = {k: _decode(v, arrays, plotting) for k, v in value["fields"].items()}
        return getattr(plotting, value["dataclass"])(**fields)
    if "list" in value:
        return [_decode(v, arrays, plotting) for v in value["list"]]
    if "dict" in value:
        return {k: _decode(v, arrays, plotting) for k, v in value["dict"].items()}
    return value["value"]
