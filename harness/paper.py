"""The paper's experiments E1-E7 as one run list, what each run is measured by, and the verdict
of each set of runs against the paper's claim (issue #25).

The paper is Dai, Xiong, Lee & Ames (2023), *Data-driven adaptation for robust bipedal
locomotion with step-to-step dynamics* (``shared/seed/adaptive-s2s-paper.tex``); its
experiments are summarised in ``shared/docs/experiments.md``. Every run is one
``examples/walk.py`` on the nominal controller model, the disturbance unknown to it.

* :data:`CLAIMS`: per experiment, the paper's claim in its words, its number, the measure we
  read and per controller what "reproduced" means (:class:`Expectation`);
* :func:`paper_runs`: the runs (:class:`PaperRun`) of the full or the quick form;
* :func:`run_measure`: one run's figures from its ``summary.json`` and ``timeseries.npz``;
* :func:`judge`: the verdict of a row (one experiment variant, engine and controller, its runs
  over the seeds) -- "reproduced", "differs" (with the measured reason) or "no claim".

The report itself (aggregation, markdown, figures) is :mod:`harness.paper_report`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .experiments import run_metrics

#: within this of the paper's number (m/s) a velocity figure reproduces it (the issue's tolerance)
TOL = 0.05
#: H-LIP "fails" (E2, E6: "falls or diverges"): it falls, or misses a plateau by more than this
#: (m/s; a quarter of the fastest command: it walks at another speed, not near the commanded one)
FAIL_ERROR = 0.25
#: E7: a run whose velocity error, after its first 2 s on a plateau, exceeds this (m/s) or that
#: falls has an unstable transient
UNSTABLE_ERROR = 0.3
#: the paper's adaptation gain everywhere but E7 (Gamma = 0.2 I)
PAPER_GAMMA = 0.2

#: H-LIP as the paper writes it: the deadbeat gain and the nominal T as the pre-impact horizon (our
#: defaults: LQR, Q = I, R = 10, and the measured step duration)
PAPER_HLIP = ("--gain", "deadbeat", "--impact-time", "nominal")
FORWARD = "0:0:10,0.5:0:10,1.0:0:10"
FORWARD_QUICK = "0:0:4,0.5:0:5,1.0:0:6"
E7_GAMMAS = (0.05, 0.2, 0.5, 1.0, 2.0, 5.0)
E7_GAMMAS_QUICK = (0.2, 1.0, 5.0)
E5_FORCES = (("x", 25.0), ("x", 50.0), ("x", 75.0), ("x", 100.0), ("y", 25.0), ("y", 50.0))
E5_FORCES_QUICK = (("x", 50.0), ("y", 50.0))


@dataclass(frozen=True)
class Expectation:
    """What reproduces the paper for one controller.

    ``kind``:
      * ``"tracks"``: no run falls and the measure's mean is within :data:`TOL` of 0;
      * ``"fails"``: every run falls or its measure exceeds :data:`FAIL_ERROR`;
      * ``"exceeds"``: the measure's mean magnitude exceeds ``value`` (E4: the error beyond the bias);
      * ``"worse"``: a fall, or the measure's mean exceeds both the adaptive controllers' and
        :data:`TOL` (E1, E5: H-LIP misses or drifts visibly more);
      * ``"steps"``: E3's step offsets (see :func:`judge`);
      * ``"converges"``: E7, below the gain at which the transient becomes unstable;
      * ``"none"``: the paper shows nothing for this controller here.
    """

    kind: str
    text: str
    value: float = 0.0


@dataclass(frozen=True)
class Claim:
    """An experiment of the paper: its claim and number, our measure, and the expectations."""

    id: str
    title: str
    claim: str
    number: str
    measure: str
    unit: str
    expect: Mapping[str, Expectation]


_TRACK = Expectation("tracks", f"within {TOL} m/s of the command, no fall")
CLAIMS: dict[str, Claim] = {c.id: c for c in (
    Claim("E1", "velocity tracking",
          "H-LIP's velocity error depends on the gait parameters and the speed; the adaptive controllers "
          "reach the commanded velocity on every plateau, for P1 (sagittal) and P2 (lateral) orbits",
          "adaptive error near 0 at every plateau (Fig. 3; no figure given)",
          "worst plateau error (largest |component|, velocity from foot placement over the last 3 s)", "m/s",
          {"hlip": Expectation("worse", f"larger error than the adaptive controllers, beyond {TOL} m/s"),
           "adaptive-state": _TRACK, "adaptive-output": _TRACK}),
    Claim("E2", "heavy load",
          "an unknown 10 kg box on the pelvis (30 % of the mass): the COM height sags, the adaptive "
          "controllers still reach the commanded speed, H-LIP fails to stabilise high-speed walking",
          "H-LIP fails at 1.0 m/s; adaptive converges within 10 s",
          "worst plateau error", "m/s",
          {"hlip": Expectation("fails", f"falls, or misses a plateau by more than {FAIL_ERROR} m/s"),
           "adaptive-state": _TRACK, "adaptive-output": _TRACK}),
    Claim("E3", "leg masses and inertias x2.5",
          "state tracking: the commanded step converges to u*, the actual one keeps an offset; output "
          "tracking: the actual step converges to u* and tracks the velocity better",
          "total mass 33.3 -> 45.2 kg; offsets shown in Fig. 5, no figure given",
          "worst plateau error (step offsets from u* in the notes)", "m/s",
          {"hlip": Expectation("none", "not shown in the paper"),
           "adaptive-state": Expectation("steps", "commanded step within TOL x T of u*, actual step offset"),
           "adaptive-output": Expectation("steps", "actual step within TOL x T of u*, error below state tracking's")}),
    Claim("E4", "biased velocity estimate",
          "+0.4 m/s on the forward COM velocity estimate: H-LIP settles to periodic walking with a steady "
          "error much larger than the bias (the fixed point of method.md); both adaptive controllers "
          "converge to the commanded speed, output tracking best",
          "H-LIP steady error about 1.1 m/s at 1.0 m/s commanded",
          "steady error at 1.0 m/s (forward, signed)", "m/s",
          {"hlip": Expectation("exceeds", "steady error larger than the 0.4 m/s bias", 0.4),
           "adaptive-state": _TRACK, "adaptive-output": _TRACK}),
    Claim("E5", "drag force while stepping in place",
          "a horizontal drag ramped 0 -> F over 5 s: H-LIP drifts faster as F grows and eventually falls; "
          "the adaptive controllers find a new equilibrium and step in place",
          "H-LIP error grows about linearly with F (Fig. 8); adaptive much lower; up to 100 N sagittal, 50 N lateral",
          "drift: distance travelled over the time, steady steps (80-100; quick form: the last 20 %)", "m/s",
          {"hlip": Expectation("worse", "drifts more than the adaptive controllers, or falls"),
           "adaptive-state": _TRACK, "adaptive-output": _TRACK}),
    Claim("E6", "slopes of +-0.1 rad",
          "impacts come early uphill and late downhill, more so at larger steps; H-LIP fails at high "
          "speed; the adaptive controllers track the commanded speed",
          "H-LIP fails at 1.0 m/s; adaptive tracks (Fig. 9)",
          "worst plateau error", "m/s",
          {"hlip": Expectation("fails", f"falls, or misses a plateau by more than {FAIL_ERROR} m/s"),
           "adaptive-state": _TRACK, "adaptive-output": _TRACK}),
    Claim("E7", "adaptation gain (safeguards off: the paper's plain laws)",
          "a larger Gamma converges faster but risks unstable transients; output tracking is more "
          "sensitive to the gain than state tracking",
          "no figure; Gamma = 0.2 I elsewhere",
          "convergence time on the 1.0 m/s plateau (error within 0.05 m/s for good)", "s",
          {"adaptive-state": Expectation("converges", "converges below its unstable gain"),
           "adaptive-output": Expectation("converges", "converges below its unstable gain; unstable at a gain no "
                                                        "larger than state tracking's")}),
)}


@dataclass(frozen=True)
class PaperRun:
    """One walk of the report: experiment id, variant (preset, force, slope or gain), controller,
    the arguments of ``examples/walk.py`` (without engine, seed and ``--out``)."""

    experiment: str
    variant: str
    controller: str
    args: tuple[str, ...] = field(default_factory=tuple)

    @property
    def label(self) -> str:
        """The run's folder name: ``e5-Fx50-hlip``."""
        return "-".join(x for x in (self.experiment.lower(), self.variant, self.controller) if x)


