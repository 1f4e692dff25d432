"""The command line shared by the examples: one-line errors, checked argument types, the
common options and the plant options.

Every example takes ``--robot``, ``--backend mujoco|pybullet``, ``--duration SECONDS``,
``--seed N``, ``--out DIR`` (default ``runs/<example>-<timestamp>``), ``--overwrite`` and
``--viz``. Bad input is one line on stderr and exit status 2, naming the option and the value,
before any model loads. Nothing here imports a heavy module (``--help`` stays fast).
"""

from __future__ import annotations

import argparse
import math
import os
import sys

BACKENDS = ("mujoco", "pybullet")
#: ``planners.CONTROLLER_NAMES``, spelled out so that ``--help`` needs no import of planners
#: (scipy); tests/test_faults.py checks that the two agree.
CONTROLLERS = ("hlip", "adaptive-state", "adaptive-output")
#: exit status of a refused command line (argparse's)
USAGE_ERROR = 2


def refuse(message: str) -> None:
    """Print ``error: <message>`` as one line on stderr and exit with status 2."""
    sys.stderr.write(f"error: {message}\n")
    sys.stderr.flush()
    raise SystemExit(USAGE_ERROR)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors: ``prog: error: <message> (--help: usage)``, exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message} (--help: usage)\n")
        sys.stderr.flush()
        raise SystemExit(USAGE_ERROR)


def finite_float(text: str) -> float:
    """argparse type: a finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = finite_float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = nonnegative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def robot_choice(robots: tuple[str, ...], spec_files: bool):
    """argparse type of ``--robot``: one of ``robots``, or (``spec_files``) a robot spec ``*.toml`` file."""
    def parse(text: str) -> str:
        if text in robots:
            return text
        if spec_files and text.lower().endswith(".toml"):
            if not os.path.isfile(text):
                raise argparse.ArgumentTypeError(f"robot spec file {text!r} not found")
            return text
        more = " or a robot spec .toml file" if spec_files else ""
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(robots)}{more})")

    return parse


def parser(example: str, description: str, robots: tuple[str, ...] = ("cassie",),
           default_duration: float = 10.0, spec_files: bool = False) -> argparse.ArgumentParser:
    """The common command line of the examples (add the example's own options to it).

    ``spec_files``: ``--robot`` also takes the path of a robot spec TOML file (robots.spec).
    """
    p = ArgumentParser(prog=f"examples/{example}.py", description=description)
    p.set_defaults(example=example)
    metavar = "{" + ",".join(robots) + (",SPEC.toml}" if spec_files else "}")
    p.add_argument("--robot", default=robots[0], type=robot_choice(robots, spec_files), metavar=metavar,
                   help="robot to run (default %(default)s)")
    p.add_argument("--backend", default="mujoco", choices=BACKENDS, help="physics engine (default %(default)s)")
    p.add_argument("--duration", type=positive_float, default=default_duration, help="simulated seconds")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed")
    p.add_argument("--out", default=None, help="output folder (default runs/<example>-<timestamp>); "
                                                "a folder holding results is refused without --overwrite")
    p.add_argument("--overwrite", action="store_true", help="replace the results already in --out")
    p.add_argument("--viz", nargs="?", const="new", default=None, metavar="ZMQ_URL",
                   help="live meshcat view: start a server (default) or connect to ZMQ_URL")
    return p


def add_plant_arguments(p: argparse.ArgumentParser) -> None:
    """``--plant-seed/--plant-factors/--plant-scale``: simulate a randomized plant (robots.draw_plant);
    ``--plant/--plant-map``: simulate the user's own plant file."""
    g = p.add_argument_group("plant (what the simulator runs; the controller keeps the nominal model)")
    g.add_argument("--plant-seed", type=nonnegative_int, default=None,
                   help="simulate the randomized plant drawn from this seed (default: the nominal plant)")
    g.add_argument("--plant-factors", default="all",
                   help="factors of model error drawn, 'all' or comma-separated names (default %(default)s)")
    g.add_argument("--plant-scale", type=nonnegative_float, default=1.0,
                   help="scale of the randomization ranges (1: the moderate ranges)")
    g.add_argument("--plant", default=None, metavar="FILE",
                   help="simulate your own plant file of the robot (MJCF with mujoco, URDF with pybullet; "
                        "docs/user-plant.md)")
    g.add_argument("--plant-map", default=None, metavar="MAP", help="map TOML relating --plant to the robot model")


def plant_options(args: argparse.Namespace, p: argparse.ArgumentParser) -> dict:
    """``backends.make`` keyword arguments of ``--plant/--plant-map`` (checked here, before any work)."""
    if args.plant is None and args.plant_map is None:
        return {}
    if args.plant is None or args.plant_map is None:
        p.error("--plant and --plant-map go together (the plant file and its map TOML)")
    for opt, path in (("--plant", args.plant), ("--plant-map", args.plant_map)):
        if not os.path.isfile(path):
            p.error(f"{opt} {path!r}: no such file")
    if getattr(args, "plant_seed", None) is not None:
        p.error("--plant and --plant-seed exclude each other (your plant file, or a randomized one)")
    import backends  # plant file and map against each other (no controller model, no run folder yet)

    try:
        backends.check_plant_files(args.plant, args.plant_map, args.backend, robot=getattr(args, "robot", None))
    except ValueError as err:
        p.error(str(err))
    return {"plant": args.plant, "plant_map": args.plant_map}


def plant_draw(args: argparse.Namespace, p: argparse.ArgumentParser, robot_desc=None):
    """The :class:`robots.PlantDraw` the plant options ask for (None: nominal); errors go to ``p.error``."""
    if getattr(args, "plant_seed", None) is None:
        return None
    import robots

    try:
        if robot_desc is None:  # the draw is for the robot the run simulates
            robot_desc = robots.nominal_description(args.robot)
        ranges = robots.RandomizationRanges().scaled(args.plant_scale)
        return robots.draw_plant(args.plant_seed, robot_desc, factors=args.plant_factors, ranges=ranges)
    except ValueError as err:
        p.error(str(err))


def setup_logging() -> None:
    """Warnings and errors of the library on stderr, one line each (what the examples use)."""
    import logging

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
