"""The node's MCAP recorder: batches of CDR payloads handed to a writer thread.

A thin ROS adapter over :class:`gear_dynamics_ros.recording.mcap_log.Rosbag2McapWriter`
(which knows nothing of ROS): ``on_serialized`` queues a batch of payloads of one topic as
one item (the node hands over everything it took or published in one callback); a writer
thread, which wakes every HAND_OVER_S (not at every item: at 500 Hz that was 1,000 wake-ups
and GIL hand-overs a second, each taken from the node's thread), writes them
(``Rosbag2McapWriter.write_many`` where the writer has it, else one ``write`` each:
:func:`write_many`), closing chunks on time. ``on_message`` does the same
for one rclpy message (``rclpy.serialization.serialize_message``). Loaded by the node's
recorder loading when the parameter ``mcap_enabled`` is true (:func:`create_recorder`).
"""

from __future__ import annotations

import atexit
import dataclasses
import os
import threading
import weakref
from collections import deque
from collections.abc import Callable, Mapping

from ..model.gearset_file import example_path
from ..recording import msgdefs
from ..recording.mcap_log import (
    GEAR_DYNAMICS_METADATA,
    Rosbag2McapWriter,
    _log,
    default_log_path,
    gear_dynamics_metadata,
    header_stamp_ns,
)

_CLOSE = object()
_METADATA = object()
#: how often the writer thread takes what was queued [s]; it wakes sooner when half the queue is full
HAND_OVER_S = 0.02


def write_many(writer: Rosbag2McapWriter, topic: str, payloads, log_times_ns, publish_times_ns=None) -> int:
    """``writer.write_many`` where the writer has it, else one ``write`` per payload; the number written."""
    many = getattr(writer, "write_many", None)
    if many is not None:
        return int(many(topic, payloads, log_times_ns, publish_times_ns))
    publish = [None] * len(payloads) if publish_times_ns is None else [None if t is None else int(t) for t in publish_times_ns]
    return sum(writer.write(topic, data, int(t), pt) for data, t, pt in zip(payloads, log_times_ns, publish, strict=True))


