"""Small shims over the rclpy differences between Humble, Jazzy and Kilted.

The node and the speed ramp use only rclpy APIs that exist in Humble (rclpy 3.3); the
few places where the distributions behave differently go through this module:

- ``rclpy.init(args=..., signal_handler_options=SignalHandlerOptions.NO)``: Humble and
  newer. The programs install their own SIGINT/SIGTERM handlers (:func:`install_stop_handlers`)
  so that they stop *before* the context is shut down and can still log and publish while
  they write their outputs. Should ``signal_handler_options`` be missing (older rclpy),
  rclpy's own handlers stay and the spin loop ends through
  :data:`SHUTDOWN_EXCEPTIONS` instead.
- How a spin ends on a signal with rclpy's own handlers: ``KeyboardInterrupt`` (Foxy,
  Galactic, and Humble for SIGINT in some set-ups) or
  ``rclpy.executors.ExternalShutdownException`` (Humble and newer when the context is shut
  down by the signal handler); both are in :data:`SHUTDOWN_EXCEPTIONS`.
- ``Publisher.topic_name`` / ``Subscription.topic_name``: read with a fallback, see
  :func:`topic_name`.
- ``rclpy.try_shutdown()``: Humble and newer (used by :func:`shutdown`).
- MultiThreadedExecutor callbacks still running at shutdown: :func:`drain`.
- The reception time of a message: subscription callbacks with a MessageInfo argument
  exist from Iron on (Jazzy, Kilted), not in Humble; :func:`subscribe_batches` hides the difference.
- Taking every queued message in one callback: :func:`subscribe_batches` and
  :func:`take_all` use ``Subscription.handle.take_message(msg_type, raw)``, which the
  executors themselves call on Humble, Jazzy and Kilted (``Executor._take_subscription``);
  it returns ``(message, info)`` with ``info`` a dict (``source_timestamp``,
  ``received_timestamp`` on all three; ``publication_sequence_number`` and
  ``reception_sequence_number`` from Iron on; ``publisher_gid`` from Kilted on), or None
  when the queue is empty. :func:`message_info_arrays` reads those fields where present.
- The executor (:func:`create_executor`): ``rclpy.experimental.EventsExecutor`` where rclpy
  has it (the Jazzy and Kilted rclpy of this repository's wheels; not Humble), else ``SingleThreadedExecutor``.
  The EventsExecutor calls a subscription callback of the MessageInfo kind with one argument,
  the ``(message, info)`` tuple, where the Python executors pass two; the callbacks of
  :func:`subscribe_batches` take either form.
- Publishers without rclpy's default QoS-event handlers: ``PublisherEventCallbacks(
  use_default_callbacks=False)``, in ``rclpy.qos_event`` on Humble and ``rclpy.event_handler``
  from Iron on (:func:`create_quiet_publisher`).

rclpy APIs used here: rclpy.init, rclpy.ok, rclpy.try_shutdown, rclpy.signals.SignalHandlerOptions,
rclpy.executors.ExternalShutdownException, Publisher.topic_name, Subscription.topic_name,
rclpy.task.Future.done / exception (the executor's private ``_futures``, see :func:`drain`),
Node.create_subscription (with a MessageInfo callback where rclpy.subscription.Subscription.CallbackType exists,
and ``raw=True``), Subscription.handle (a context manager) and its take_message.
"""

from __future__ import annotations

import inspect
import signal
import time
from collections.abc import Callable

import rclpy

try:  # Humble and newer
    from rclpy.executors import ExternalShutdownException
except ImportError:  # pragma: no cover - older than Humble

    class ExternalShutdownException(Exception):  # type: ignore[no-redef]
        """Placeholder: this rclpy never raises it."""


#: what a spin may raise when the process is asked to stop (see the module docstring)
SHUTDOWN_EXCEPTIONS = (KeyboardInterrupt, ExternalShutdownException)


