"""`gear-dynamics replay BAG`: the command's options, and the command, which starts the slow
starters among the outputs before anything else (docs/performance.md, section 3).

The replay itself (:mod:`gear_dynamics_ros.replay`: see there for what it reads, computes and
writes) needs numpy, scipy and the bag readers, ~1.7 s of imports. Two of its outputs start
slowly too: the .rrd's rerun worker (a process that imports rerun, ~2 s) and the Campbell PNG
(importing matplotlib, ~1.3 s). This module imports neither (numpy only), so the command
starts both as child processes first (:class:`EarlyOutputs`), then imports the replay, reads,
builds the model and analyses while they get ready on the machine's other core;
replay.write_outputs then hands them their data.

Until the outputs are written the early .rrd is ``replay.partial.rrd`` in the output folder;
write_outputs renames it ``replay.rrd`` (failed or not, as before). A replay that fails (a
bag that cannot be read, an unknown topic, a bad gear-set file) ends both children and
removes that file, and the output folder if the command made it and it is empty: what an
earlier replay wrote there stays as it was.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .model.kinematics import MEMBERS

#: the .rrd's name while the replay runs
PARTIAL_RRD = "replay.partial.rrd"


def add_replay_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="rosbag2 folder (metadata.yaml + .mcap or .db3), or an .mcap or .db3 file")
    p.add_argument("--speed-topic", metavar="T", help="topic carrying the speed (default: from the bag, see --help)")
    p.add_argument("--field", metavar="PATH", help="numeric field: data, velocity[2], velocity[name=sun_joint], a.b[0].c")
    p.add_argument("--member", choices=MEMBERS, help="which member's speed the topic carries")
    p.add_argument("--units", choices=("rpm", "rad/s", "Hz"), help="units of the speed values")
    p.add_argument("--config", metavar="GEARSET.yaml", help="gear-set file (default: the one recorded in the bag)")
    p.add_argument("--output", metavar="DIR", help="output folder (default: <bag>-replay)")
    p.add_argument(
        "--timeline-period",
        type=float,
        default=0.01,
        metavar="S",
        help="timeline and MCAP resolution in seconds; 0 = every accepted sample (default 0.01)",
    )
    p.add_argument("--no-rrd", action="store_true", help="do not write the rerun recording")
    p.add_argument("--progress", choices=("auto", "on", "off"), default="auto", help="progress bar on standard error")
    p.add_argument(
        "--vibration",
        action="append",
        metavar="TOPIC,CHANNEL,UNIT,ANGLE_DEG,RATE[,TYPE]",
        help="a vibration channel to analyse (repeatable; TYPE vibration_chunk (default) | float32_array |"
        " float64_array); default: the node's vibration_channels recorded in the bag",
    )
    p.add_argument("--scheduler", metavar="ADDRESS", help="analyse the vibration channels on this Dask cluster")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes of the local Dask cluster (default: one per core)")
    p.add_argument("--serial", action="store_true", help="analyse the vibration channels in this process, one after another")


def output_folder(bag: str | Path, output: str | None) -> Path:
    """--output, else ``<bag>-replay`` beside the bag (``<stem>-replay`` for a file)."""
    bag = Path(bag)
    return Path(output) if output else bag.parent / f"{bag.stem if bag.is_file() else bag.name}-replay"


class EarlyOutputs:
    """The outputs' child processes, started before the replay: the Campbell PNG's drawing
    process (viz.png_process) and, with ``rrd``, the .rrd's stream (viz.rerun_stream), saving
    to ``output/replay.partial.rrd``."""

    def __init__(self, output: Path, rrd: bool):
        from .viz.png_process import PngProcess

        self.output = output
        self.made_folder = not output.exists()  # (the rerun worker makes it for its file)
        self.png = PngProcess()
        self.stream = None
        if rrd:
            from .viz.rerun_stream import replay_recording

            self.stream = replay_recording(output / PARTIAL_RRD)

    def discard(self) -> None:
        """No outputs after all (the replay failed): end both children, remove the file the
        stream began and the output folder if it was made for it and is empty."""
        self.png.close()
        if self.stream is not None:
            self.stream.close(timeout=2.0)  # a worker not ready yet is ended at once
            for name in self.stream.files:
                Path(name).unlink(missing_ok=True)
        if self.made_folder:
            try:
                self.output.rmdir()
            except OSError:
                pass  # not made after all, or something else is in it


def run_replay_command(args) -> int:
    t0 = time.perf_counter()
    output = output_folder(args.bag, args.output)
    # before the replay's imports; a bag that is not there fails at once, with nothing to start
    early = EarlyOutputs(output, rrd=not args.no_rrd) if Path(args.bag).exists() else None
    try:
        from .model.gearset_file import GearSetError
        from .recording.bag_reader import BagError
        from .replay import _print_report, _progress, replay, write_outputs

        update, done = _progress(args.progress)
        try:
            result = replay(
                args.bag,
                args.speed_topic,
                args.field,
                args.member,
                args.units,
                args.config,
                progress=update,
                vibration=args.vibration,
                scheduler=args.scheduler,
                workers=args.workers,
                serial=args.serial,
                listen_later=True,  # the channels' tasks run while write_outputs writes the speed's outputs
            )
        except (BagError, GearSetError, ValueError) as exc:
            done()
            if early is not None:
                early.discard()
            print(f"gear-dynamics replay: error: {exc}", file=sys.stderr)
            return 2
        done()
        helpers = {"stream": early.stream, "png": early.png} if early is not None else {}
        paths = write_outputs(result, output, args.timeline_period, rrd=not args.no_rrd, **helpers)
    except BaseException:
        if early is not None:  # an error of this program, or Ctrl-C: no child left behind
            early.discard()
        raise
    _print_report(result, paths, time.perf_counter() - t0)
    return 0
