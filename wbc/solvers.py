"""QP solvers behind one interface (TSID style): ProxQP dense for now.

Problem form::

    min_x 1/2 x^T H x + g^T x   s.t.   A x = b,   l <= C x <= u,   l_box <= x <= u_box
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from proxsuite import proxqp

log = logging.getLogger(__name__)


@dataclass
class SolverSettings:
    eps_abs: float = 1e-6
    eps_rel: float = 0.0
    max_iter: int = 200
    warm_start: bool = True


class QPSolver:
    """Interface: ``solve(...) -> (x, ok)``; ``status`` holds the last solver status text."""

    status: str = ""
    iterations: int = 0

    def solve(self, H, g, A, b, C, l, u, l_box, u_box) -> tuple[np.ndarray, bool]:
        raise NotImplementedError


class ProxQPSolver(QPSolver):
    """ProxQP dense with box constraints; warm-started from the previous solution.

    The first call initialises the solver (no warm start exists yet); a size change
    re-initialises it; a warm-started solve that fails is retried once from cold
    (counted in ``cold_retries``).
    """

    def __init__(self, settings: SolverSettings | None = None) -> None:
        self.settings = settings or SolverSettings()
        self._qp: proxqp.dense.QP | None = None
        self._dims: tuple[int, int, int] | None = None
        self.cold_retries = 0

    def _configure(self, qp: proxqp.dense.QP) -> None:
        s = qp.settings
        s.eps_abs = self.settings.eps_abs
        s.eps_rel = self.settings.eps_rel
        s.max_iter = self.settings.max_iter
        s.verbose = False
        s.initial_guess = proxqp.InitialGuess.NO_INITIAL_GUESS

    def solve(self, H, g, A, b, C, l, u, l_box, u_box):
        dims = (H.shape[0], A.shape[0], C.shape[0])
        if self._qp is None or dims != self._dims:
            self._qp = proxqp.dense.QP(*dims, True)
            self._configure(self._qp)
            self._qp.init(H, g, A, b, C, l, u, l_box, u_box)
            self._dims = dims
        else:
            self._qp.update(H, g, A, b, C, l, u, l_box, u_box, update_preconditioner=False)
        self._qp.solve()
        res = self._qp.results
        ok = res.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED
        if not ok and self._qp.settings.initial_guess != proxqp.InitialGuess.NO_INITIAL_GUESS:
            # a warm start from a far-away previous solution can stall: retry cold
            self.cold_retries += 1
            self._qp = proxqp.dense.QP(*dims, True)
            self._configure(self._qp)
            self._qp.init(H, g, A, b, C, l, u, l_box, u_box)
            self._qp.solve()
            res = self._qp.results
            ok = res.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED
        self.status = str(res.info.status).split(".")[-1]
        self.iterations = int(res.info.iter)
        x = res.x
        if ok and not np.all(np.isfinite(x)):
            ok = False
            self.status = "NON_FINITE_SOLUTION"
        if ok and self.settings.warm_start:
            self._qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        elif not ok:
            self._qp.settings.initial_guess = proxqp.InitialGuess.NO_INITIAL_GUESS
        return x, ok