def paper_runs(controllers: tuple[str, ...], quick: bool = False) -> list[PaperRun]:
    """The runs of E1-E7 for ``controllers`` (E7: the adaptive ones), full form or ``quick``
    (shorter plateaus, fewer forces and gains)."""
    fwd = FORWARD_QUICK if quick else FORWARD
    e1 = (("sagittal", "0:0:4,0.5:0:4,1.0:0:5,0:0.3:5" if quick else None),
          ("lateral", "0:0:4,0:0.2:5,0:0.4:5" if quick else None))
    runs: list[PaperRun] = []
    for preset, profile in e1:
        runs += [PaperRun("E1", preset, c, ("--preset", preset, *(("--profile", profile) if profile else ())))
                 for c in controllers]
    runs += [PaperRun("E2", "", c, ("--payload", "10", "--profile", fwd)) for c in controllers]
    runs += [PaperRun("E3", "", c, ("--leg-scale", "2.5", "--profile", fwd)) for c in controllers]
    runs += [PaperRun("E4", "", c, ("--velocity-bias", "0.4", "--profile", "1.0:0:10" if quick else "1.0:0:20"))
             for c in controllers]
    for axis, f in (E5_FORCES_QUICK if quick else E5_FORCES):
        drag = f"{f:g}:0" if axis == "x" else f"0:{f:g}"
        runs += [PaperRun("E5", f"F{axis}{f:g}", c, ("--drag", drag, "--profile", "0:0:15" if quick else "0:0:30"))
                 for c in controllers]
    for s in (0.1, -0.1):
        runs += [PaperRun("E6", f"slope{s:+g}", c, ("--slope", f"{s:g}", "--profile", fwd)) for c in controllers]
    if "hlip" in controllers:  # what keeps our H-LIP up: the paper's H-LIP as written (deadbeat gain, T as horizon)
        runs += [PaperRun("E2", "as-written", "hlip", ("--payload", "10", "--profile", fwd, *PAPER_HLIP)),
                 *(PaperRun("E6", f"slope{s:+g}-as-written", "hlip", ("--slope", f"{s:g}", "--profile", fwd, *PAPER_HLIP))
                   for s in (0.1, -0.1))]
    for g in (E7_GAMMAS_QUICK if quick else E7_GAMMAS):
        runs += [PaperRun("E7", f"gamma{g:g}", c, ("--gamma", f"{g:g}", "--safeguards", "off", "--profile", fwd))
                 for c in controllers if c != "hlip"]
    return runs


