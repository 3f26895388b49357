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
code draws), started as ``python -c BOOTSTRAP``. It reads one pickle, (name of a function of
``viz.plotting``, path, keyword arguments), from its standard input, calls the function, and
prints one JSON line: ``{"ok": true}`` or ``{"error": "..."}``. What the data are made of must
unpickle with numpy and viz.plotting alone (``plotting.CampbellLines``, arrays, numbers).
A caller that gets False draws in its own process (the replay does), so a failed child costs
time, never the file.
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import threading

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
        data = pickle.dumps((function, os.fspath(path), kwargs), protocol=pickle.HIGHEST_PROTOCOL)
        self._writer = threading.Thread(target=self._send, args=(data,), name="png-process", daemon=True)
        self._writer.start()

    def _send(self, data: bytes) -> None:
        try:
            self.proc.stdin.write(data)
            self.proc.stdin.close()
        except OSError:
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
    data = sys.stdin.buffer.read()
    if not data:  # the parent needed nothing after all
        return 0
    try:
        function, path, kwargs = pickle.loads(data)  # noqa: S301 - from the parent that started this process
        getattr(plotting, function)(path, **kwargs)
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which draws it itself
        return reply({"error": f"{type(exc).__name__}: {exc}"}, 1)
    return reply({"ok": True}, 0)
