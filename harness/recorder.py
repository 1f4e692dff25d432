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
        self._shapes: dict[str, tuple] = {}  # each column's row shape

    def add(self, **values) -> None:
        self.add_columns(values)

    def add_columns(self, values: dict) -> None:
        """:meth:`add` with the columns in a mapping (name -> value): one row each."""
        data, rows, shapes = self._data, self._rows, self._shapes
        for name, value in values.items():
            n = rows.get(name, 0)
            shape = shapes.get(name)
            if shape is None or n == len(data[name]):
                self._make_room(name, value, n)
                shape = shapes[name]
            # the row's shape: a plain float (or bool, int) is (), an array its own (cheap checks first)
            kind = type(value)
            if kind is float or kind is bool or kind is int:
                ok = shape == ()
            elif kind is np.ndarray:
                ok = value.shape == shape
            else:
                ok = np.shape(value) == shape
            if not ok:
                raise ValueError(f"column {name!r}: row {n} has shape {np.shape(value)}, the column's rows "
                                 f"{shape}")
            data[name][n] = value
            rows[name] = n + 1

    def _make_room(self, name: str, value, n: int) -> None:
        """A new column (its row shape from ``value``) or a full one doubled."""
        buf = self._data.get(name)
        if buf is None:
            row = np.asarray(value, dtype=float)
            self._data[name] = np.empty((INITIAL_ROWS, *row.shape))
            self._shapes[name] = row.shape
        else:
            grown = np.empty((2 * n, *buf.shape[1:]))
            grown[:n] = buf
            self._data[name] = grown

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


def record_tick(series: TimeSeries, tick) -> None:
    """The columns of one tick (a :class:`harness.episode.Tick`) as its controller's telemetry
    names them (``telemetry.columns(tick)``: e.g. :meth:`walking.telemetry.WalkingTelemetry.columns`,
    :meth:`walking.standing.StandingTelemetry.columns`), and a row of per-step columns for
    each touchdown of the tick (``telemetry.step_columns()``)."""
    tel = tick.telemetry
    series.add_columns(tel.columns(tick))
    for row in tel.step_columns():
        series.add_columns(row)
