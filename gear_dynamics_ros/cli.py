"""`gear-dynamics`: the model from the command line, with no ROS needed.

    gear-dynamics modes [CONFIG] [--json]
    gear-dynamics response [CONFIG] [--stagger RAD ...] [--f-min HZ] [--f-max HZ] [--points N]
                           [--json | --csv FILE] [--plot FILE.png]
    gear-dynamics campbell [CONFIG] [--member sun|ring|carrier] [--json] [--plot FILE.png]
    gear-dynamics replay BAG ...            (see `gear-dynamics replay --help`)
    gear-dynamics recover IN OUT            (an MCAP log cut short, rewritten complete)

CONFIG defaults to the built-in paper example. Options override the file (stagger,
damping, held member) so that cases can be compared without editing YAML. Bad input exits
with status 2 and one line saying what is wrong.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import re
import sys

EXIT_USAGE = 2


class UsageError(Exception):
    pass


#: the studies' commands (gear_dynamics_ros/studies/commands.py, docs/studies.md)
STUDY_COMMANDS = {
    "calibrate": "fit free values of a gear-set file to observed resonances",
    "uncertainty": "Monte Carlo bands of every mode and of the mesh-force spectra (Dask)",
    "sensitivity": "Sobol indices of every mode's frequency (SALib, Dask)",
    "sweep": "design/tolerance sweep from a spec into a resumable Parquet store (Dask)",
    "replay-archive": "replay every bag under a folder (Dask)",
}


class _Warnings(logging.Handler):
    """The package's warnings (e.g. the loader's) on standard error, one line each, as errors are."""

    def emit(self, record: logging.LogRecord) -> None:
        print(f"gear-dynamics: {record.levelname.lower()}: {record.getMessage()}", file=sys.stderr)


def _show_warnings() -> None:
    logger = logging.getLogger("gear_dynamics_ros")
    if not any(isinstance(h, _Warnings) for h in logger.handlers):
        logger.addHandler(_Warnings(logging.WARNING))


_ANGLE = re.compile(r"^\s*([-+]?\d*\.?\d*(?:[eE][-+]?\d+)?)\s*\*?\s*(pi|π)?\s*(?:/\s*(\d+(?:\.\d*)?))?\s*(deg|rad)?\s*$")


def parse_angle(text: str) -> float:
    """'3.14159', 'pi', 'pi/2', '0.5pi', '90 deg' -> radians (no eval)."""
    m = _ANGLE.match(text)
    if not m or (not m.group(1) and not m.group(2)) or m.group(1) in ("+", "-", "."):
        raise argparse.ArgumentTypeError(f"{text!r} is not an angle: use radians (3.1416, pi, pi/2, 0.5pi) or '90 deg'")
    number = float(m.group(1)) if m.group(1) else 1.0
    if m.group(2):
        number *= math.pi
    if m.group(3):
        number /= float(m.group(3))
    if m.group(4) == "deg":
        if m.group(2):
            raise argparse.ArgumentTypeError(f"{text!r} mixes pi and deg")
        number = math.radians(number)
    return number


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number >= 0")
    return v


def _points(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 2 <= v <= 2_000_000:
        raise argparse.ArgumentTypeError(f"{v} is out of range (allowed: 2 to 2000000)")
    return v


def _add_model_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", default=None, help="gear-set YAML file (default: the paper's example)")
    p.add_argument("--held-member", choices=("sun", "ring", "carrier"), help="override which member is held")
    damping = p.add_mutually_exclusive_group()
    damping.add_argument("--modal-damping", type=_positive_float, metavar="ZETA", help="constant modal damping ratio ζ")
    damping.add_argument(
        "--proportional-damping", type=_positive_float, nargs=2, metavar=("EPS_S", "ETA_PER_S"), help="C = εK + ηM"
    )


def _terminal_columns() -> int:
    """What shutil.get_terminal_size() says, without importing shutil (see _Parser)."""
    try:
        columns = int(os.environ.get("COLUMNS", "0"))
    except ValueError:
        columns = 0
    if columns <= 0:
        try:
            columns = os.get_terminal_size(sys.__stdout__.fileno()).columns
        except (AttributeError, ValueError, OSError):
            columns = 0
    return columns or 80


class _Parser(argparse.ArgumentParser):
    """argparse's parser with the help width found here: argparse asks shutil for it at every
    add_argument(), and shutil's import (bz2, lzma, fnmatch) is 5-13 ms of every start
    (docs/performance.md, "Start-up"). The subcommands' parsers are of this class too."""

    def _get_formatter(self):
        return self.formatter_class(prog=self.prog, width=_terminal_columns() - 2)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line; the options of ``replay`` and ``recover`` are added only when ``command``
    is that one (they need their modules, numpy and the bag readers)."""
    parser = _Parser(prog="gear-dynamics", description="Double-helical planetary gear dynamics (Sondkar & Kahraman 2013).")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("modes", help="natural frequencies and mode types")
    _add_model_options(p)
    p.add_argument("--json", action="store_true", help="JSON on standard output")

    p = sub.add_parser("response", help="dynamic mesh forces over a mesh-frequency sweep")
    _add_model_options(p)
    p.add_argument("--stagger", type=parse_angle, action="append", metavar="RAD", help="γ_stg (repeat to compare cases)")
    p.add_argument("--f-min", type=_positive_float, default=100.0, metavar="HZ")
    p.add_argument("--f-max", type=_positive_float, default=10000.0, metavar="HZ")
    p.add_argument("--points", type=_points, default=2000, metavar="N")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="JSON on standard output")
    out.add_argument("--csv", metavar="FILE", help="write a CSV table")
    p.add_argument("--plot", metavar="FILE.png", help="plot in the style of the paper's Figs. 6-7")

    p = sub.add_parser("campbell", help="Campbell diagram of the excited modes")
    _add_model_options(p)
    p.add_argument("--stagger", type=parse_angle, metavar="RAD")
    p.add_argument("--member", choices=("sun", "ring", "carrier"), help="speed axis (default: the input member)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", metavar="FILE.png")

    # the replay's and recover's options need their modules (numpy, mcap, the bag readers):
    # they are added only when that command runs, so that --help imports nothing heavy
    p = sub.add_parser("replay", help="resonance analysis of a recorded bag (no ROS needed)")
    if command == "replay":
        from .replay_command import add_replay_arguments

        add_replay_arguments(p)
    p = sub.add_parser("recover", help="rewrite the readable part of a cut-short MCAP log into a complete file")
    if command == "recover":
        from .recording.recover import add_recover_arguments

        add_recover_arguments(p)
    for name, text in STUDY_COMMANDS.items():  # parsed by studies/commands.py, imported only when one runs
        sub.add_parser(name, help=text, add_help=False)
    return parser


def overrides_from_args(args, gearset_data: dict | None = None) -> dict:
    """Dotted-key overrides for the loader from the command-line options."""
    out: dict = {}
    if getattr(args, "modal_damping", None) is not None:
        out["damping"] = {"model": "modal", "modal_ratio": args.modal_damping}
    if getattr(args, "proportional_damping", None) is not None:
        eps, eta = args.proportional_damping
        out["damping"] = {"model": "proportional", "stiffness_coefficient": f"{eps} s", "mass_coefficient": f"{eta} 1/s"}
    if getattr(args, "held_member", None):
        out.update(held_member_overrides(args.held_member, gearset_data))
    return out


def held_member_overrides(held: str, data: dict | None) -> dict:
    """Hold ``held`` (θz rigid) and free the θz of the others unless the file supports them."""
    out = {"operation.held_member": held, f"{held}.support.theta_z": "rigid"}
    for member in ("sun", "ring", "carrier"):
        if member == held:
            continue
        support = ((data or {}).get(member) or {}).get("support") or {}
        if str(support.get("theta_z", "")).strip().lower() in ("rigid", "inf", "infinite"):
            out[f"{member}.support.theta_z"] = "0 N*m/rad"
    return out


def _read_yaml(path):
    """The file's data for the held-member overrides; None if unusable (the loader then says why)."""
    from .model.gearset_file import GearSetError, read_gearset_yaml

    try:
        data = read_gearset_yaml(path)
    except GearSetError:
        return None
    return data if isinstance(data, dict) else None