def init(args: list[str] | None) -> bool:
    """``rclpy.init`` without rclpy's signal handlers when possible.

    Returns True when rclpy installed no signal handlers (the caller installs its own
    with :func:`install_stop_handlers`), False when rclpy's handlers are in place.
    """
    try:
        from rclpy.signals import SignalHandlerOptions
    except ImportError:  # pragma: no cover - older than Humble
        rclpy.init(args=args)
        return False
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return True


def install_stop_handlers(on_stop: Callable[[str], None]) -> Callable[[], None]:
    """Call ``on_stop(signal_name)`` on SIGINT and SIGTERM; returns a function restoring the old handlers.

    A second signal while stopping raises KeyboardInterrupt, so that a stuck shutdown can
    still be interrupted from the keyboard.
    """
    previous = {}
    seen = []

    def handler(signum, _frame):
        name = signal.Signals(signum).name
        if seen:
            raise KeyboardInterrupt(name)
        seen.append(name)
        on_stop(name)

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)

    def restore():
        for sig, old in previous.items():
            signal.signal(sig, old)

    return restore


def topic_name(entity, fallback: str) -> str:
    """Fully resolved topic name of a publisher or subscription (``fallback`` if rclpy cannot say)."""
    try:
        name = entity.topic_name
    except Exception:  # noqa: BLE001 - older rclpy, or an entity already destroyed
        return fallback
    return name if isinstance(name, str) and name else fallback


def drain(executor, timeout_s: float = 10.0) -> None:
    """Wait for the callbacks a MultiThreadedExecutor has handed to its threads but not finished.

    Call after the last spin_once (and executor.shutdown), before destroying the node: a
    callback that started after ``destroy_node`` would fail ("destruction was requested").
    Reads the executor's private ``_futures`` list (Humble to Kilted); without it, nothing
    to wait for. Exceptions of those callbacks are fetched, so that none is printed.
    """
    deadline = time.monotonic() + timeout_s
    for task in list(getattr(executor, "_futures", ())):
        while not task.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        if task.done():
            try:
                task.exception()
            except Exception:  # noqa: BLE001 - cancelled, or an rclpy without exception()
                pass


def create_quiet_publisher(node, msg_type, topic: str, qos):
    """``create_publisher`` without rclpy's default QoS-event handlers.

    Each default handler (offered incompatible QoS; incompatible type from Jazzy on) is a
    Waitable that the executor adds to its wait set and asks about at every wake-up: ~13 µs
    each here, ~100 µs per speed message for the node's publishers at 500 Hz (docs/ros.md,
    "QoS events"). A subscriber with incompatible QoS still says so on its side (rclpy,
    rclcpp and ``ros2 topic echo`` warn "offering incompatible QoS")."""
    try:
        from rclpy.event_handler import PublisherEventCallbacks  # Iron and newer
    except ImportError:  # Humble
        from rclpy.qos_event import PublisherEventCallbacks
    return node.create_publisher(msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))


def supports_message_info() -> bool:
    """Whether subscription callbacks can receive the rmw MessageInfo (Iron and newer; not Humble)."""
    from rclpy.subscription import Subscription

    return hasattr(Subscription, "CallbackType")


