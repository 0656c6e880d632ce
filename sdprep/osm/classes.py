"""The OSM road-skeleton classes: which ``highway=*`` values are drivable roads, and their class.

This table is data, the single place that decides what enters the SD map (docs/contract.md section 4); it is
recorded in every store manifest. Values not listed (footway, cycleway, path, steps, pedestrian,
track, bridleway, corridor, construction, proposed, platform, ...) are dropped, as are ways tagged
``area=yes`` (squares and plazas drawn as closed highway ways).
"""

from __future__ import annotations

from typing import Final

# highway value -> road class (the paper's SD map draws every drivable road; classes allow
# per-class channels). Source: OSM wiki "Key:highway", sections "Roads" and "Link roads".
ROAD_CLASSES: Final[dict[str, str]] = {
    "motorway": "motorway",
    "motorway_link": "motorway",
    "trunk": "trunk",
    "trunk_link": "trunk",
    "primary": "primary",
    "primary_link": "primary",
    "secondary": "secondary",
    "secondary_link": "secondary",
    "tertiary": "tertiary",
    "tertiary_link": "tertiary",
    "unclassified": "minor",
    "residential": "minor",
    "living_street": "minor",
    "road": "minor",
    "service": "service",
}

# Tag values that take a way out even when its highway value is listed.
EXCLUDE_TAGS: Final[dict[str, frozenset[str]]] = {
    "area": frozenset({"yes"}),
}


def road_class(highway: str | None) -> str | None:
    """The class of a ``highway`` value, or None when it is not part of the road skeleton."""
    if highway is None:
        return None
    return ROAD_CLASSES.get(highway)


def oneway_direction(tags: dict[str, str]) -> int:
    """OSM oneway as +1 (along the way), -1 (against it) or 0 (both ways); motorways imply +1."""
    value = tags.get("oneway", "").lower()
    if value in ("yes", "true", "1"):
        return 1
    if value in ("-1", "reverse"):
        return -1
    if value in ("no", "false", "0"):
        return 0
    if tags.get("highway") in ("motorway", "motorway_link") or tags.get("junction") == "roundabout":
        return 1
    return 0


def lane_count(tags: dict[str, str]) -> int:
    """``lanes=*`` as an int (0 when absent or unreadable, e.g. ``2;3``)."""
    try:
        return max(0, int(tags.get("lanes", "0")))
    except ValueError:
        return 0
