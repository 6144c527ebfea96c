"""Hand-made scenarios the tests share, in the scenario file's layout (``parse_scenario``)."""

from __future__ import annotations

#: a straight walk of 8 steps of 0.25 m, one a second
WALK8 = {"steps": 8, "step_length": 0.25, "step_time": 1.0, "step_width": 0.22}


def one_box(
    size: list[float], position: list[float], velocity: list[float], oid: str = "box1"
) -> dict:
    """WALK8 with one unturned box of ``size`` (depth, width, height) at ``position`` that moves
    with ``velocity`` (m/s)."""
    return {
        "name": oid,
        "walk": dict(WALK8),
        "object": [
            {
                "id": oid,
                "shape": "box",
                "size": size,
                "position": position,
                "yaw": 0.0,
                "velocity": velocity,
            }
        ],
    }