def events_executor_class():
    """rclpy's EventsExecutor where this rclpy has it (Jazzy, Kilted), else None (Humble)."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return None
    return EventsExecutor


def create_executor(kind: str, context=None) -> tuple[object, str, str]:
    """(executor, the kind made, why it is not the one asked for or "") for ``kind`` in
    auto | events | single_threaded (the node parameter ``executor``).

    The EventsExecutor waits and dispatches in C++ (rclpy's Python executors rebuild their
    wait set and walk every entity in Python at each wake-up): measured here for a bare relay
    at 500 Hz, 8-12 % of a core against 22-33 % (bench/live_threads.py, docs/performance.md)."""
    from rclpy.executors import SingleThreadedExecutor

    if kind in ("auto", "events"):
        events = events_executor_class()
        if events is not None:
            return events(context=context), "events", ""
        if kind == "events":
            why = "this rclpy has no rclpy.experimental.EventsExecutor"
            return SingleThreadedExecutor(context=context), "single_threaded", why
    return SingleThreadedExecutor(context=context), "single_threaded", ""


def take_all(subscription, limit: int) -> list[tuple[bytes, dict]]:
    """Up to ``limit`` messages waiting on a raw subscription, oldest first, as (payload, info dict)."""
    out = []
    handle = subscription.handle
    with handle:
        for _ in range(limit):
            taken = handle.take_message(subscription.msg_type, True)
            if taken is None:
                break
            out.append(taken if isinstance(taken, tuple) else (taken, {}))
    return out


def coalescing_wait_s(info: dict, now_ns: int, window_s: float) -> float:
    """How long a callback waits before it takes the rest of its queue: until its first message
    has waited ``window_s`` since its reception (system clock, as the rmw stamps it), so that
    the messages of the window are taken and handled as one batch. Without a reception time
    (Humble) the window counts from the callback."""
    if window_s <= 0.0:
        return 0.0
    received = info.get("received_timestamp") if info else None
    waited_s = (now_ns - int(received)) * 1e-9 if received else 0.0
    return max(0.0, window_s - waited_s)


def _message_info_callback(callback: Callable[[object, dict], None]):
    """``callback(message, info)`` as rclpy's executors call a MessageInfo subscription callback:
    the Python executors with two arguments, the EventsExecutor with one ``(message, info)``
    tuple. Its signature says two parameters, so that rclpy makes it a MessageInfo callback
    (``Subscription.CallbackType.WithMessageInfo``: it tries one argument, then two)."""

    def either(*args):
        return callback(*args[0]) if len(args) == 1 else callback(*args)

    either.__signature__ = inspect.Signature(
        [inspect.Parameter(n, inspect.Parameter.POSITIONAL_OR_KEYWORD) for n in ("msg", "info")]
    )
    return either


def subscribe_batches(node, msg_type, topic: str, on_batch, qos, limit: int, callback_group=None, window_s: float = 0.0):
    """A raw subscription whose callback gets every message waiting: ``on_batch([(payload, info), ...])``.

    The executor takes the first message and calls back; the callback waits until that message
    is ``window_s`` old (:func:`coalescing_wait_s`), then takes the rest that are queued (at most
    ``limit`` in all), so a burst, or the messages of one window, cost one callback, not one each.
    """
    holder = []

    def first(msg, info) -> None:
        info = info if isinstance(info, dict) else {}
        batch = [(msg, info)]
        if holder:
            wait_s = coalescing_wait_s(info, time.time_ns(), window_s)
            if wait_s > 0.0:
                time.sleep(wait_s)  # (releases the GIL: the recorders' threads go on meanwhile)
            batch += take_all(holder[0], limit - 1)
        on_batch(batch)

    if supports_message_info():
        callback = _message_info_callback(first)
        sub = node.create_subscription(msg_type, topic, callback, qos, callback_group=callback_group, raw=True)
    else:  # Humble: the callback gets the payload only (its reception time is then the node's clock)
        sub = node.create_subscription(
            msg_type, topic, lambda msg: first(msg, None), qos, callback_group=callback_group, raw=True
        )
    holder.append(sub)
    return sub


def message_info_arrays(infos: list[dict]) -> tuple[list[int], list[int] | None, list | None]:
    """(received_timestamp, publication_sequence_number or None, publisher key or None) of each message.

    Sequence numbers count only where the rmw gives them (0 or the "unsupported" value
    2**64 - 1 mean none); the publisher key is the GID's bytes (Kilted) where there is one."""
    received = [int(i.get("received_timestamp") or 0) for i in infos]
    seq = [i.get("publication_sequence_number") for i in infos]
    if not seq or any(not isinstance(s, int) or s <= 0 or s >= 2**64 - 1 for s in seq):
        return received, None, None
    gids = [i.get("publisher_gid") for i in infos]
    if any(not isinstance(g, dict) for g in gids):
        return received, seq, None
    return received, seq, [bytes(g.get("data", b"")) for g in gids]


def shutdown() -> None:
    """Shut the default context down unless it already is (Humble's try_shutdown)."""
    try:
        rclpy.try_shutdown()
    except AttributeError:  # pragma: no cover - older than Humble
        if rclpy.ok():
            rclpy.shutdown()
