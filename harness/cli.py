"""The command line shared by the examples: one-line errors, checked argument types, the
common options and the plant options.

Every example takes ``--robot``, ``--backend mujoco|pybullet``, ``--duration SECONDS``,
``--seed N``, ``--out DIR`` (default ``runs/<example>-<timestamp>``), ``--overwrite`` and
``--viz``. Bad input is one line on stderr and exit status 2, naming the option and the value,
before any model loads: the argument types bound every value to what means something
physically (a duration up to a day and more, :data:`MAX_DURATION`; seeds below 2^32; a plant
scale up to 3), and :meth:`ArgumentParser.parse_args` then checks what spans options (``--T``
and ``--z0`` within the robot's reach, ``--plant-factors`` only with ``--plant-seed``,
``--jobs`` within the machine). Nothing here imports a heavy module (``--help`` stays fast).

Importing this module (the first import of every example) restores SIGINT and SIGTERM where
the parent left them ignored (:func:`harness.signals.restore_defaults`: a Ctrl-C is honoured
from the script's first line, also in a job a shell started with ``&``), and makes an uncaught KeyboardInterrupt (a Ctrl-C before a run has taken
its signals, e.g. while the modules import) one line on stderr instead of a traceback.
"""

from __future__ import annotations

import argparse
import atexit
import logging
import math
import os
import re
import sys
import time

from . import signals

signals.restore_defaults()  # (first: a background job inherits SIGINT ignored)

from walking.gaits import STANDING_COM_HEIGHT  # noqa: E402  light: numbers only

BACKENDS = ("mujoco", "pybullet")
#: ``planners.CONTROLLER_NAMES``, spelled out so that ``--help`` needs no import of planners
#: (scipy); tests/test_faults.py checks that the two agree.
CONTROLLERS = ("hlip", "adaptive-state", "adaptive-output")
#: exit status of a refused command line (argparse's)
USAGE_ERROR = 2
#: the longest run accepted, s (a little more than a day of simulated time)
MAX_DURATION = 1e5
#: seeds are numpy's 32-bit seeds: 0 <= seed < 2^32
SEED_LIMIT = 2**32
#: the largest scale of the randomization ranges (3: three times the moderate ranges)
MAX_PLANT_SCALE = 3.0
#: step time T accepted, s (below 0.1 s a swing cannot reach its foothold at a 1 ms tick)
T_RANGE = (0.1, 1.0)
#: ``--z0`` must lie within :data:`Z0_REACH` times the robot's standing COM height
#: (:data:`walking.gaits.STANDING_COM_HEIGHT`: a deep crouch to nearly straight legs)
Z0_REACH = (0.5, 1.15)
#: memory a batch worker needs, bytes (a walk.py child: models, engine, recorder)
WORKER_MEMORY = 1 << 30
#: ``--jobs`` at most this many times the CPU count
JOBS_PER_CORE = 4
#: the most runs one batch plans (a run's spec, record and report entry take some kB; a
#: million runs of even 1 s would take weeks on a workstation)
MAX_RUNS = 1_000_000
#: memory one planned run of a batch takes in the batch process (spec, record, report), bytes
RUN_MEMORY = 64 << 10
#: ranges of the examples' own numeric options, checked after parsing: (example, dest) ->
#: (option, low, high, unit); the values are already finite and of the right sign
OPTION_RANGES = {
    ("walk", "gamma"): ("--gamma", 0.0, 10.0, ""),
    ("walk", "z_neg"): ("--z-neg", -0.2, 0.2, " m"),
    ("walk", "accel"): ("--accel", 0.01, 20.0, " m/s^2"),
    ("walk", "dead_zone"): ("--dead-zone", 0.0, 1.0, ""),
    ("path", "speed"): ("--speed", 0.05, 1.5, " m/s"),
    ("path", "yaw_rate"): ("--yaw-rate", 0.05, 2.0, " rad/s"),
    ("path", "lookahead"): ("--lookahead", 0.05, 5.0, " m"),
}
_VIZ_URL = re.compile(r"^tcp://(\[[0-9A-Fa-f:]+\]|[A-Za-z0-9.-]+):(\d{1,5})$")