# ---------------------------------------------------------------------- one run's figures


def worst_plateau_error(plateaus: list[dict]) -> float | None:
    """Largest |component| of the plateau errors (None: no plateau measured)."""
    errs = [abs(e) for p in plateaus if p.get("error") for e in p["error"]]
    return max(errs) if errs else None


def convergence_time(step_t: np.ndarray, footholds: np.ndarray, v_cmd: np.ndarray, start: float, end: float,
                     tol: float = TOL, window: int = 6) -> float | None:
    """Time after ``start`` from which the forward velocity from foot placement, averaged over
    ``window`` steps, stays within ``tol`` of ``v_cmd`` until ``end`` (None: it never settles)."""
    if len(step_t) < window + 2:
        return None
    fh = footholds[:, 0]
    t_mid, v = [], []
    for i in range(len(step_t) - window):
        a, b = i, i + window
        if step_t[a] < start or step_t[b] > end:
            continue
        t_mid.append(step_t[b])
        v.append((fh[b] - fh[a]) / (step_t[b] - step_t[a]))
    if not v:
        return None
    bad = np.abs(np.array(v) - v_cmd) > tol
    if bad[-1]:
        return None
    last_bad = np.nonzero(bad)[0]
    return float((t_mid[last_bad[-1] + 1] if len(last_bad) else t_mid[0]) - start)


def transient_peak(step_t: np.ndarray, footholds: np.ndarray, v_cmd: float, start: float, end: float,
                   window: int = 4) -> float | None:
    """Largest |forward velocity - v_cmd| (over ``window`` steps) from ``start`` to ``end``, m/s."""
    fh = footholds[:, 0]
    peaks = [abs((fh[i + window] - fh[i]) / (step_t[i + window] - step_t[i]) - v_cmd)
             for i in range(len(step_t) - window) if step_t[i] >= start and step_t[i + window] <= end]
    return max(peaks) if peaks else None


