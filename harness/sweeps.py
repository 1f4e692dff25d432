"""The robustness sweep's scenarios (walk.py arguments) and its report: fall rates with Wilson
intervals and plateau-error statistics per controller, scenario and factor of model error.

A record is a run's summary with ``labels`` (``controller``, ``scenario``, ``factor``,
``plant``), ``out`` and ``command`` (:func:`harness.batch.execute`).
"""

from __future__ import annotations

import math

import numpy as np

from .cli import CONTROLLERS
from .quality import quality_median

ERROR_TARGET = 0.05  # m/s
#: the range fresh plant seeds are drawn from (``--random-plants``): [low, high), far from any named seed
RANDOM_PLANT_RANGE = (10**4, 10**7)


def clock_seed() -> int:
    """A draw seed from the clock (nanoseconds, folded below 2^32)."""
    import time

    return int(time.time_ns() % (2**32 - 1)) + 1


def draw_plant_seeds(n: int, draw_seed: int) -> list[int]:
    """``n`` distinct plant seeds drawn uniformly from :data:`RANDOM_PLANT_RANGE` by
    ``draw_seed`` (the same draw seed gives the same seeds in the same order, and a smaller
    draw is the head of a larger one)."""
    lo, hi = RANDOM_PLANT_RANGE
    if not 1 <= n <= 10**5:
        raise ValueError(f"--random-plants must be in [1, 100000], got {n}")
    rng = np.random.default_rng([int(draw_seed), 31])
    seeds: dict[int, None] = {}  # (ordered, distinct)
    while len(seeds) < n:
        for s in rng.integers(lo, hi, 256):  # fixed batches: the draw does not depend on n
            seeds.setdefault(int(s))
            if len(seeds) == n:
                break
    return list(seeds)


def scenario_args(name: str, plateau: float) -> list[str]:
    """walk.py arguments of a scenario (plateaus of ``plateau`` seconds)."""
    p = f"{plateau:g}"
    forward = f"0:0:{p},0.5:0:{p},1.0:0:{p}"
    if name == "e1":  # the paper's E1 profile: 0 -> 0.5 -> 1.0 m/s forward, then 0.3 m/s sideways
        return ["--profile", f"{forward},0:0.3:{p}"]
    if name == "start":  # the start of E1: settle, launch and its first plateau (stepping in place)
        return ["--profile", f"0:0:{p}"]
    if name == "e2":  # unknown 10 kg box on the pelvis
        return ["--payload", "10", "--profile", forward]
    if name == "e5":  # 25 N forward drag ramped in over 5 s, stepping in place
        return ["--drag", "25:0", "--profile", f"0:0:{3 * plateau:g}"]
    if name == "push":  # 0.2 s pelvis pushes of 40 N forward, sideways and backward while walking at 0.5 m/s
        t0 = 1.5 + plateau / 2
        return ["--profile", f"0.5:0:{3 * plateau:g}",
                "--push", f"40:0:{t0:g}:0.2,0:40:{t0 + plateau:g}:0.2,-40:0:{t0 + 2 * plateau:g}:0.2"]
    raise ValueError(f"unknown scenario {name!r}; choose from {list(SCENARIOS)}")


SCENARIOS = {"e1": "E1 velocity profile", "start": "the start of E1: settle, launch, its first plateau in place", "e2": "E2 10 kg payload", "e5": "E5 25 N forward drag in place",
             "push": "40 N, 0.2 s pushes while walking at 0.5 m/s"}


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k / n ((0, 1) for n = 0)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def worst_plateau_error(record: dict) -> float | None:
    """Largest |error component| (m/s) over the measured plateaus of a run (None: none measured)."""
    errs = [abs(e) for pl in record.get("plateaus") or [] if pl.get("error") for e in pl["error"] if e is not None]
    return max(errs) if errs else None


def start_end_s(record: dict) -> float | None:
    """End (s) of a run's first plateau window: settle, launch and the first plateau, the
    "start" of #31's targets (None: the run measured no plateau)."""
    pls = record.get("plateaus") or []
    if not pls or not pls[0].get("window_s"):
        return None
    return float(pls[0]["window_s"][1])


