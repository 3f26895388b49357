"""Stream the gear-set model and the live resonance status to Rerun, from a worker process.

Used by the ROS node and by the bag replay tool, so it imports no ROS package, and it never
imports rerun either: all rerun logging runs in a *worker process* (``rerun_worker/``) that
this module starts, feeds, watches and, if it hangs, kills.

    >>> stream = RerunStream("save", path="run.rrd")        # or "spawn", "connect", "off"
    >>> stream.log_model(model, response, monitor)          # after each (re)compute
    >>> stream.log_status(t_s, speeds, monitor.describe(ev, i))   # per speed sample
    >>> stream.log_statuses(t_s, speeds, statuses)          # or many at once (arrays)
    >>> stream.log_order_cuts(channel, t_s, f_m, harmonic, amplitude, "m/s^2")  # listening:
    >>> stream.log_waterfall(channel, f_m, f, amplitude, "m/s^2")              # rerun_listening.py,
    >>> stream.log_identification(rows)                                        # rerun_worker/listening.py
    >>> stream.close(timeout=5.0)

Modes
-----
``save``     write an ``.rrd`` file at ``path`` (the intended use: beside the MCAP). With
             ``rrd_footer=False`` (the node) the live file carries no footer index, so the
             worker's memory stays flat; at a clean close the worker rewrites it with the
             footer (``finish_rrd``), so ``rerun rrd verify`` passes. With rerun-sdk 0.23
             there are no footers at all.
``connect``  stream to a running Rerun viewer / gRPC proxy at ``url``
             (``rerun+http://127.0.0.1:9876/proxy`` by default, :data:`DEFAULT_URL`).
``spawn``    start a native viewer and stream to it. Needs a display; without one (headless
             Linux: no ``DISPLAY``/``WAYLAND_DISPLAY``) it warns once and does nothing.
``off``      nothing: no worker, no thread.

The worker process
------------------
``python`` names the interpreter the worker runs under ("" = this one). It needs only numpy
and rerun-sdk (0.23.1 .. 0.41), so a node whose Python has no usable rerun-sdk (Ubuntu 22.04's
numpy 1.21: no rerun-sdk release accepts it) runs the worker from a small venv of its own
(docs/ros.md, "rerun"). The worker is loaded by file path (:data:`BOOTSTRAP`), not imported
through this package. Plain data cross the boundary: the model as the numbers of
``rerun_scene.py``, statuses as columns; numpy arrays as raw buffers with dtype and shape
(``rerun_worker/wire.py``), never pickles. rerun's own log lines (its Rust logger) reach this
process's stderr.

* Calls never block. ``log_status`` and ``log_statuses`` put statuses on a bounded queue
  (``queue_size`` statuses; a bulk call is accepted whole or dropped whole) and return at
  once: ``True`` / the number accepted, or ``False`` / 0 if dropped (queue full, closed,
  ``off``). The latest model waits in a one-slot mailbox, so a flood of statuses never
  pushes it out. One thread here (``rerun-stream``) turns them into frames and writes them
  to the worker; another (``rerun-stream-events``) reads the worker's answers.
* Counters: ``logged`` (handed to rerun by the worker), ``dropped`` (queue full or replaced
  model), ``discarded`` (taken off the queue while no sink was available, or lost with a
  worker that died), ``errors`` (failure events); see :meth:`RerunStream.stats`.
* A worker that sends nothing for ``stall_timeout_s`` (it beats every ``heartbeat_s``), or
  whose rerun call overruns its own bound, is killed (SIGKILL, that pid only) and a new one
  started; after ``max_restarts`` failures in a row without a status logged in between, the
  stream gives up (``failed``). In ``save`` mode a restarted worker continues in a new file
  ``<stem>.1.rrd``, ``<stem>.2.rrd``, ... (``files``): the first one is never overwritten.

Failures
--------
* no usable rerun-sdk (none, or older than 0.23.1) or numpy in the worker's interpreter, or
  the interpreter cannot be started: warned once, ``failed``, and the reason in
  :attr:`RerunStream.problem` (also in :meth:`stats`, for /diagnostics).
* no viewer answering (connect / spawn): warned once, the stream goes ``offline``, discards,
  and probes again every ``reconnect_interval_s``; when the viewer appears it connects (same
  recording id), with the blueprint and the last model.
* viewer dies or freezes mid-run: found by the worker's health check every
  ``health_interval_s`` (an HTTP/2 probe answered within ``flush_timeout_s``, then a flush,
  which rerun 0.41 bounds too). The worker then ends itself instead of disconnecting: rerun
  can hang without limit in ``disconnect()``, in dropping the recording and at the
  interpreter's exit when the peer stopped answering (rerun issues #9909, #12620); a new
  worker reconnects as above. What was handed to rerun just before the loss is lost, yet
  counted as ``logged``.
* ``.rrd`` cannot be opened: warned once, ``failed``. Errors while writing are counted.
* spawn impossible (no display, no viewer binary, the viewer exits at start): warned once,
  ``failed``. The spawned viewer listens on ``bind`` (default 127.0.0.1; ``rr.spawn()``
  would bind 0.0.0.0), is started detached and outlives the stream (``viewer_pid``); a
  viewer already listening on the port is reused.
* rerun API errors are raised in the worker (strict mode), counted, warned once per kind,
  and never reach the caller.

"Warned once": the first failure of each kind is logged at WARNING (logger
``gear_dynamics_ros.viz.rerun_stream``), repeats and recoveries at INFO.

:meth:`RerunStream.close` never takes longer than its timeout: it hands the worker what it
can, asks it to finish (flush, close the file or connection, add the footer) with the time
left, and kills it if it is still busy when the time is up - except in save mode once it has
everything (it says "finishing"): what is left is local disk work, the flush and the footer
(bounded by ``footer_timeout_s``), and that worker is left to finish on its own.
If this process dies without closing, the worker sees its input end and finishes the same
way, so a SIGKILLed node still leaves a complete .rrd.

What it opens
-------------
``save`` and ``connect`` open no listening socket: ``save`` writes a file, ``connect`` is a
gRPC client (plus short TCP connections to the same host:port as health probes). ``spawn``
starts one viewer process, which listens on ``bind``:``port``.

Analytics: the spawned viewer gets ``CI=1`` and ``RERUN_APP_ONLY=true`` (rerun's analytics
off switch) in its own environment only. The SDK records analytics only for web-viewer
serving and log-in, neither of which is used here.

Entity paths: ``rerun_worker/names.py``; what is drawn and the blueprint: ``rerun_worker/draw.py``.
"""