def drift(step_t: np.ndarray, footholds: np.ndarray, quick: bool) -> dict:
    """E5's metric: distance from the first to the last foothold of a span of steps over its
    time, m/s: steps 0-80 (transient) and 80-100 (steady), as the paper; the quick form (fewer
    steps) the first 80 % and the last 20 % of its steps."""
    n = len(step_t)
    if quick:
        cut = int(0.8 * (n - 1))
        spans = {"transient": (0, cut), "steady": (cut, n - 1)}
    else:
        spans = {"transient": (0, 80), "steady": (80, 100)}
    out = {}
    for name, (a, b) in spans.items():
        if b < n and b > a and step_t[b] > step_t[a]:
            out[name] = float(np.linalg.norm(footholds[b, :2] - footholds[a, :2]) / (step_t[b] - step_t[a]))
    return out


def run_measure(run: PaperRun, summary: Mapping, z: Mapping[str, np.ndarray], quick: bool) -> dict:
    """The figures of one finished run: ``value`` (the experiment's measure, None when it could
    not be measured), ``fell``, ``fall_time_s`` and the experiment's notes (per plateau errors,
    step offsets, drift, convergence)."""
    fell = bool(summary.get("fell"))
    plateaus = summary.get("plateaus") or []
    out: dict = {"fell": fell, "fall_time_s": float(summary.get("sim_time_s") or 0.0) if fell else None,
                 "plateau_errors": [p.get("error") for p in plateaus]}
    e = run.experiment
    has_steps = "step_t" in z and len(z["step_t"]) > 3
    if e in ("E1", "E2", "E3", "E6"):
        out["value"] = worst_plateau_error(plateaus)
        if e == "E3":
            m = run_metrics(z).get("last_window") or {}
            period = m.get("period_s")
            if period:
                u_star = 1.0 * period  # the controller plans u* = v T_measured on the 1.0 m/s plateau
                out["u_star_m"] = u_star
                out["u_cmd_offset_m"] = m["u_cmd_x"] - u_star
                out["u_actual_offset_m"] = m["u_actual_x"] - u_star
    elif e == "E4":
        last = plateaus[-1].get("error") if plateaus else None
        out["value"] = None if not last else float(last[0])
    elif e == "E5":
        d = drift(z["step_t"], z["step_foothold"], quick) if has_steps else {}
        out["drift_m_per_s"] = d
        out["value"] = d.get("steady")
    elif e == "E7":
        out["value"] = None
        if has_steps and "v_cmd" in z:
            t, vc = z["t"], z["v_cmd"][:, 0]
            top = np.nonzero(np.isclose(vc, vc.max()))[0]  # the command at its last plateau
            if len(top) and vc.max() > 0.5:
                start, end = float(t[top[0]]), float(t[top[-1]])
                out["convergence_s"] = convergence_time(z["step_t"], z["step_foothold"], float(vc.max()), start, end)
                out["value"] = out["convergence_s"]
            peaks = []  # after 2 s on each plateau of the command (its ramps excluded)
            for lo, hi in _plateau_spans(t, vc):
                p = transient_peak(z["step_t"], z["step_foothold"], float(vc[np.searchsorted(t, lo)]), lo + 2.0, hi)
                if p is not None:
                    peaks.append(p)
            out["transient_peak_m_per_s"] = max(peaks) if peaks else None
            out["unstable"] = fell or (out["transient_peak_m_per_s"] or 0.0) > UNSTABLE_ERROR
        else:
            out["unstable"] = fell
    return out


