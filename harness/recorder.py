"""The time series of a run: named columns of float64 rows, saved as one NPZ.

Each column is a preallocated array that doubles when full, so recording a row costs a copy
into place (no per-row allocation, no stacking at the end). Columns grow independently: the
per-tick columns get a row every tick, the per-step ones (``step_*``) one per touchdown.
"""

from __future__ import annotations

import numpy as np

from .files import write_npz

#: rows allocated for a new column (it doubles when full)
INITIAL_ROWS = 1024


class TimeSeries:
    """Per-tick (or per-step) records: column name -> rows of one fixed shape, float64.

    ``add(name=value, ...)`` appends one row to each named column (a scalar, a sequence or an
    array; copied, so callers may pass live buffers). A column's row shape is fixed by its
    first row; a row of another shape is a ValueError naming the column.
    """

    def __init__(self) -> None:
        self._data: dict[str, np.ndarray] = {}
        self._rows: dict[str, int] = {}

    def add(self, **values) -> None:
        for name, value in values.items():
            buf = self._data.get(name)
            n = self._rows.get(name, 0)
            if buf is None:
                row = np.asarray(value, dtype=float)
                buf = self._data[name] = np.empty((INITIAL_ROWS, *row.shape))
            elif n == len(buf):
                grown = np.empty((2 * n, *buf.shape[1:]))
                grown[:n] = buf
                buf = self._data[name] = grown
            if np.shape(value) != buf.shape[1:]:
                raise ValueError(f"column {name!r}: row {n} has shape {np.shape(value)}, the column's rows "
                                 f"{buf.shape[1:]}")
            buf[n] = value
            self._rows[name] = n + 1

    def rows(self, name: str) -> int:
        """Rows recorded in column ``name`` (0: none)."""
        return self._rows.get(name, 0)

    def __contains__(self, name: str) -> bool:
        return self._rows.get(name, 0) > 0

    def column(self, name: str) -> np.ndarray:
        """The rows of ``name`` (n, ...) recorded so far (a view: valid until the next add)."""
        return self._data[name][: self._rows[name]]

    def arrays(self) -> dict[str, np.ndarray]:
        """Every column with rows, name -> (n, ...) array (views, valid until the next add)."""
        return {k: self._data[k][:n] for k, n in self._rows.items() if n}

    def save(self, path: str) -> None:
        """Write the NPZ atomically (a temporary file renamed to ``path``)."""
        write_npz(path, self.arrays())


#: the ``stance`` column's code of each foot
STANCE_CODES = {"left": 0.0, "right": 1.0}


def record_walking(series: TimeSeries, tick) -> None:
    """The columns of a walking tick (:class:`harness.episode.Tick` of a
    :class:`wbc.walking.WalkingController`), and of the touchdowns it had.

    Per tick: ``t`` (s, the measured state's time), ``q`` (nq,) (the true state after the
    tick's step), ``com`` (3,) (the controller model's COM at the measured state), ``v_cmd``
    (3,), ``base_heading_cmd``, ``u_cmd`` (2,), ``solved``, ``x_sagittal`` and ``x_lateral``
    (2,), ``swing_ref`` (3,), ``target_foothold`` (3,) (telemetry ``swing_target``),
    ``predicted_state`` (6,), ``stance`` (0 left, 1 right), ``stance_sole`` (3,),
    ``swing_foot`` (3,), ``com_height_ref`` (above ``stance_sole[2]``), ``tau`` (nu,).
    Per touchdown: ``step_t``, ``step_u_cmd``, ``step_u_actual``, ``step_foothold``,
    ``step_x_sagittal``, ``step_x_lateral``, ``step_theta_sagittal``, ``step_theta_lateral``.
    """
    tel = tick.telemetry
    series.add(t=tick.t, q=tick.state.q, com=tel.com, plant_com=tick.plant_com, v_cmd=tick.command,
               base_heading_cmd=tel.base_heading_cmd,
               u_cmd=tel.u_cmd, solved=tel.solved, x_sagittal=tel.x_sagittal, x_lateral=tel.x_lateral,
               swing_ref=tel.swing_ref, target_foothold=tel.swing_target, predicted_state=tel.predicted_state,
               stance=STANCE_CODES[tel.stance.value], stance_sole=tel.stance_sole, swing_foot=tel.swing_foot,
               com_height_ref=tel.com_height_ref, tau=tel.tau)
    for s in tel.steps:
        series.add(step_t=s.t, step_u_cmd=s.u_cmd, step_u_actual=s.u_actual, step_foothold=s.foothold,
                   step_x_sagittal=s.x_sagittal, step_x_lateral=s.x_lateral,
                   step_theta_sagittal=s.theta_sagittal, step_theta_lateral=s.theta_lateral)


def record_standing(series: TimeSeries, tick) -> None:
    """The columns of a standing tick: ``t``, ``q`` (the measured state the controller saw),
    ``com`` and ``com_ref`` (3,), ``tau`` (nu,), ``solved``."""
    tel = tick.telemetry
    series.add(t=tick.t, q=tick.measured.q, com=tel.com, com_ref=tel.com_ref, tau=tel.tau, solved=tel.solved)