from __future__ import annotations

import collections
import logging
import math
import os
import select
import subprocess
import sys
import threading
import time
import uuid

import numpy as np

from . import rerun_listening
from .rerun_scene import model_scene
from .rerun_worker import wire
from .rerun_worker.names import FLOAT_FIELDS, MEMBERS, TEXT_FIELDS
from .rerun_worker.transport import DEFAULT_URL, parse_grpc_url, probe, viewer_executable  # noqa: F401 - re-exported
from .rerun_worker.wire import EXIT_FAILED, EXIT_LOST, EXIT_OK, EXIT_UNAVAILABLE

log = logging.getLogger(__name__)

MODES = ("save", "spawn", "connect", "off")
DEFAULT_PORT = 9876
RESONANCE_STATUS_TYPE = "gear_dynamics_msgs/msg/ResonanceStatus"
#: the report keys whose message becomes ``RerunStream.problem``
PROBLEM_KEYS = frozenset({"worker-start", "unavailable", "gave-up", "save-open", "spawn"})
#: longest wait for more statuses before a frame is sent (viewer latency against frame count)
BATCH_WINDOW_S = 0.1
#: most statuses in one frame to the worker (a bulk call is cut into frames of this size)
FRAME_ROWS = 65536

WORKER_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "rerun_worker")
#: how the worker starts: its package loaded by file path under a private name, so that
#: the interpreter needs neither gear_dynamics_ros nor its dependencies (argv[1]: WORKER_DIR)
BOOTSTRAP = f"""\
import importlib.util, json, sys
if sys.path and sys.path[0] == "":
    del sys.path[0]
d = sys.argv[1]
try:
    s = importlib.util.spec_from_file_location("gear_dynamics_rerun_worker", d + "/__init__.py", submodule_search_locations=[d])
    m = importlib.util.module_from_spec(s)
    sys.modules[s.name] = m
    s.loader.exec_module(m)
    import gear_dynamics_rerun_worker.main as w
except ImportError as e:
    where = "Python " + sys.version.split()[0] + " at " + sys.executable
    print(json.dumps({{"ev": "problem", "message": "the rerun worker cannot run in " + where + " (" + str(e) + ")"}}))
    sys.exit({EXIT_UNAVAILABLE})
w.main()
"""
#: rerun's Rust logger warns about every footer-less file sink: expected here (rrd_footer=False)
QUIET_RUST_LOG = "warn,re_log_encoding::rrd::file_sink=error"
#: environment variables that belong to this interpreter, not to another one
_INTERPRETER_VARIABLES = ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "PYTHONEXECUTABLE", "_ROS_WHEELS_BOOTSTRAP_COMPLETE")


def _float(value, default: float = math.nan) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return default


def _int(value, default: int = 0) -> int:
    value = _float(value)
    return int(value) if math.isfinite(value) else default


def _text_codes(values) -> tuple[list[str], np.ndarray]:
    """(names, int32 codes) of a text column; -1 for a missing value."""
    names: dict[str, int] = {}
    codes = np.fromiter(
        (-1 if v is None else names.setdefault(str(v), len(names)) for v in values), dtype=np.int32, count=len(values)
    )
    return list(names), codes


def columns_from_statuses(items: list) -> dict:
    """Status columns from (t, speeds, status) tuples, as :meth:`RerunStream.log_statuses` takes them."""
    n = len(items)
    cols = {"t": np.fromiter((it[0] for it in items), dtype=float, count=n)}
    st = [it[2] for it in items]
    cols["level"] = np.fromiter((_int(s.get("level")) for s in st), dtype=np.int64, count=n)
    for name in FLOAT_FIELDS:
        cols[name] = np.fromiter((_float(s.get(name)) for s in st), dtype=float, count=n)
    for member in MEMBERS:
        cols[f"speed.{member}"] = np.fromiter((_float(it[1].get(member)) for it in items), dtype=float, count=n)
    for name in TEXT_FIELDS:
        cols[name] = [s.get(name) for s in st]
    return cols


