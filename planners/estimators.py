"""Online estimators for the linear parametric model ``z_k = Theta^T phi_k``.

``phi (N,)`` is the regressor, ``z (m,)`` the measurement, ``Theta (N, m)`` the estimate.
Both estimators share one interface (:class:`ParameterEstimator`) and the same
safeguards for use on a real robot:

- a dead zone: no update while every prediction error component is within it;
- clipping of outlier prediction errors (per component) before they enter the update;
- refusal of any update whose result is non-finite or fails a caller-supplied validity
  check (e.g. "the learned (A, B) stays controllable and (I - A) invertible"); the
  previous estimate is kept and the refusal counted.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Callable, Optional

import numpy as np

from . import _validation as check

logger = logging.getLogger(__name__)

#: validity check on a candidate ``Theta (N, m)``; return False to refuse the update
ThetaValidator = Callable[[np.ndarray], bool]

ESTIMATOR_METHODS = ("projection", "rls")


@dataclass(frozen=True)
class EstimatorConfig:
    """Configuration of a parameter estimator.

    Attributes:
        method: ``"projection"`` (projection algorithm) or ``"rls"`` (recursive least
            squares with exponential forgetting).
        gamma: projection gain: a scalar ``g`` (meaning ``g I``) or an (N, N) matrix.
        forgetting: RLS forgetting factor in (0, 1].
        p0: RLS initial covariance ``p0 I``.
        p_max: RLS covariance trace bound (prevents wind-up without excitation).
        dead_zone: scalar or (m,) per-component bound; no update while ``|e_i| <= dead_zone_i``
            for all ``i`` (``e = z - Theta^T phi``). 0 disables it.
        error_clip: scalar or (m,) per-component bound applied to ``e`` before the update
            (outlier protection); None disables it.
    """

    method: str = "projection"
    gamma: Any = 0.2
    forgetting: float = 0.99
    p0: float = 100.0
    p_max: float = 1e4
    dead_zone: Any = 0.0
    error_clip: Any = None

    def __post_init__(self) -> None:
        if self.method not in ESTIMATOR_METHODS:
            raise ValueError(f"estimator method must be one of {list(ESTIMATOR_METHODS)}, got {self.method!r}")
        f = check.positive(self.forgetting, "forgetting")
        if f > 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {self.forgetting!r}")
        check.positive(self.p0, "p0")
        check.positive(self.p_max, "p_max")
        if np.ndim(self.gamma) == 0:
            check.positive(self.gamma, "gamma")
        if np.any(np.asarray(self.dead_zone, dtype=float) < 0):
            raise ValueError(f"dead_zone must be >= 0, got {self.dead_zone!r}")
        if self.error_clip is not None and np.any(np.asarray(self.error_clip, dtype=float) <= 0):
            raise ValueError(f"error_clip must be > 0 or None, got {self.error_clip!r}")


class ParameterEstimator(ABC):
    """Online estimator of ``Theta`` in ``z = Theta^T phi``.

    Args:
        theta0: initial estimate, shape (N, m).
        config: estimator configuration (gains and safeguards).
        validator: optional check of a candidate estimate; an update it rejects is refused.

        projection: optional map of a candidate onto the allowed parameter set, applied
            before the validity check (parameter projection, :class:`planners.Safeguards`).

    Counters: ``n_samples`` (calls to :meth:`update`), ``n_updates`` (accepted),
    ``n_dead_zone`` (skipped in the dead zone), ``n_clipped`` (error clipped),
    ``n_projected`` (candidate projected), ``n_refused`` (candidate non-finite or
    rejected by the validator).
    """

    def __init__(self, theta0: np.ndarray, config: EstimatorConfig = EstimatorConfig(),
                 validator: Optional[ThetaValidator] = None,
                 projection: Optional[Callable[[np.ndarray], np.ndarray]] = None) -> None:
        theta0 = np.array(theta0, dtype=float)
        if theta0.ndim != 2:
            raise ValueError(f"theta0 must be a 2-D array (N, m), got shape {theta0.shape}")
        self._theta0 = check.array(theta0, theta0.shape, "theta0")
        self.config = config
        self.validator = validator
        self.projection = projection
        n, m = theta0.shape
        self._dead_zone = _per_component(config.dead_zone, m, "dead_zone")
        self._clip = None if config.error_clip is None else _per_component(config.error_clip, m, "error_clip")
        self.reset()

    # --- public interface ---------------------------------------------------------------
    @property
    def theta(self) -> np.ndarray:
        """Current estimate, shape (N, m) (a copy)."""
        return self._theta.copy()

    @property
    def shape(self) -> tuple[int, int]:
        """``(N, m)``."""
        return self._theta.shape

    @property
    def last_error(self) -> Optional[np.ndarray]:
        """Prediction error ``z - Theta^T phi`` of the last sample (before clipping), (m,)."""
        return None if self._last_error is None else self._last_error.copy()

    def predict(self, phi: np.ndarray) -> np.ndarray:
        """``Theta^T phi``, shape (m,)."""
        return self._theta.T @ check.array(phi, (self.shape[0],), "phi")

    def update(self, phi: np.ndarray, z: np.ndarray) -> bool:
        """Process one sample; return True if the estimate changed."""
        n, m = self.shape
        phi = check.array(phi, (n,), "phi")
        z = check.array(z, (m,), "z")
        self.n_samples += 1
        e = z - self._theta.T @ phi
        self._last_error = e.copy()
        if self._dead_zone.any() and np.all(np.abs(e) <= self._dead_zone):
            self.n_dead_zone += 1
            return False
        if self._clip is not None and np.any(np.abs(e) > self._clip):
            self.n_clipped += 1
            e = np.clip(e, -self._clip, self._clip)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            candidate, pending = self._propose(phi, e)
        if self.projection is not None and np.isfinite(candidate).all():
            projected = self.projection(candidate)
            if not np.array_equal(projected, candidate):
                self.n_projected += 1
            candidate = projected
        if not np.isfinite(candidate).all() or (self.validator is not None and not self.validator(candidate)):
            self.n_refused += 1
            logger.debug("estimator update refused (%d so far); keeping the previous estimate", self.n_refused)
            return False
        self._theta = candidate
        self._commit(pending)
        self.n_updates += 1
        return True

    def reset(self, theta0: Optional[np.ndarray] = None) -> None:
        """Restart from ``theta0`` (default: the initial estimate) and zero the counters."""
        if theta0 is not None:
            self._theta0 = check.array(theta0, self._theta0.shape, "theta0")
        self._theta = self._theta0.copy()
        self._last_error: Optional[np.ndarray] = None
        self.n_samples = self.n_updates = self.n_dead_zone = self.n_clipped = self.n_refused = 0
        self.n_projected = 0
        self._reset_state()

    # --- algorithm hooks ----------------------------------------------------------------
    @abstractmethod
    def _propose(self, phi: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, Any]:
        """Candidate estimate after the error ``e``, and internal state to commit if accepted."""

    def _commit(self, pending: Any) -> None:
        """Adopt the internal state of an accepted candidate."""

    def _reset_state(self) -> None:
        """Reset algorithm-specific state."""


class ProjectionEstimator(ParameterEstimator):
    """Projection algorithm: ``Theta <- Theta + Gamma phi e^T / (phi^T phi)``.

    ``Gamma`` is ``config.gamma`` (scalar times identity, or (N, N)). With a constant
    entry in ``phi``, ``phi^T phi >= 1``.
    """

    def __init__(self, theta0: np.ndarray, config: EstimatorConfig = EstimatorConfig(),
                 validator: Optional[ThetaValidator] = None,
                 projection: Optional[Callable[[np.ndarray], np.ndarray]] = None) -> None:
        super().__init__(theta0, config, validator, projection)
        n = self.shape[0]
        if np.ndim(config.gamma) == 0:
            self.gamma = float(config.gamma) * np.eye(n)
        else:
            self.gamma = check.array(config.gamma, (n, n), "gamma")

    def _propose(self, phi: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, Any]:
        denom = float(phi @ phi)
        if denom <= 0.0:
            return np.full_like(self._theta, np.nan), None
        return self._theta + np.outer(self.gamma @ phi, e) / denom, None


class RLSEstimator(ParameterEstimator):
    """Recursive least squares with forgetting factor ``f``.

    ``k = P phi / (f + phi^T P phi)``, ``Theta <- Theta + k e^T``,
    ``P <- (P - k phi^T P) / f``, with ``trace(P)`` bounded by ``config.p_max``.
    """

    def _reset_state(self) -> None:
        self._P = self.config.p0 * np.eye(self.shape[0])

    @property
    def covariance(self) -> np.ndarray:
        """Current ``P``, shape (N, N) (a copy)."""
        return self._P.copy()

    def _propose(self, phi: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, Any]:
        f = self.config.forgetting
        P_phi = self._P @ phi
        k = P_phi / (f + phi @ P_phi)
        P = (self._P - np.outer(k, P_phi)) / f
        P = 0.5 * (P + P.T)
        trace = np.trace(P)
        if trace > self.config.p_max:
            P *= self.config.p_max / trace
        return self._theta + np.outer(k, e), P

    def _commit(self, pending: Any) -> None:
        self._P = pending


def make_estimator(theta0: np.ndarray, config: EstimatorConfig = EstimatorConfig(),
                   validator: Optional[ThetaValidator] = None,
                   projection: Optional[Callable[[np.ndarray], np.ndarray]] = None) -> ParameterEstimator:
    """The estimator named by ``config.method`` ("projection" or "rls")."""
    cls = {"projection": ProjectionEstimator, "rls": RLSEstimator}[config.method]
    return cls(theta0, config, validator, projection)


def _per_component(value: Any, m: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(m, float(arr))
    return check.array(arr, (m,), name)