def within_every_plateau(record: dict, target: float = ERROR_TARGET) -> bool:
    """True when a run did not fall and every measured plateau error component is <= ``target``."""
    if record.get("fell") or not record.get("plateaus"):
        return False
    worst = worst_plateau_error(record)
    return worst is not None and worst <= target and all(pl.get("error") for pl in record["plateaus"])


def report(records: list[dict], worst: int = 5) -> list[dict]:
    """Groups per (controller, scenario, factor) with fall rates and error statistics."""
    keys = sorted({(r["labels"]["controller"], r["labels"]["scenario"], r["labels"]["factor"]) for r in records},
                  key=lambda k: (k[1], k[2], CONTROLLERS.index(k[0]) if k[0] in CONTROLLERS else 9, k[0]))
    by_plant = {(r["labels"]["controller"], r["labels"]["scenario"], r["labels"]["plant"]): r for r in records}
    groups = []
    for controller, scenario, factor in keys:
        rs = sorted([r for r in records if (r["labels"]["controller"], r["labels"]["scenario"], r["labels"]["factor"])
                     == (controller, scenario, factor)], key=lambda r: r["labels"]["plant"])
        valid = [r for r in rs if r.get("status") in ("completed", "fell")]
        fell = [r for r in valid if r.get("fell")]
        errs = [(worst_plateau_error(r), r) for r in valid if not r.get("fell")]
        measured = [e for e, _ in errs if e is not None]
        lo, hi = wilson(len(fell), len(valid))
        worse = []  # plants where this controller fell and H-LIP did not
        if controller != "hlip":
            for r in fell:
                h = by_plant.get(("hlip", scenario, r["labels"]["plant"]))
                if h is not None and h.get("status") in ("completed", "fell") and not h.get("fell"):
                    worse.append(r["labels"]["plant"])
        ranked = sorted(valid, key=lambda r: (not r.get("fell"), -(r.get("sim_time_s") or 0) if r.get("fell") else
                                              -(worst_plateau_error(r) or 0.0)))
        start_fell = [r for r in fell if (end := start_end_s(r)) is not None and (r.get("sim_time_s") or 0.0) <= end]
        groups.append({
            "controller": controller, "scenario": scenario, "factor": factor, "runs": len(valid), "falls": len(fell),
            # falls within the first plateau window (settle, launch, first plateau): #31's "start"
            "start_falls": len(start_fell),
            "start_fell_plant_seeds": sorted({r["labels"].get("plant_seed") for r in start_fell} - {None}),
            # runs (of all valid ones, falls counting as misses) within the target on every plateau
            "within_target_runs": sum(within_every_plateau(r) for r in valid),
            "errors": len(rs) - len(valid), "fall_rate": len(fell) / len(valid) if valid else None,
            "fall_rate_ci95": [lo, hi],
            "plateau_error_median": float(np.median(measured)) if measured else None,
            "plateau_error_p95": float(np.percentile(measured, 95)) if measured else None,
            "within_target_fraction": float(np.mean([e <= ERROR_TARGET for e in measured])) if measured else None,
            "error_target_m_per_s": ERROR_TARGET,
            "fell_where_hlip_did_not": worse,
            "plant_seeds": sorted({r["labels"].get("plant_seed") for r in valid} - {None}),
            "fell_plant_seeds": sorted({r["labels"].get("plant_seed") for r in fell} - {None}),
            "qp_failures": int(sum(r.get("qp_failures") or 0 for r in valid)),
            # the whole-body layer's quality, median over the runs that did not fall
            "quality_median": quality_median([r.get("quality") for r in valid if not r.get("fell")]),
            "worst": [{"plant": r["labels"]["plant"], "fell": bool(r.get("fell")), "sim_time_s": r.get("sim_time_s"),
                       "worst_plateau_error": worst_plateau_error(r), "replay": r["command"]} for r in ranked[:worst]],
            "failed_runs": [{"plant": r["labels"]["plant"], "status": r.get("status"), "message": r.get("message"),
                             "replay": r["command"]} for r in rs if r not in valid],
        })
    return groups