def _bulk_columns(t_seconds, speeds: dict, statuses: dict) -> dict:
    """Validated copies of log_statuses' arrays; ValueError names the field that is wrong."""
    t = np.array(t_seconds, dtype=float, ndmin=1)
    if t.ndim != 1:
        raise ValueError(f"t_seconds has shape {t.shape}; it must be one-dimensional")
    n = t.size
    cols = {"t": t}

    def column(name, value, dtype):
        a = np.array(value, dtype=dtype, ndmin=1)
        if a.shape != (n,):
            raise ValueError(f"{name} has shape {a.shape}; it must match t_seconds, ({n},)")
        return a

    unknown = set(speeds or {}) - set(MEMBERS)
    if unknown:
        raise ValueError(f"speeds has members {sorted(unknown)}; allowed: {list(MEMBERS)}")
    for member in MEMBERS:
        value = (speeds or {}).get(member)
        cols[f"speed.{member}"] = np.full(n, np.nan) if value is None else column(f"speeds[{member!r}]", value, float)
    level = statuses.get("level")
    cols["level"] = np.zeros(n, dtype=np.int64) if level is None else column("statuses['level']", level, np.int64)
    for name in FLOAT_FIELDS:
        value = statuses.get(name)
        cols[name] = np.full(n, np.nan) if value is None else column(f"statuses[{name!r}]", value, float)
    for name in TEXT_FIELDS:
        value = statuses.get(name)
        if value is None:
            cols[name] = [None] * n
        else:
            cols[name] = list(value)
            if len(cols[name]) != n:
                raise ValueError(f"statuses[{name!r}] has {len(cols[name])} values; it must match t_seconds, {n}")
    return cols


def _statuses_frame(seq: int, cols: dict, n: int, counted: bool = True) -> tuple[dict, dict]:
    header = {"kind": "statuses", "seq": seq, "n": n if counted else 0, "text": {}}
    arrays = {}
    for name, value in cols.items():
        if name in TEXT_FIELDS:
            names, codes = _text_codes(value)
            header["text"][name] = names
            arrays[name] = codes
        else:
            arrays[name] = value
    return header, arrays


def _check_options(mode: str, time_type: str, queue_size: int, **seconds: float) -> None:
    """ValueError naming the option, its value and what is allowed."""
    if mode not in MODES:
        raise ValueError(f"rerun mode {mode!r} is not one of {MODES}")
    if time_type not in ("timestamp", "duration"):
        raise ValueError(f"time_type {time_type!r} is not 'timestamp' or 'duration'")
    if queue_size < 1:
        raise ValueError(f"queue_size {queue_size!r} must be at least 1")
    for name, value in seconds.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} {value!r} must be a positive number of seconds")
    if seconds["stall_timeout_s"] <= 2 * seconds["heartbeat_s"]:
        raise ValueError(
            f"stall_timeout_s {seconds['stall_timeout_s']!r} must exceed twice heartbeat_s ({seconds['heartbeat_s']!r})"
        )


def _stream_url(mode: str, url: str | None, bind: str, port: int) -> str | None:
    """The viewer's gRPC URL (connect: given or the default; spawn: the one started)."""
    if mode == "connect":
        parse_grpc_url(url or DEFAULT_URL)  # ValueError for anything else
        return url or DEFAULT_URL
    if mode == "spawn":
        host = "127.0.0.1" if bind in ("0.0.0.0", "::", "") else bind  # noqa: S104 - compared, not bound
        return f"rerun+http://{host}:{port}/proxy"
    return None


class _Worker:
    """The parent's handle of one worker process."""

    def __init__(self, proc: subprocess.Popen, generation: int, path: str | None):
        self.proc = proc
        self.generation = generation
        self.path = path
        self.started = time.monotonic()
        self.last_event = self.started
        self.ready = False
        self.state = "connecting"
        self.inflight: dict[int, int] = {}  # frame seq -> statuses/models in it
        self.finishing = False
        self.closed_clean: bool | None = None
        self.exited = threading.Event()
        self.returncode: int | None = None
        self.killed_for: str | None = None