def load_model(args):
    from .model.gearset_model import GearSetModel

    overrides = overrides_from_args(args, _read_yaml(args.config) if getattr(args, "held_member", None) else None)
    return GearSetModel.from_file(args.config, overrides=overrides)


def cmd_modes(args) -> int:
    model = load_model(args)
    modal = model.run_modal()
    if args.json:
        import json

        json.dump(modal.as_dict(), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(modal.table())
    return 0


def cmd_response(args) -> int:
    import numpy as np

    if args.f_max <= args.f_min:
        raise UsageError(f"--f-max {args.f_max:g} Hz must be greater than --f-min {args.f_min:g} Hz")
    model = load_model(args)
    grid = np.linspace(args.f_min, args.f_max, args.points)
    staggers = args.stagger or [None]
    responses = model.run_forced_responses(grid, staggers)
    if args.json:
        import json

        if len(responses) == 1:
            json.dump(responses[0].as_dict(), sys.stdout)
        else:
            json.dump({"mesh_frequency_hz": grid.tolist(), "cases": [r.as_dict() for r in responses]}, sys.stdout)
        sys.stdout.write("\n")
    if args.csv:
        if len(responses) == 1:
            responses[0].save(args.csv)
        else:
            for i, r in enumerate(responses):
                stem = args.csv[:-4] if args.csv.endswith(".csv") else args.csv
                r.save(f"{stem}-stagger{i}.csv")
    if args.plot:
        from .viz.plotting import plot_forced_response, save_figure

        axes = None
        for r in responses:
            axes = plot_forced_response(r, axes=axes)
        save_figure(axes, args.plot)
    if not args.json:
        for r in responses:
            top = int(np.argmax(r.peak.max(axis=1)))
            print(
                f"stagger {r.excitation.stagger:.4f} rad: largest dynamic mesh force {r.peak[top].max():.1f} N "
                f"at {r.mesh_frequency_hz[top]:.1f} Hz ({r.mesh_names[int(np.argmax(r.peak[top]))]})"
            )
        if args.csv:
            print(f"wrote {args.csv}")
        if args.plot:
            print(f"wrote {args.plot}")
    return 0


def cmd_campbell(args) -> int:
    model = load_model(args)
    campbell = model.run_campbell(member=args.member, stagger=args.stagger)
    if args.json:
        import json

        json.dump({"member": campbell.member, "crossings": campbell.crossings()}, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"{'mode':>4} {'freq [Hz]':>10} {'l':>2} {'type':<20} {campbell.member + ' speed [rpm]':>18}")
        for c in campbell.crossings():
            print(f"{c['mode']:>4} {c['frequency_hz']:>10.1f} {c['harmonic']:>2} {c['type']:<20} {c['speed_rpm']:>18.1f}")
    if args.plot:
        from .viz.plotting import save_figure

        save_figure(campbell.plot(), args.plot)
        if not args.json:
            print(f"wrote {args.plot}")
    return 0


def main(argv: list[str] | None = None) -> int:
    # Start-up: `--help` and argument errors import nothing heavy (docs/performance.md, "Start-up")
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command)
    args, rest = parser.parse_known_args(argv)  # the studies' commands parse the rest themselves

    from .model.blas import prefer_single_thread

    prefer_single_thread()  # before numpy's import: then the environment sets it, at no cost
    from .model.gearset_file import GearSetError

    _show_warnings()
    if args.command in STUDY_COMMANDS:
        from .studies.commands import main as study_main

        return study_main(args.command, rest, STUDY_COMMANDS[args.command])
    if rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    commands = {"modes": cmd_modes, "response": cmd_response, "campbell": cmd_campbell}
    try:
        if args.command == "replay":
            from .replay_command import run_replay_command

            return run_replay_command(args)
        if args.command == "recover":
            from .recording.recover import run_recover_command

            return run_recover_command(args)
        return commands[args.command](args)
    except (GearSetError, UsageError) as exc:
        print(f"gear-dynamics: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