def refuse(message: str) -> None:
    """Print ``error: <message>`` as one line on stderr and exit with status 2."""
    sys.stderr.write(f"error: {message}\n")
    sys.stderr.flush()
    raise SystemExit(USAGE_ERROR)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors: ``prog: error: <message> (--help: usage)``, exit status 2.

    :meth:`parse_args` also checks the values that span options (:func:`check_values`).
    """

    def error(self, message: str):  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message} (--help: usage)\n")
        sys.stderr.flush()
        raise SystemExit(USAGE_ERROR)

    def parse_args(self, args=None, namespace=None):  # type: ignore[override]
        ns = super().parse_args(args, namespace)
        check_values(ns, self)
        return ns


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


def bounded_float(low: float, high: float, unit: str = "", low_open: bool = False):
    """argparse type: a finite number in ``[low, high]`` (``(low, high]`` with ``low_open``)."""
    def parse(text: str) -> float:
        value = finite_float(text)
        if value > high or value < low or (low_open and value == low):
            left = "(" if low_open else "["
            raise argparse.ArgumentTypeError(f"must be in {left}{low:g}, {high:g}]{unit}, got {text}")
        return value

    return parse


#: argparse type of ``--duration``: seconds in (0, MAX_DURATION]
duration_s = bounded_float(0.0, MAX_DURATION, " s", low_open=True)
#: argparse type of a plant scale: [0, MAX_PLANT_SCALE]
plant_scale = bounded_float(0.0, MAX_PLANT_SCALE)


def seed(text: str) -> int:
    """argparse type: a seed, an integer with 0 <= seed < 2^32."""
    value = nonnegative_int(text)
    if value >= SEED_LIMIT:
        raise argparse.ArgumentTypeError(f"must be below 2^32 = {SEED_LIMIT}, got {text}")
    return value


def viz_target(text: str) -> str:
    """argparse type of ``--viz``: ``new`` (start a meshcat server) or a ZMQ URL ``tcp://HOST:PORT``."""
    if text in ("", "new"):
        return "new"
    m = _VIZ_URL.match(text)
    if m is None or not 0 < int(m.group(2)) < 65536:
        raise argparse.ArgumentTypeError(f"must be a meshcat ZMQ URL tcp://HOST:PORT (e.g. tcp://127.0.0.1:6000) "
                                         f"or nothing, got {text!r}")
    return text


