"""The closed loop of an episode (being moved here from examples/walk.py and stand.py)."""

from __future__ import annotations


def contact_arrows(cache, contacts) -> dict:
    """Touching contact point -> (world position (3,), world force (3,)), for the viewer.

    Args:
        cache: the controller's :class:`wbc.KinematicsCache` of the tick (frame positions).
        contacts: ``backend.contacts()``.
    """
    return {n: (cache.placement(cache.frame_id(n)).translation.copy(), c.force) for n, c in contacts.items() if c.active}
