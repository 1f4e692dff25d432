"""Which controller contact point a floor contact on a user plant's geom belongs to.

A map names, for each controller contact point (``left-toe``, ``left-heel``, ...), plant
geoms (or URDF links) directly, or plant bodies whose collision geoms are meant. One plant
geom may serve several points of one controller body, e.g. a single capsule or box sole for
toe and heel: a floor contact on it goes to the nearest of those points (:class:`SharedGeom`).
Engine-independent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["SharedGeom", "assign_contact_geoms"]


@dataclass
class SharedGeom:
    """A plant geom serving several contact points of one controller body.

    Attributes:
        body: the engine's id of the plant body (link) the geom is on.
        names: the contact point names.
        points: (k, 3) their positions in that plant body's frame, m (set once the plant
            has been put at the standing pose, see the backends).
    """

    body: int
    names: tuple[str, ...]
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def nearest(self, position: np.ndarray, body_pos: np.ndarray, body_rot: np.ndarray) -> str:
        """Name of the point nearest a world contact position (3,), given the body's world pose ((3,), (3, 3))."""
        local = body_rot.T @ (np.asarray(position, dtype=float) - body_pos)
        return self.names[int(np.argmin(np.linalg.norm(self.points - local, axis=1)))]


def assign_contact_geoms(points_of_geom: dict[int, list[str]], body_of_point: dict[str, str],
                         plant_body_of_geom: dict[int, int], where: str,
                         geom_name) -> dict[int, str | SharedGeom]:
    """Geom id -> its contact point name, or a :class:`SharedGeom` when several points list it.

    Args:
        points_of_geom: plant geom id -> the contact points whose map entry gives it.
        body_of_point: contact point -> its controller body.
        plant_body_of_geom: plant geom id -> plant body id.
        where: prefix of error messages (the map file).
        geom_name: callable, geom id -> a printable name.

    Raises:
        ValueError: one geom listed for points of different controller bodies.
    """
    out: dict[int, str | SharedGeom] = {}
    for g, names in points_of_geom.items():
        names = list(dict.fromkeys(names))
        bodies = sorted({body_of_point[n] for n in names})
        if len(bodies) > 1:
            raise ValueError(f"{where}: [contacts]: geom {geom_name(g)!r} is listed for {names}, which are on different "
                             f"controller bodies {bodies}")
        out[g] = names[0] if len(names) == 1 else SharedGeom(plant_body_of_geom[g], tuple(names))
    return out