def available_memory() -> int | None:
    """Memory available to new processes, bytes (Linux ``MemAvailable``; None: unknown)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def jobs_limit() -> tuple[int, str]:
    """The most worker processes this machine takes and why: at most :data:`JOBS_PER_CORE`
    per CPU and one per :data:`WORKER_MEMORY` of available memory."""
    cores = os.cpu_count() or 1
    limit, why = JOBS_PER_CORE * cores, f"{JOBS_PER_CORE} x {cores} cores"
    mem = available_memory()
    if mem is not None:
        by_memory = max(1, int(mem // WORKER_MEMORY))
        why += f", {mem / 2**30:.1f} GB available at about {WORKER_MEMORY / 2**30:g} GB a worker"
        limit = min(limit, by_memory)
    return limit, why


def runs_limit() -> tuple[int, str]:
    """The most runs a batch may plan on this machine, and why: :data:`MAX_RUNS`, and what
    the available memory holds at :data:`RUN_MEMORY` a run."""
    limit, why = MAX_RUNS, f"at most {MAX_RUNS} runs a batch"
    mem = available_memory()
    if mem is not None and mem // RUN_MEMORY < limit:
        limit = max(1, int(mem // RUN_MEMORY))
        why = f"{mem / 2**30:.1f} GB available at about {RUN_MEMORY >> 10} kB a planned run"
    return limit, why


def check_run_count(p: argparse.ArgumentParser, count: int, what: str) -> None:
    """Refuse (one line, exit 2) a batch of ``count`` runs (``what``: the options that make
    it, e.g. ``--plants 1000000000 x 3 controllers``) beyond :func:`runs_limit`, before any
    list of them is made."""
    limit, why = runs_limit()
    if count > limit:
        p.error(f"{what} = {count} runs: at most {limit} on this machine ({why})")


def check_values(ns: argparse.Namespace, p: argparse.ArgumentParser) -> None:
    """The checks that span options or need the robot, after parsing (one line, exit 2).

    Acts on the options present: :data:`OPTION_RANGES`, ``t_ssp`` (``--T``), ``z0``, ``plant_factors`` /
    ``plant_scale`` (only with ``plant_seed``; then their defaults are filled in) and
    ``jobs``.
    """
    example = getattr(ns, "example", None)
    for (owner, dest), (opt, low, high, unit) in OPTION_RANGES.items():
        value = getattr(ns, dest, None) if owner == example else None
        for v in (value if isinstance(value, (list, tuple)) else [value]):
            if v is not None and not low <= v <= high:
                p.error(f"argument {opt}: must be in [{low:g}, {high:g}]{unit}, got {v:g}")
    t_ssp = getattr(ns, "t_ssp", None)
    if t_ssp is not None and not T_RANGE[0] <= t_ssp <= T_RANGE[1]:
        p.error(f"argument --T: must be in [{T_RANGE[0]:g}, {T_RANGE[1]:g}] s, got {t_ssp:g}")
    z0 = getattr(ns, "z0", None)
    standing = STANDING_COM_HEIGHT.get(getattr(ns, "robot", None))
    if z0 is not None and standing is not None:
        low, high = (f * standing for f in Z0_REACH)
        if not low <= z0 <= high:
            p.error(f"argument --z0: must be within the reach of {ns.robot}, [{low:.2f}, {high:.2f}] m "
                    f"(its COM stands at {standing:g} m), got {z0:g}")
    if hasattr(ns, "plant_factors") and hasattr(ns, "plant_seed"):
        if ns.plant_factors is not None and not ns.plant_factors.strip(" ,"):
            p.error(f"argument --plant-factors: names no factor, got {ns.plant_factors!r} (all, or comma-separated names)")
        if ns.plant_seed is None:
            given = [opt for opt, v in (("--plant-factors", ns.plant_factors), ("--plant-scale", ns.plant_scale))
                     if v is not None]
            if given:
                p.error(f"{' and '.join(given)}: only with --plant-seed N (they shape a randomized plant)")
        ns.plant_factors = "all" if ns.plant_factors is None else ns.plant_factors
        ns.plant_scale = 1.0 if ns.plant_scale is None else ns.plant_scale
    jobs = getattr(ns, "jobs", None)
    if jobs is not None:
        limit, why = jobs_limit()
        if jobs > limit:
            p.error(f"argument --jobs: at most {limit} on this machine ({why}), got {jobs}")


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
           default_duration: float = 10.0, spec_files: bool = False,
           many_backends: bool = False) -> argparse.ArgumentParser:
    """The common command line of the examples (add the example's own options to it).

    ``spec_files``: ``--robot`` also takes the path of a robot spec TOML file (robots.spec).
    ``many_backends``: ``--backend`` takes one or more engines (a list, default ``["mujoco"]``).
    """
    p = ArgumentParser(prog=f"examples/{example}.py", description=description)
    p.set_defaults(example=example)
    metavar = "{" + ",".join(robots) + (",SPEC.toml}" if spec_files else "}")
    p.add_argument("--robot", default=robots[0], type=robot_choice(robots, spec_files), metavar=metavar,
                   help="robot to run (default %(default)s)")
    if many_backends:
        p.add_argument("--backend", nargs="+", default=["mujoco"], choices=BACKENDS,
                       help="physics engines (default: mujoco)")
    else:
        p.add_argument("--backend", default="mujoco", choices=BACKENDS, help="physics engine (default %(default)s)")
    p.add_argument("--duration", type=duration_s, default=default_duration,
                   help=f"simulated seconds (at most {MAX_DURATION:g})")
    p.add_argument("--seed", type=seed, default=0, help="random seed, 0 <= N < 2^32")
    p.add_argument("--out", default=None, help="output folder (default runs/<example>-<timestamp>); "
                                                "a folder holding results is refused without --overwrite")
    p.add_argument("--overwrite", action="store_true", help="replace the results already in --out")
    p.add_argument("--viz", nargs="?", const="new", default=None, metavar="ZMQ_URL", type=viz_target,
                   help="live meshcat view: start a server (default) or connect to ZMQ_URL")
    return p


def add_plot_argument(p: argparse.ArgumentParser, batch: bool = False) -> None:
    """``--no-plot``: skip drawing the figure (plot.png is then a placeholder saying so; the
    summary and the time series are the same). Saves about a second a run where nobody looks
    at the figure (the tests, scripted batches). ``batch``: the option of a batch, handed to
    each of its walk.py runs (a resume without it runs them again, to draw their figures)."""
    what = ("its runs draw no figure: each run's plot.png is a placeholder saying so (their summary.json and "
            "timeseries.npz are the same; the batch's own figures are drawn)" if batch else
            "do not draw the figure: plot.png is a placeholder saying so (summary.json and timeseries.npz are "
            "the same)")
    p.add_argument("--no-plot", action="store_true", help=what)


def chosen_plot(args: argparse.Namespace, plot):
    """``plot`` (``plot(arrays, path)``), or with ``--no-plot`` one that draws nothing (plot.png is
    :func:`harness.results.finish`'s placeholder naming ``--no-plot``)."""
    if not getattr(args, "no_plot", False):
        return plot

    def no_plot(series, path):
        from .plots import NoPlot

        raise NoPlot("--no-plot")

    return no_plot


def add_plant_arguments(p: argparse.ArgumentParser) -> None:
    """``--plant-seed/--plant-factors/--plant-scale``: simulate a randomized plant (robots.draw_plant);
    ``--plant/--plant-map``: simulate the user's own plant file."""
    g = p.add_argument_group("plant (what the simulator runs; the controller keeps the nominal model)")
    g.add_argument("--plant-seed", type=seed, default=None,
                   help="simulate the randomized plant drawn from this seed (default: the nominal plant)")
    # (None: not given; check_values refuses them without --plant-seed, then fills in 'all' and 1)
    g.add_argument("--plant-factors", default=None,
                   help="with --plant-seed: factors of model error drawn, 'all' or comma-separated names (default all)")
    g.add_argument("--plant-scale", type=plant_scale, default=None,
                   help=f"with --plant-seed: scale of the randomization ranges (1: the moderate ranges, "
                        f"at most {MAX_PLANT_SCALE:g})")
    g.add_argument("--plant", default=None, metavar="FILE",
                   help="simulate your own plant file of the robot (MJCF with mujoco, URDF with pybullet; "
                        "docs/user-plant.md)")
    g.add_argument("--plant-map", default=None, metavar="MAP", help="map TOML relating --plant to the robot model")


def _first_line(text, limit: int = 400) -> str:
    """``text`` (an error) as one line: its lines joined with `` / ``, at most ``limit`` characters."""
    line = " / ".join(ln.strip() for ln in str(text).strip().splitlines() if ln.strip())
    return line if len(line) <= limit else line[:limit - 3] + "..."


def _spec_model_files(spec: str) -> str:
    """``"its urdf 'x.urdf': "``: the model files a robot spec names (for an error that does not say which)."""
    try:
        import tomllib

        with open(spec, "rb") as fh:
            data = tomllib.load(fh)
    except Exception:  # noqa: BLE001 - only for the wording of another error
        return ""
    files = [f"{k} {v!r}" for k, v in data.items() if isinstance(v, str) and v.lower().endswith((".urdf", ".xml", ".sdf"))]
    return f"its {', '.join(files)}: " if files else ""


def robot_description(name: str, p: argparse.ArgumentParser):
    """The nominal :class:`robots.RobotDescription` of ``--robot`` (a name or spec file), read
    from its sources (no model built); a spec whose files do not read (not XML, entities,
    a missing mesh...) is refused in one line naming the file (exit 2)."""
    import robots

    try:
        return robots.nominal_description(name)
    except SyntaxError as err:  # xml.etree's ParseError: a robot file that is not XML (or has entities)
        where = f"{err.filename}: " if getattr(err, "filename", None) else _spec_model_files(name)
        p.error(f"--robot {name}: a file of the robot is not XML we read ({where}{_first_line(getattr(err, 'msg', err))})")
    except (ValueError, OSError, KeyError, TypeError, RecursionError) as err:  # robots.SpecError is a ValueError
        p.error(f"--robot {name}: {_first_line(err)}")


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
    check_plant_fit(args.plant, args.plant_map, args.backend, getattr(args, "robot", "cassie"), p)
    return {"plant": args.plant, "plant_map": args.plant_map}


def check_plant_fit(plant: str, plant_map: str, backend: str, robot: str, p: argparse.ArgumentParser) -> None:
    """The plant file and its map against each other, then the fit check of the plant built
    with the robot's model (``backends.make(..., check=True)``): a map that does not fit is
    refused in one line (its first problems; ``examples/plant.py check`` prints the whole
    report), exit 2, before any run folder is made."""
    import backends

    from .engine_log import route_engine_warnings

    route_engine_warnings()
    try:
        backends.check_plant_files(plant, plant_map, backend, robot=robot)
    except ValueError as err:
        p.error(_first_line(err))
    except (OSError, SyntaxError) as err:
        p.error(f"--plant {plant!r} / --plant-map {plant_map!r}: cannot read them ({type(err).__name__}: "
                f"{_first_line(err)})")
    import robots

    try:
        model = robots.load(robot)
        sim = backends.make(backend, model, plant=plant, plant_map=plant_map, check=True)
    except ValueError as err:
        lines = [ln.strip() for ln in str(err).strip().splitlines() if ln.strip()]
        problems = [ln for ln in lines[1:] if not ln.startswith("(")]
        shown = "; ".join(problems[:2]) + (f"; and {len(problems) - 2} more" if len(problems) > 2 else "")
        p.error(f"{lines[0] if lines else err}{' ' + shown if shown else ''} (the whole report: python examples/plant.py "
                f"check {plant} {plant_map})")
    except (OSError, SyntaxError) as err:
        p.error(f"--plant {plant!r}: cannot build the plant ({type(err).__name__}: {_first_line(err)})")
    sim.close()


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


class RepeatFilter(logging.Filter):
    """Rate limit of repeated warnings: a message (same logger, level and format string,
    whatever its arguments) passes ``burst`` times, then at most once every ``every_s``
    seconds with the count of the ones held back since; :meth:`flush` logs the counts still
    held (at exit)."""

    def __init__(self, burst: int = 3, every_s: float = 10.0, clock=time.monotonic) -> None:
        super().__init__()
        self.burst, self.every_s, self.clock = burst, every_s, clock
        self._seen: dict[tuple, list] = {}  # key -> [count, held back, last passed at, last record]

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.ERROR or getattr(record, "_repeat_summary", False):
            return True
        key = (record.name, record.levelno, str(record.msg))
        entry = self._seen.setdefault(key, [0, 0, -math.inf, None])
        entry[0] += 1
        now = self.clock()
        if entry[0] <= self.burst or now - entry[2] >= self.every_s:
            if entry[1]:
                record.msg = f"{record.msg} [and {entry[1]} more like this since]"
            entry[1], entry[2] = 0, now
            return True
        entry[1] += 1
        entry[3] = record
        return False

    def flush(self) -> None:
        """Log one line per message with repeats held back (their count and the last one)."""
        for (name, level, _), entry in self._seen.items():
            if entry[1] and entry[3] is not None:
                last = entry[3]
                logging.getLogger(name).log(level, "%s [%d more like this held back, %d in all]", last.getMessage(),
                                            entry[1], entry[0], extra={"_repeat_summary": True})
                entry[1] = 0


def setup_logging() -> None:
    """Warnings and errors of the library on stderr, one line each (what the examples use);
    repeated warnings are rate-limited with a count (:class:`RepeatFilter`)."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    for handler in logging.getLogger().handlers:
        if not any(isinstance(f, RepeatFilter) for f in handler.filters):
            repeat = RepeatFilter()
            handler.addFilter(repeat)
            atexit.register(repeat.flush)


def _caused_by_interrupt(exc: BaseException | None) -> bool:
    """Whether ``exc`` is a KeyboardInterrupt or came from one (an import that a Ctrl-C broke
    raises ImportError or RuntimeError from it)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _interrupt_hook(exc_type, exc, tb) -> None:
    """``sys.excepthook``: an uncaught KeyboardInterrupt, or an error it caused, is one line (a
    Ctrl-C before a run took its signals); anything else goes to the previous hook."""
    if _caused_by_interrupt(exc):
        sys.stderr.write("interrupted (Ctrl-C)\n")
        sys.stderr.flush()
        return
    _previous_hook(exc_type, exc, tb)


_previous_hook = sys.excepthook
if sys.excepthook is sys.__excepthook__:
    sys.excepthook = _interrupt_hook