def _plateau_spans(t: np.ndarray, v: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) times of the spans where the command ``v`` (per tick) is constant."""
    if len(t) == 0:
        return []
    change = np.nonzero(np.abs(np.diff(v)) > 1e-12)[0]
    edges = [0, *(change + 1).tolist(), len(t) - 1]
    return [(float(t[a]), float(t[b])) for a, b in zip(edges[:-1], edges[1:]) if t[b] - t[a] > 2.5]


# ---------------------------------------------------------------------- verdicts


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def judge(claim: Claim, controller: str, runs: list[dict], peers: Mapping[str, list[dict]]) -> tuple[str, str]:
    """(verdict, reason) of one row: the figures of its runs over the seeds (:func:`run_measure`)
    against the paper's expectation for ``controller``; ``peers``: the runs of the other
    controllers in the same experiment variant and engine (H-LIP is compared with them)."""
    exp = claim.expect.get(controller, Expectation("none", "not run in the paper"))
    if exp.kind == "none":
        return "no claim", exp.text
    if not runs:
        return "not run", "no finished run"
    falls = sum(r["fell"] for r in runs)
    values = [r["value"] for r in runs if r.get("value") is not None and not r["fell"]]
    mean = _mean(values)
    if exp.kind == "tracks":
        if falls:
            return "differs", f"fell in {falls} of {len(runs)} runs (at {_fall_times(runs)})"
        if mean is None:
            return "differs", "not measured (too few steps)"
        if abs(mean) <= TOL:
            return "reproduced", f"{abs(mean):.3f} m/s within {TOL}"
        return "differs", f"{abs(mean):.3f} m/s, beyond {TOL} of the command"
    if exp.kind == "fails":
        ok = [r["fell"] or (r.get("value") is not None and r["value"] > FAIL_ERROR) for r in runs]
        if all(ok):
            return "reproduced", (f"fell in {falls} of {len(runs)} (at {_fall_times(runs)})" if falls else
                                  f"misses by {mean:.3f} m/s (> {FAIL_ERROR})")
        return "differs", (f"walks: {mean:.3f} m/s worst error, no fall in {len(runs) - falls} of {len(runs)} runs"
                           if mean is not None else "not measured")
    if exp.kind == "exceeds":
        if falls == len(runs):
            return "differs", f"fell in every run (at {_fall_times(runs)})"
        if mean is not None and abs(mean) > exp.value:
            return "reproduced", f"steady error {mean:+.3f} m/s, beyond the {exp.value:g} m/s bias"
        return "differs", f"steady error {mean:+.3f} m/s, within the {exp.value:g} m/s bias" if mean is not None \
            else "not measured"
    if exp.kind == "worse":
        peer_vals = [r["value"] for c, rs in peers.items() if c != controller for r in rs
                     if r.get("value") is not None and not r["fell"]]
        peer = _mean(peer_vals)
        if falls:
            return "reproduced", f"fell in {falls} of {len(runs)} (at {_fall_times(runs)})"
        if mean is None or peer is None:
            return "differs", "not measured"
        if mean > peer and mean > TOL:
            return "reproduced", f"{mean:.3f} m/s against {peer:.3f} for the adaptive controllers"
        if mean > peer:
            return "differs", f"{mean:.3f} m/s: above the adaptive controllers' {peer:.3f}, but within {TOL}"
        return "differs", f"{mean:.3f} m/s, not above the adaptive controllers' {peer:.3f}"
    if exp.kind == "steps":
        return _judge_steps(controller, runs, peers, falls)
    if exp.kind == "converges":
        unstable = sum(bool(r.get("unstable")) for r in runs)
        if unstable:
            return "unstable", f"unstable transient in {unstable} of {len(runs)} runs"
        if mean is None:
            return "differs", "did not settle within 0.05 m/s on the 1.0 m/s plateau"
        return "converges", f"settles in {mean:.1f} s"
    raise ValueError(f"unknown expectation {exp.kind!r}")


def _judge_steps(controller: str, runs: list[dict], peers: Mapping[str, list[dict]], falls: int) -> tuple[str, str]:
    if falls:
        return "differs", f"fell in {falls} of {len(runs)} runs"
    cmd = _mean([r["u_cmd_offset_m"] for r in runs if "u_cmd_offset_m" in r])
    act = _mean([r["u_actual_offset_m"] for r in runs if "u_actual_offset_m" in r])
    if cmd is None or act is None:
        return "differs", "not measured"
    tol_step = TOL * 0.3  # m: TOL at T = 0.3 s
    text = f"commanded step {cmd * 100:+.1f} cm from u*, actual {act * 100:+.1f} cm"
    if controller == "adaptive-state":
        ok = abs(cmd) <= tol_step and abs(act) > abs(cmd)
        return ("reproduced" if ok else "differs"), text
    mine = _mean([r["value"] for r in runs if r.get("value") is not None])
    other = _mean([r["value"] for r in peers.get("adaptive-state", []) if r.get("value") is not None and not r["fell"]])
    better = other is None or (mine is not None and mine <= other)
    ok = abs(act) <= tol_step and better
    cmp = "" if other is None or mine is None else f"; error {mine:.3f} against state tracking's {other:.3f} m/s"
    return ("reproduced" if ok else "differs"), text + cmp


def _fall_times(runs: list[dict]) -> str:
    return ", ".join(f"{r['fall_time_s']:.1f} s" for r in runs if r["fell"] and r.get("fall_time_s") is not None)