class McapRecorder:
    """What the node calls: on_serialized / on_message / on_metadata / close, cheap and never raising.

    ``threaded=True`` (default): the callback serializes the message (the CDR bytes are taken
    at once, so the node may reuse its message objects) and hands it to a writer thread
    through a deque that it empties every HAND_OVER_S (``deque.append`` is atomic: safe even
    from a signal handler, which never touches the thread's wake-up event); beyond
    ``queue_size`` queued messages a message is dropped and counted, the callback never
    blocks. The writer thread closes chunks on time even when no message comes.
    ``threaded=False``: everything in the caller's thread (call :meth:`poll` from a timer).
    Other keyword arguments go to :class:`Rosbag2McapWriter`.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        threaded: bool = True,
        queue_size: int = 10000,
        on_error: Callable[[str], None] | None = None,
        logger=None,
        **writer_options,
    ):
        from rclpy.serialization import serialize_message  # the ROS environment is needed from here on

        self._serialize = serialize_message
        self._logger = logger
        self._on_error = on_error
        self.writer = Rosbag2McapWriter(path, on_error=on_error, logger=logger, **writer_options)
        self.path = self.writer.path
        self.queue_size = int(queue_size)
        self._closing = False
        self._queue_dropped = 0
        self._failed_messages = 0
        self._queued = 0  # messages in the queue (batches count their payloads)
        self._queued_lock = threading.Lock()
        self._reported_types: set[str] = set()
        self._queue: deque | None = None
        self._wake = threading.Event()  # set when half the queue is full (never from close: see above)
        self._thread: threading.Thread | None = None
        if threaded and self.writer.healthy:
            self._queue = deque()
            self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
            self._thread.start()
        # a recorder the program forgot to close is closed at interpreter exit (the writer
        # thread is a daemon: it would otherwise die with the last chunk and no summary)
        ref = weakref.ref(self)

        def close_at_exit() -> None:
            recorder = ref()
            if recorder is not None:
                recorder.close(timeout=10.0)

        self._close_at_exit = close_at_exit
        atexit.register(close_at_exit)

    # ------------------------------------------------------------------ state

    @property
    def healthy(self) -> bool:
        return self.writer.healthy

    @property
    def error(self) -> str | None:
        return self.writer.error

    @property
    def messages_written(self) -> int:
        return self.writer.messages_written

    @property
    def messages_dropped(self) -> int:
        """Dropped for any reason: queue full, fault, after close, unserializable."""
        return self._queue_dropped + self._failed_messages + self.writer.messages_dropped

    @property
    def queue_dropped(self) -> int:
        return self._queue_dropped

    @property
    def queued(self) -> int:
        return self._queued

    kind = "mcap"
    logs_own_problems = True  # the writer reports its fault once, on the node's logger

    @property
    def problem(self) -> str | None:
        """Why nothing more is recorded (full disk, unwritable directory, ...), None while it records."""
        return self.writer.error

    def diagnostics(self) -> dict:
        state = "failed" if not self.writer.healthy else ("closed" if self._closing else "recording")
        return {
            "state": state,
            "file": str(self.path),
            "messages_written": self.messages_written,
            "messages_dropped": self.messages_dropped,
            "queued": self.queued,
        }

    # ------------------------------------------------------------------ node interface

    def on_message(self, topic: str, msg_type: str | None, msg, stamp_ns: int, qos=None, **context) -> bool:
        """Record ``msg`` (an rclpy message) on ``topic``; ``stamp_ns``: receive/publish time.

        ``msg_type`` 'pkg/msg/Type' (None: from the message class); ``qos`` (first call per
        topic counts): an rclpy QoSProfile, a depth, a dict, or None. True if accepted.
        Other keyword arguments (the node's ``published``, ``accepted``, ``reason``) are ignored.
        """
        if self._closing or not self.writer.healthy:
            self._failed_messages += 1
            return False
        try:
            if msg_type is None:
                msg_type = msgdefs.type_name_of(msg)
            data = self._serialize(msg)
            publish = header_stamp_ns(msg)
        except Exception as exc:  # noqa: BLE001 - a bad message must not raise into the node's callback
            self._failed_messages += 1
            self._report_bad(topic, msg_type, exc)
            return False
        return self.on_serialized(topic, msg_type, [data], [stamp_ns], None if publish is None else [publish], qos) == 1

    def on_serialized(self, topic: str, msg_type: str, payloads, log_times_ns, publish_times_ns=None, qos=None) -> int:
        """Record CDR payloads of one topic (log times [ns]; publish times, None: the log times); how many were accepted."""
        n = len(payloads)
        if self._closing or not self.writer.healthy:
            self._failed_messages += n
            return 0
        item = (topic, msg_type, payloads, log_times_ns, publish_times_ns, qos)
        if self._queue is None:
            return self._write(item)
        with self._queued_lock:
            if self._queued + n > self.queue_size:
                self._queue_dropped += n
                return 0
            self._queued += n
            filling = self._queued > self.queue_size // 2
        self._queue.append(item)
        if filling:
            self._wake.set()
        return n

    def on_metadata(self, name: str, data: Mapping[str, str]) -> bool:
        """A metadata record (str keys and values; a TypeError otherwise, at the call)."""
        if not isinstance(name, str) or not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
            raise TypeError("MCAP metadata: the name, keys and values must be str")
        if self._closing or not self.writer.healthy:
            return False
        if self._queue is None:
            return self.writer.add_metadata(name, data)
        self._queue.append((_METADATA, name, dict(data)))  # never dropped (rare, small)
        return True

    def poll(self) -> None:
        """Unthreaded mode: close the open chunk when it is due (call from a timer, e.g. 10 Hz)."""
        if self._queue is None:
            self.writer.maybe_flush()

    def close(self, timeout: float | None = None) -> None:
        """Write what is queued, then close the file (summary, footer). Idempotent.

        Safe from a signal handler. ``timeout`` bounds the wait for the writer thread.
        """
        if not self._closing:
            self._closing = True
            if self._queue is not None:
                self._queue.append(_CLOSE)  # the thread sees it within HAND_OVER_S
            atexit.unregister(self._close_at_exit)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)
            if self._thread.is_alive():
                return  # the thread closes the writer when it gets there
        self.writer.close()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ internals

    def _report_bad(self, topic: str, msg_type, exc: Exception) -> None:
        key = f"{topic} {msg_type}"
        if key not in self._reported_types:
            self._reported_types.add(key)
            (self._logger or _log).warning(f"MCAP log {self.path}: cannot record a message on {topic} ({msg_type}): {exc!r}")

    def _write(self, item) -> int:
        topic, msg_type, payloads, log_ns, publish_ns, qos = item
        try:
            known = self.writer.topic_type(topic)
            if known is None:
                if not self.writer.add_topic(topic, msg_type, qos):
                    self._failed_messages += len(payloads)
                    return 0
            elif known != msg_type and known != msgdefs.normalize_type_name(msg_type):
                raise TypeError(f"{topic} is recorded as {known}, not {msg_type}")
            return write_many(self.writer, topic, payloads, log_ns, publish_ns)
        except Exception as exc:  # noqa: BLE001 - e.g. a type without definition; count and go on
            self._failed_messages += len(payloads)
            self._report_bad(topic, msg_type, exc)
            return 0

    def _run(self) -> None:
        pending = self._queue
        writer = self.writer
        closing = False
        while not closing:
            due = writer.flush_due_in()
            self._wake.wait(HAND_OVER_S if due is None else min(HAND_OVER_S, max(due, 0.0)))
            self._wake.clear()
            while pending and not closing:
                item = pending.popleft()
                closing = item is _CLOSE
                try:
                    if closing:
                        pass
                    elif item[0] is _METADATA:
                        writer.add_metadata(item[1], item[2])
                    else:
                        with self._queued_lock:
                            self._queued -= len(item[2])
                        self._write(item)
                except Exception as exc:  # noqa: BLE001 - the writer thread must outlive any single failure
                    self._failed_messages += 1
                    self._report_bad("(writer thread)", None, exc)
            try:
                writer.maybe_flush()
            except Exception as exc:  # noqa: BLE001 - as above
                self._failed_messages += 1
                self._report_bad("(writer thread)", None, exc)
        writer.close()


def write_message(writer: Rosbag2McapWriter, topic: str, msg, log_time_ns: int, *, msg_type: str | None = None, qos=None) -> bool:
    """Serialize an rclpy message and write it with ``writer``, registering the topic on first use."""
    from rclpy.serialization import serialize_message

    if writer.topic_type(topic) is None:
        # False only when the writer is closed or has failed: write() below then counts the drop
        writer.add_topic(topic, msg_type or msgdefs.type_name_of(msg), qos)
    return writer.write(topic, serialize_message(msg), log_time_ns, header_stamp_ns(msg))


def create_recorder(node, **options) -> McapRecorder | None:
    """The recorder for gear_dynamics_ros.ros.node's recorder loading (``mcap_enabled``).

    Records into ``node.output_dir`` (:func:`default_log_path`), reports through
    ``node.get_logger()``, and writes the ``gear_dynamics`` metadata record from
    ``node.config`` (its ``gearset_file``, "" = the paper's example, and all its values).
    """
    output_dir = getattr(node, "output_dir", None)
    if output_dir is None:
        return None
    logger = node.get_logger()
    recorder = McapRecorder(default_log_path(output_dir), logger=logger, **options)
    config = getattr(node, "config", None)
    try:
        params = dataclasses.asdict(config) if dataclasses.is_dataclass(config) else {}
        gearset = str(getattr(config, "gearset_file", "") or "") or str(example_path())
        recorder.on_metadata(GEAR_DYNAMICS_METADATA, gear_dynamics_metadata(gearset, params))
    except (OSError, TypeError, ValueError) as exc:
        logger.warning(f"MCAP log {recorder.path}: the {GEAR_DYNAMICS_METADATA} metadata record is not written: {exc}")
    return recorder
