"""The answer of /hopper/set_terrain, one wording for sim_node and the emulating driver_node."""

from __future__ import annotations

import math
from typing import Any, Callable


def answer_set_terrain(response: Any, apply: Callable[[], Any], on_change: Callable[[], None]) -> Any:
    """Fill a ``hopper_msgs/SetTerrain`` response: ``apply()`` sets the floor and returns it (with
    ``floor_height`` and ``slope``) or raises ValueError / TimeoutError, which leaves the floor as
    it was; ``on_change()`` then announces the new floor (``/hopper/terrain``)."""
    try:
        terrain = apply()
    except (ValueError, TimeoutError) as error:
        response.success, response.message = False, f"terrain refused, the floor stays: {error}"
        return response
    on_change()
    response.success = True
    response.message = f"floor at {terrain.floor_height:.3f} m, slope {math.degrees(terrain.slope):.1f} deg"
    return response