class RerunStream:
    """Non-blocking Rerun logging of the model and the live resonance status (in a worker process).

    See the module docstring for the modes, the worker and failure handling, and
    ``rerun_worker/draw.py`` for the entity paths. ``autostart=False`` defers the worker to
    :meth:`start` (items queue up meanwhile). ``time_type`` is the kind of the ``time``
    timeline: ``timestamp`` (seconds since the epoch, as ROS stamps) or ``duration``.
    ``rrd_footer``: whether rerun keeps the .rrd footer index while writing (memory grows
    ~0.6 kB per chunk); if not, ``finish_rrd`` adds the footer at a clean close.
    ``save_chunk_s``: in save mode the worker gathers statuses this long before writing them
    (fewer, larger chunks: a smaller file, a quick footer; lost only if the worker itself is
    killed). ``footer_timeout_s``: the most the footer may take at close (the worker goes on
    after ``close`` returns). ``python``: the worker's interpreter ("" = this one).
    ``worker_niceness``: added to the worker's scheduling niceness (0: as this process; the node
    uses 10, so that on a busy 2-core PC the viewer's encoding takes what the node's thread and
    the middleware leave instead of delaying statuses: docs/ros.md, "Taking every sample").
    ``warn_problems=False``: the caller shows :attr:`problem` itself (the node: in its log, once
    at WARN, and in /diagnostics), so the stream logs it at INFO rather than warn twice.
    """

    def __init__(
        self,
        mode: str = "save",
        path: str | os.PathLike | None = None,
        url: str | None = None,
        application_id: str = "gear_dynamics",
        recording_id: str | None = None,
        *,
        queue_size: int = 4096,
        batch_size: int = 4096,
        time_type: str = "timestamp",
        bind: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        spawn_timeout_s: float = 10.0,
        viewer_memory_limit: str = "50%",
        health_interval_s: float = 1.0,
        reconnect_interval_s: float = 5.0,
        flush_timeout_s: float = 2.0,
        reference_interval_s: float = 1.0,
        rrd_footer: bool = True,
        finish_rrd: bool = True,
        save_chunk_s: float = 2.0,
        footer_timeout_s: float = 600.0,
        python: str | os.PathLike = "",
        worker_niceness: int = 0,
        heartbeat_s: float = 0.5,
        stall_timeout_s: float = 10.0,
        start_timeout_s: float = 60.0,
        max_restarts: int = 5,
        warn_problems: bool = True,
        autostart: bool = True,
    ):
        # (longer than a screen: the options, and the worker's configuration frame made of
        # them, are data; the logic is in _check_options, _stream_url and _init_state)
        # Long on purpose: the keyword parameters (class docstring) and their checks, then the state.
        _check_options(
            mode,
            time_type,
            queue_size,
            health_interval_s=health_interval_s,
            reconnect_interval_s=reconnect_interval_s,
            flush_timeout_s=flush_timeout_s,
            heartbeat_s=heartbeat_s,
            stall_timeout_s=stall_timeout_s,
        )
        if mode == "save" and not path:
            raise ValueError("rerun mode 'save' needs a path for the .rrd file")
        self.mode = mode
        self.application_id = application_id
        self.recording_id = str(recording_id) if recording_id is not None else str(uuid.uuid4())
        self.path = os.fspath(path) if path is not None else None
        self.time_type = time_type
        self.bind = bind
        self.port = int(port)
        self.url = _stream_url(mode, url, bind, self.port)
        self.python = os.fspath(python) or sys.executable
        self.worker_niceness = int(worker_niceness)
        self.queue_size = int(queue_size)
        self.batch_size = max(1, int(batch_size))
        self.reconnect_interval_s = float(reconnect_interval_s)
        self.stall_timeout_s = float(stall_timeout_s)
        self.start_timeout_s = float(start_timeout_s)
        self.max_restarts = int(max_restarts)
        self.warn_problems = bool(warn_problems)
        #: what every worker gets first (its configuration frame)
        self._config = {
            "kind": "config",
            "mode": mode,
            "path": self.path,
            "url": self.url,
            "application_id": application_id,
            "recording_id": self.recording_id,
            "time_type": time_type,
            "bind": bind,
            "port": self.port,
            "spawn_timeout_s": float(spawn_timeout_s),
            "viewer_memory_limit": viewer_memory_limit,
            "health_interval_s": float(health_interval_s),
            "reconnect_interval_s": float(reconnect_interval_s),
            "flush_timeout_s": float(flush_timeout_s),
            "reference_interval_s": float(reference_interval_s),
            "rrd_footer": bool(rrd_footer),
            "finish_rrd": bool(finish_rrd),
            "chunk_s": float(save_chunk_s) if mode == "save" else 0.0,
            "footer_timeout_s": float(footer_timeout_s),
            "heartbeat_s": float(heartbeat_s),
        }

        self._init_state()
        if autostart and mode != "off":
            self.start()

    def _init_state(self) -> None:
        """Queue, counters and worker bookkeeping (caller side and the stream's threads)."""
        self._lock = threading.Lock()
        self._idle = threading.Condition(self._lock)
        self._wake = threading.Event()
        self._queue: collections.deque = collections.deque()  # ("status", tuple) or ("block", cols, n)
        self._queued = 0  # statuses in _queue
        self._model_slot: tuple | None = None
        self._model_frame: tuple[dict, dict] | None = None  # the last model, re-sent to every new worker
        self._model_unsent: tuple[dict, dict] | None = None  # converted, not sent yet
        self._submitted = 0
        self._done = 0
        self._seq = 0
        self._sync = False
        self._counts = {"logged": 0, "dropped": 0, "discarded": 0, "errors": 0}
        self.connect_attempts = 0
        self.restarts = 0
        self._failures_in_a_row = 0
        self._reported: set[str] = set()
        self.last_error: str | None = None
        #: why the stream does nothing (no rerun-sdk, unwritable path, given up, ...), else None
        self.problem: str | None = None
        self.viewer_pid: int | None = None
        self.worker_pid: int | None = None
        #: rerun-sdk, Python and numpy versions the worker reported
        self.worker_versions: dict | None = None
        #: the .rrd files written (save mode: more than one after a worker restart)
        self.files: list[str] = []
        self._state = "off" if self.mode == "off" else "idle"
        self._closing = False
        self._closed = False
        self._deadline = math.inf
        self._drain_until = math.inf
        self._thread: threading.Thread | None = None
        self._worker: _Worker | None = None
        self._restart_at: float | None = 0.0  # when to start the next worker (None: never)
        self._generation = 0
        self._restart_config: dict = {}
        self._clean = True

    # ------------------------------------------------------------------ caller side

    def start(self) -> None:
        """Start the stream (once). Called by the constructor unless autostart=False."""
        with self._lock:
            if self.mode == "off" or self._thread is not None or self._closing:
                return
            self._thread = threading.Thread(target=self._run, name="rerun-stream", daemon=True)
        self._thread.start()

    def log_model(self, model, response=None, monitor=None) -> bool:
        """Queue the model, its forced response and its monitor (never blocks)."""
        if self.mode == "off":
            return False
        with self._lock:
            if self._closing:
                self._counts["dropped"] += 1
                return False
            if self._model_slot is not None:  # replaced before it was sent
                self._counts["dropped"] += 1
                self._done += 1
            self._model_slot = (model, response, monitor)
            self._submitted += 1
        self._wake.set()
        return True

    def log_status(self, t_seconds: float, speeds: dict, status: dict) -> bool:
        """Queue one speed sample's status (never blocks; False if dropped).

        ``status`` has the fields of ``ResonanceMonitor.describe``; ``speeds`` maps
        sun / ring / carrier to rad/s (missing members are left out)."""
        if self.mode == "off":
            return False
        try:
            item = (float(t_seconds), dict(speeds or {}), dict(status))
        except (TypeError, ValueError) as exc:
            self._count("dropped")
            self._report("bad-status", f"rerun stream: log_status got a malformed sample ({exc}); dropped")
            return False
        with self._lock:
            if self._closing or self._queued >= self.queue_size:
                self._counts["dropped"] += 1
                return False
            self._queue.append(("status", item))
            self._queued += 1
            self._submitted += 1
            first = self._queued == 1
        if first:
            self._wake.set()
        return True

    def log_statuses(self, t_seconds, speeds: dict, statuses: dict) -> int:
        """Queue many statuses at once (never blocks); the number accepted: all of them or 0.

        ``t_seconds``: (n,) data times [s]. ``speeds``: sun / ring / carrier -> (n,) rad/s
        (members left out are unknown). ``statuses``: the fields of
        ``ResonanceMonitor.describe`` -> (n,) arrays (``mode_type``, ``predicted_mesh``:
        sequences of str); a field left out is unknown (NaN). The arrays are copied. A block
        that does not fit in the queue's free room (``queue_size`` statuses) is dropped
        whole; arrays of the wrong shape are dropped and reported once, naming the field.
        """
        if self.mode == "off":
            return 0
        try:
            cols = _bulk_columns(t_seconds, speeds, statuses)
        except (TypeError, ValueError) as exc:
            n = int(np.size(t_seconds)) if np.ndim(t_seconds) <= 1 else 0
            self._count("dropped", n)
            self._report("bad-status", f"rerun stream: log_statuses got malformed columns ({exc}); dropped")
            return 0
        n = cols["t"].size
        if n == 0:
            return 0
        with self._lock:
            if self._closing or self._queued + n > self.queue_size:
                self._counts["dropped"] += n
                return 0
            self._queue.append(("block", cols, n))
            self._queued += n
            self._submitted += n
        self._wake.set()
        return n

    # -------------------------------------------------------- listening (issue 12)

    def log_order_cuts(self, channel: str, t_s: float, mesh_frequency_hz, harmonic, amplitude, unit: str) -> bool:
        """Queue a channel's order cuts: measured harmonic amplitude against mesh frequency.

        ``mesh_frequency_hz`` (bins,) Hz, ``harmonic`` (L,) integers >= 1, ``amplitude``
        (bins, L) in ``unit`` (SI; NaN where not measured), drawn at data time ``t_s`` [s]
        beside the mesh-force spectra with the predicted resonances of the last model
        marked. Bad arguments raise ValueError naming the field (nothing is queued); False
        if the stream is off, closing or its queue is full (counted as dropped)."""
        return self._queue_frame(*rerun_listening.order_cuts_frame(channel, t_s, mesh_frequency_hz, harmonic, amplitude, unit))

    def log_waterfall(self, channel: str, mesh_frequency_hz, frequency_hz, amplitude, unit: str) -> bool:
        """Queue a channel's waterfall: ``amplitude`` (rows, cols) in ``unit`` against
        ``mesh_frequency_hz`` (rows,) and ``frequency_hz`` (cols,), drawn in dB with the
        predicted Campbell lines over it; the latest replaces the last. As log_order_cuts."""
        return self._queue_frame(*rerun_listening.waterfall_frame(channel, mesh_frequency_hz, frequency_hz, amplitude, unit))

    def log_identification(self, rows: list[dict]) -> bool:
        """Queue the measured-versus-predicted table: dicts with the fields of
        ``names.IDENTIFICATION_FIELDS`` (numbers may be None), drawn as a markdown table and as
        points on the Campbell diagram; the latest replaces the last. As log_order_cuts."""
        return self._queue_frame(*rerun_listening.identification_frame(rows))

    def _queue_frame(self, header: dict, arrays: dict) -> bool:
        """One frame for the worker as it is (counted as one item)."""
        if self.mode == "off":
            return False
        with self._lock:
            if self._closing or self._queued >= self.queue_size:
                self._counts["dropped"] += 1
                return False
            self._queue.append(("frame", header, arrays))
            self._queued += 1
            self._submitted += 1
        self._wake.set()
        return True

    def wait_idle(self, timeout: float) -> bool:
        """Wait until every accepted item has been handled (logged or discarded).

        In save mode the worker writes what it has gathered first (see ``save_chunk_s``)."""
        deadline = time.monotonic() + timeout
        with self._idle:
            self._sync = True
        self._wake.set()
        with self._idle:
            while self._done < self._submitted:
                left = deadline - time.monotonic()
                if left <= 0 or self._thread is None or not self._thread.is_alive():
                    return self._done >= self._submitted
                self._idle.wait(min(left, 0.1))
        return True

    def close(self, timeout: float = 5.0) -> bool:
        """Hand over, finish and stop within ``timeout`` seconds; True if all went cleanly."""
        start = time.monotonic()
        with self._lock:
            if self._closed:
                return True
            self._closing = True
            self._deadline = start + max(0.0, timeout)
            self._drain_until = self._deadline - min(1.0, 0.25 * max(0.0, timeout))
            thread = self._thread
        self._wake.set()
        clean = True
        if thread is not None:
            thread.join(max(0.0, self._deadline - time.monotonic()))
            if thread.is_alive():  # writing to a worker that stopped reading: end it
                worker = self._worker
                if worker is not None and not worker.finishing:
                    self._kill(worker, "close timeout")
                    clean = False
                thread.join(1.0)
            clean = clean and self._clean
        else:  # never started: nothing was sent
            self._discard_queue()
        with self._lock:
            self._closed = True
            if self.mode != "off":
                self._state = "closed"
        return clean

    def __enter__(self) -> RerunStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ counters

    @property
    def logged(self) -> int:
        return self._counts["logged"]

    @property
    def dropped(self) -> int:
        return self._counts["dropped"]

    @property
    def discarded(self) -> int:
        return self._counts["discarded"]

    @property
    def errors(self) -> int:
        return self._counts["errors"]

    @property
    def state(self) -> str:
        """idle, connecting, streaming, offline (retrying), failed, off or closed."""
        return self._state

    def stats(self) -> dict:
        with self._lock:
            return {
                **self._counts,
                "queued": self._queued,
                "connect_attempts": self.connect_attempts,
                "state": self._state,
                "mode": self.mode,
                "last_error": self.last_error,
                "problem": self.problem,
                "restarts": self.restarts,
                "rerun_version": (self.worker_versions or {}).get("rerun"),
            }

    # ------------------------------------------------------------------ reporting

    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self._counts[key] += n

    def _report(self, key: str, message: str, level: int = logging.WARNING) -> None:
        """Log a message at ``level`` the first time for this key, at INFO afterwards (also the
        first time for the reports that set ``problem`` when the caller shows it: ``warn_problems``)."""
        first = key not in self._reported and (self.warn_problems or key not in PROBLEM_KEYS)
        self._reported.add(key)
        log.log(level if first else min(level, logging.INFO), message)

    def _error(self, key: str, message: str) -> None:
        with self._lock:
            self._counts["errors"] += 1
            self.last_error = message
        self._report(key, message)

    def _finish(self, n: int) -> None:
        if n:
            with self._idle:
                self._done += n
                self._idle.notify_all()

    def _discard(self, n: int) -> None:
        if n:
            with self._idle:
                self._counts["discarded"] += n
                self._done += n
                self._idle.notify_all()

    def _fail(self, problem: str) -> None:
        with self._lock:
            self.problem = problem
            self._state = "failed"
            self._restart_at = None

    # ------------------------------------------------------------------ the stream's thread

    def _run(self) -> None:
        """Start and restart workers, send them what is queued, and close at the end."""
        while True:
            self._wake.wait(0.1)
            self._wake.clear()
            now = time.monotonic()
            if self._closing and (now >= self._drain_until or self._nothing_queued()):
                break
            self._maybe_start_worker(now)
            worker = self._worker
            if worker is not None and worker.exited.is_set():
                self._worker_ended(worker)
                continue
            if worker is not None and not worker.ready:
                self._prepare_model()  # while it starts (importing rerun takes a second or two)
                continue  # what is queued waits for it
            if worker is None:
                self._discard_queue()  # no sink now
                if self._restart_at is None:  # and none to come
                    self._take_model(send=None)
                continue
            if not self._send_queued(worker, statuses=worker.state != "offline"):
                self._worker_ended(worker)
        self._shutdown()

    def _nothing_queued(self) -> bool:
        with self._lock:
            return not self._queue and self._model_slot is None and self._model_unsent is None

    def _prepare_model(self) -> None:
        """The latest model as plain data (rerun_scene), to be sent by _take_model."""
        with self._lock:
            job, self._model_slot = self._model_slot, None
        if job is None:
            return
        try:
            scene, arrays = model_scene(*job)
        except Exception as exc:  # noqa: BLE001 - a malformed model object must not stop the stream
            self._error("model", f"rerun stream: cannot convert the model ({type(exc).__name__}: {exc})")
            self._finish(1)
            return
        if self._model_unsent is not None:  # replaced before it was sent
            self._count("dropped")
            self._finish(1)
        self._model_unsent = ({"kind": "model", "scene": scene}, arrays)
        self._model_frame = self._model_unsent

    def _take_model(self, send) -> None:
        """Send the latest model (or, with send None, count it discarded)."""
        self._prepare_model()
        unsent, self._model_unsent = self._model_unsent, None
        if unsent is None:
            return
        if send is None:
            self._discard(1)
        else:
            header, arrays = unsent
            send({**header, "n": 1}, arrays, 1)

    def _batch(self) -> list:
        """Queued entries for one frame: up to batch_size statuses gathered for at most
        BATCH_WINDOW_S after the first, or one bulk block or other frame."""
        deadline = time.monotonic() + BATCH_WINDOW_S
        while True:
            with self._lock:
                enough = self._queued >= self.batch_size or (self._queue and self._queue[0][0] != "status")
                if enough or not self._queue or time.monotonic() >= deadline or self._closing or self._sync:
                    out, rows = [], 0
                    while self._queue and rows < self.batch_size:
                        entry = self._queue[0]
                        n = entry[2] if entry[0] == "block" else 1
                        if out and (entry[0] != "status" or out[-1][0] != "status"):
                            break
                        self._queue.popleft()
                        self._queued -= n
                        out.append(entry)
                        rows += n
                    return out
            time.sleep(0.01)

    def _send_queued(self, worker: _Worker, statuses: bool = True) -> bool:
        """Send the model and what is queued to a ready worker; False if it is gone.

        A worker without a viewer (offline) still gets the model, to draw when it connects;
        statuses are discarded here then, rather than piped over to be discarded there."""

        def send(header: dict, arrays: dict, n: int) -> None:
            with self._lock:
                self._seq += 1
                seq = self._seq
                worker.inflight[seq] = n
            wire.write_frame(worker.proc.stdin, {**header, "seq": seq}, arrays)

        try:
            self._take_model(send)
            if not statuses:
                self._discard_queue()
            batch = self._batch() if self._queue else []
            if batch and batch[0][0] == "block":
                cols, n = batch[0][1], batch[0][2]
                for a in range(0, n, FRAME_ROWS):
                    part = {k: v[a : a + FRAME_ROWS] for k, v in cols.items()}
                    k = part["t"].size
                    send(*_statuses_frame(0, part, k), k)
            elif batch and batch[0][0] == "frame":
                send(batch[0][1], batch[0][2], 1)
            elif batch:
                cols = columns_from_statuses([entry[1] for entry in batch])
                send(*_statuses_frame(0, cols, len(batch)), len(batch))
            with self._lock:
                sync, self._sync = self._sync, False
            if sync:
                send({"kind": "sync"}, {}, 0)
        except (OSError, ValueError):  # a closed or broken pipe: the worker is gone
            return False
        return True

    def _discard_queue(self) -> None:
        with self._lock:
            n = self._queued
            self._queue.clear()
            self._queued = 0
            self._sync = False
        self._discard(n)

    # ------------------------------------------------------------------ workers

    def _maybe_start_worker(self, now: float) -> None:
        if self._worker is not None or self._restart_at is None or now < self._restart_at:
            return
        if self._closing and self._generation > 0:  # no restarts while closing (the first start is due)
            return
        path = self.path
        if self.mode == "save" and self._generation > 0:  # never overwrite what the last one wrote
            stem, suffix = os.path.splitext(self.path)
            path = f"{stem}.{self._generation}{suffix or '.rrd'}"
            log.info("rerun stream: continuing in %s", path)
        try:
            proc = self._worker_process()
        except OSError as exc:
            problem = f"rerun stream: cannot start the rerun worker with {self.python!r} ({exc}); not streaming"
            self._error("worker-start", problem)
            self._fail(problem)
            return
        worker = _Worker(proc, self._generation, path)
        self._generation += 1
        self._restart_at = None
        self._worker = worker
        self.worker_pid = proc.pid
        if self.mode == "save":
            self.files.append(path)
        with self._lock:
            if self._state not in ("failed", "closed"):
                self._state = "connecting"
        threading.Thread(target=self._read_events, args=(worker,), name="rerun-stream-events", daemon=True).start()
        try:
            wire.write_frame(proc.stdin, {**self._config, "path": path, **self._restart_config})
            if self._model_frame is not None:  # a new worker draws the last model at once
                header, arrays = self._model_frame
                with self._lock:
                    self._seq += 1
                    seq = self._seq
                wire.write_frame(proc.stdin, {**header, "seq": seq, "n": 0}, arrays)
        except OSError:
            pass  # it died at once: _read_events sees it

    def _worker_process(self) -> subprocess.Popen:
        """The worker under ``self.python``; stderr is this process's (rerun's own log lines)."""
        env = dict(os.environ)
        env.setdefault("RUST_LOG", QUIET_RUST_LOG)
        if os.path.realpath(self.python) != os.path.realpath(sys.executable):
            for name in _INTERPRETER_VARIABLES:  # another interpreter: none of this one's settings
                env.pop(name, None)
        proc = subprocess.Popen(
            [self.python, "-c", BOOTSTRAP, WORKER_DIR], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, close_fds=True
        )
        if self.worker_niceness:  # (set from here: a preexec_fn is unsafe in a process with threads)
            try:
                niceness = os.getpriority(os.PRIO_PROCESS, 0) + self.worker_niceness
                os.setpriority(os.PRIO_PROCESS, proc.pid, max(-20, min(19, niceness)))
            except (AttributeError, OSError):  # not POSIX, or not allowed: it runs as this process does
                pass
        return proc

    def _kill(self, worker: _Worker, why: str) -> None:
        if worker.returncode is None and worker.proc.poll() is None:
            worker.killed_for = why
            worker.proc.kill()  # SIGKILL, this worker's pid only

    def _read_events(self, worker: _Worker) -> None:
        """Read one worker's events until it exits; kill it if it goes silent."""
        fd = worker.proc.stdout.fileno()
        buffer = bytearray()
        while True:
            try:
                ready, _, _ = select.select([fd], [], [], 0.25)
                chunk = os.read(fd, 65536) if ready else None
            except OSError:
                chunk = b""
            if chunk == b"":
                break
            if chunk:
                buffer += chunk
                worker.last_event = time.monotonic()
                for event in wire.decode_events(buffer):
                    self._on_event(worker, event)
            limit = self.stall_timeout_s if worker.ready else self.start_timeout_s
            if time.monotonic() - worker.last_event > limit and worker.killed_for is None and not worker.finishing:
                self._error(
                    "worker-stalled",
                    f"rerun stream: the rerun worker (pid {worker.proc.pid}) sent nothing for {limit:g} s; killed it",
                )
                self._kill(worker, "stalled")
        worker.returncode = worker.proc.wait()
        with self._lock:
            lost = sum(worker.inflight.values())
            worker.inflight.clear()
        self._discard(lost)
        worker.exited.set()
        self._wake.set()

    def _on_event(self, worker: _Worker, event: dict) -> None:
        kind = event.get("ev")
        if kind == "done":
            self._on_done(worker, event)
        elif kind == "ready":
            worker.ready = True
            self.worker_versions = {k: event.get(k) for k in ("rerun", "python", "numpy")}
            if event.get("note"):
                log.info("rerun stream: %s", event["note"])
            self._wake.set()
        elif kind == "state":
            state = "offline" if event.get("state") == "lost" else str(event.get("state"))
            worker.state = state
            with self._lock:
                if self._state not in ("closed",):
                    self._state = state
            self._wake.set()
        elif kind == "error":
            self._error(str(event.get("key", "worker")), str(event.get("message", "")))
            if event.get("key") in ("save-open", "spawn"):
                self.problem = str(event.get("message"))
        elif kind == "problem":
            problem = str(event.get("message", "rerun worker: unavailable"))
            self._error("unavailable", f"rerun stream disabled: {problem}")
            self._fail(problem)
        elif kind == "info":
            log.info("%s", event.get("message", ""))
        elif kind == "attempt":
            self.connect_attempts += 1
        elif kind == "viewer":
            self.viewer_pid = int(event["pid"])
        elif kind == "finishing":
            worker.finishing = True
        elif kind == "closed":
            worker.closed_clean = bool(event.get("clean"))

    def _on_done(self, worker: _Worker, event: dict) -> None:
        """A frame handled: its items logged or discarded by the worker."""
        with self._lock:
            n = worker.inflight.pop(int(event.get("seq", -1)), 0)
            logged, discarded = int(event.get("logged", 0)), int(event.get("discarded", 0))
            self._counts["logged"] += logged
            self._counts["discarded"] += discarded
            if logged:
                self._failures_in_a_row = 0
        self._finish(n)

    def _worker_ended(self, worker: _Worker) -> None:
        """A worker exited: decide whether (and when) the next one starts."""
        worker.exited.wait(5.0)
        if self._worker is worker:
            self._worker = None
        code = worker.returncode
        now = time.monotonic()
        if self._closing:
            return
        if code == EXIT_UNAVAILABLE:
            self._fail(self.problem or "rerun worker: no usable rerun-sdk")
        elif code == EXIT_FAILED:
            self._fail(self.problem or self.last_error or "rerun worker: the sink failed")
        elif code == EXIT_LOST:  # the ordinary way to reconnect: a fresh worker
            self._restart_config = {"quiet_offline": True, "reconnect": True}
            self._restart_at = now + self.reconnect_interval_s
            with self._lock:
                self._state = "offline"
        else:
            self._failures_in_a_row += 1
            why = worker.killed_for or (f"signal {-code}" if code is not None and code < 0 else f"exit status {code}")
            if self._failures_in_a_row > self.max_restarts:
                problem = f"rerun stream: the rerun worker ended {self._failures_in_a_row} times in a row ({why}); given up"
                self._error("gave-up", problem)
                self._fail(problem)
                return
            if code != EXIT_OK or worker.killed_for is None:
                self._error("worker-died", f"rerun stream: the rerun worker (pid {worker.proc.pid}) ended ({why}); restarting it")
            self.restarts += 1
            self._restart_config = {"quiet_offline": True, "reconnect": self.mode != "save"}
            self._restart_at = now + (0.0 if self.mode == "save" else self.reconnect_interval_s)
            with self._lock:
                self._state = "offline"

    def _shutdown(self) -> None:
        """close(): what is left in the queue is discarded, the worker finishes or is ended."""
        self._discard_queue()
        with self._lock:
            slot, self._model_slot = self._model_slot, None
            unsent, self._model_unsent = self._model_unsent, None
        self._discard((slot is not None) + (unsent is not None))
        worker = self._worker  # kept: close() must not kill a worker that is finishing
        if worker is None or worker.exited.is_set():  # gone before the close: its end is reported already
            return
        left = self._deadline - time.monotonic() if math.isfinite(self._deadline) else 5.0
        if worker.ready and not worker.exited.is_set():
            try:
                wire.write_frame(worker.proc.stdin, {"kind": "close", "budget_s": max(0.0, left - 0.2)})
                worker.proc.stdin.close()
            except OSError:
                pass
        elif not worker.exited.is_set():
            self._kill(worker, "closed before it was ready")
        end = time.monotonic() + max(0.0, left - 0.1)  # decided before close()'s own deadline
        while not worker.exited.wait(0.05):
            if time.monotonic() >= end:
                break
        if not worker.exited.is_set():
            if worker.finishing:  # all of it in rerun's hands; left: the flush and footer (local disk)
                log.info(
                    "rerun stream: the worker (pid %d) is still finishing the .rrd (flush, footer); leaving it to finish",
                    worker.proc.pid,
                )
                return
            self._kill(worker, "close timeout")
            self._clean = False
            worker.exited.wait(2.0)
        elif worker.closed_clean is not True or worker.returncode != EXIT_OK:
            self._clean = False


def replay_recording(path: str | os.PathLike) -> RerunStream:
    """The bag replay's .rrd stream (replay.rrd_stream): saved to ``path``, with a queue that
    takes a whole replay at once. Made before the analysis, its worker's start (importing
    rerun, ~2 s) overlaps it."""
    return RerunStream("save", path=os.fspath(path), application_id="gear_dynamics_replay", queue_size=2**62)
