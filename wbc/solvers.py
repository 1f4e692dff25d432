"""QP solvers behind one interface (TSID style): ProxQP dense for now.

Problem form::

    min_x 1/2 x^T H x + g^T x   s.t.   A x = b,   l <= C x <= u,   l_box <= x <= u_box

(``l_box = u_box = None``: no box constraints).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from proxsuite import proxqp

log = logging.getLogger(__name__)
_SOLVED = proxqp.QPSolverOutput.PROXQP_SOLVED
_WARM = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
_COLD = proxqp.InitialGuess.NO_INITIAL_GUESS


_BACKENDS = {"automatic": proxqp.dense.DenseBackend.Automatic, "primal-dual": proxqp.dense.DenseBackend.PrimalDualLDLT,
             "primal": proxqp.dense.DenseBackend.PrimalLDLT}


@dataclass
class SolverSettings:
    """ProxQP settings. ``dense_backend``: ``"automatic"`` (the default, ProxQP's choice: the
    primal-dual LDLT for these sizes), ``"primal-dual"`` or ``"primal"`` (factorises only the
    n x n primal system: about 8 % faster per solve on the G1 and Cassie standing QPs, but
    two solves of one QP from different warm starts then differ by up to 2.5e-3 N m, above
    the 1e-3 the QP tests hold the default to, so it is not the default).

    Threads: ProxQP's dense solve is single-threaded; numpy/scipy's BLAS is not. For a 1 kHz
    loop on a small machine run with ``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1`` (set before
    numpy is imported, as ``benchmarks/`` do): BLAS threads on 50-dimensional products only
    add wake-up latency, and with two threads one 2x2 scipy Riccati solve took 48 ms wall."""

    eps_abs: float = 1e-6
    eps_rel: float = 0.0
    max_iter: int = 200
    warm_start: bool = True
    dense_backend: str = "automatic"

    def __post_init__(self) -> None:
        if self.dense_backend not in _BACKENDS:
            raise ValueError(f"dense_backend must be one of {sorted(_BACKENDS)}, got {self.dense_backend!r}")
        if not (self.eps_abs > 0 and self.eps_rel >= 0):
            raise ValueError(f"eps_abs must be > 0 and eps_rel >= 0, got {self.eps_abs}, {self.eps_rel}")
        if not (isinstance(self.max_iter, int) and self.max_iter > 0):
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")


class QPSolver:
    """Interface: ``solve(...) -> (x, ok)``; ``status`` holds the last solver status text."""

    status: str = ""
    iterations: int = 0

    def solve(self, H, g, A, b, C, l, u, l_box=None, u_box=None) -> tuple[np.ndarray, bool]:
        raise NotImplementedError


class ProxQPSolver(QPSolver):
    """ProxQP dense, with or without box constraints; warm-started from the previous solution.

    The first call initialises the solver (no warm start exists yet, so none is used); a
    size change (or boxes appearing or vanishing) re-initialises it; a warm-started solve
    that fails is retried once from cold (counted in ``cold_retries``). Later calls pass
    the new matrices with ``update`` (same preconditioner). The returned ``x`` is the
    solver's own buffer: copy it to keep it past the next solve.
    """

    def __init__(self, settings: SolverSettings | None = None) -> None:
        self.settings = settings or SolverSettings()
        self._qp: proxqp.dense.QP | None = None
        self._dims: tuple | None = None
        self._guess = _COLD
        self.cold_retries = 0

    def proxqp_settings(self) -> dict:
        """ProxQP settings this wrapper changes beyond :class:`SolverSettings` (none)."""
        return {}

    def _configure(self, qp: proxqp.dense.QP) -> None:
        s = qp.settings
        s.eps_abs = self.settings.eps_abs
        s.eps_rel = self.settings.eps_rel
        s.max_iter = self.settings.max_iter
        s.verbose = False
        s.initial_guess = _COLD
        self._guess = _COLD

    def _init(self, dims, H, g, A, b, C, l, u, l_box, u_box) -> None:
        box = dims[3]
        self._qp = proxqp.dense.QP(dims[0], dims[1], dims[2], box, proxqp.dense.HessianType.Dense,
                                   _BACKENDS[self.settings.dense_backend])
        self._configure(self._qp)
        if box:
            self._qp.init(H, g, A, b, C, l, u, l_box, u_box)
        else:
            self._qp.init(H, g, A, b, C, l, u)
        self._dims = dims

    def solve(self, H, g, A, b, C, l, u, l_box=None, u_box=None):
        box = l_box is not None or u_box is not None
        if box and (l_box is None or u_box is None):
            raise ValueError("give both l_box and u_box, or neither")
        dims = (H.shape[0], A.shape[0], C.shape[0], box)
        qp = self._qp
        if qp is None or dims != self._dims:
            self._init(dims, H, g, A, b, C, l, u, l_box, u_box)
            qp = self._qp
        elif box:
            qp.update(H, g, A, b, C, l, u, l_box, u_box, update_preconditioner=False)
        else:
            qp.update(H, g, A, b, C, l, u, update_preconditioner=False)
        qp.solve()
        res = qp.results
        info = res.info
        ok = info.status == _SOLVED
        if not ok and self._guess != _COLD:
            # a warm start from a far-away previous solution can stall: retry cold
            self.cold_retries += 1
            self._init(dims, H, g, A, b, C, l, u, l_box, u_box)
            qp = self._qp
            qp.solve()
            res = qp.results
            info = res.info
            ok = info.status == _SOLVED
        self.status = "PROXQP_SOLVED" if ok else str(info.status).split(".")[-1]
        self.iterations = info.iter
        x = res.x
        if ok and not math.isfinite(x.dot(x)):  # NaN and inf propagate (so would |x| > 1e154: garbage anyway)
            ok = False
            self.status = "NON_FINITE_SOLUTION"
        guess = _WARM if ok and self.settings.warm_start else _COLD
        if guess != self._guess:
            qp.settings.initial_guess = guess
            self._guess = guess
        return x, ok
