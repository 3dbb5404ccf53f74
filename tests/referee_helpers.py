"""The referee tests' scenario and a free TCP port."""

from __future__ import annotations

import socket

SCENARIO = {
    "name": "referee-test",
    "seed": 3,
    "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
    "camps": [{"name": "red", "color": "#e03c31"}, {"name": "blue", "color": "#2f6fdf"}],
    "groups": [
        {
            "name": "wing",
            "count": 3,
            "model": "c172x",
            "camp": "red",
            "altitude_m": 300,
            "heading_deg": 90,
            "layout": {"type": "line", "spacing_m": 60},
        },
        {
            "name": "quad",
            "count": 2,
            "model": "F450",
            "camp": "blue",
            "altitude_m": 40,
            "layout": {"type": "line", "spacing_m": 20, "center": {"north_m": 200}},
        },
        {"name": "spy", "model": "F450", "camp": "red", "altitude_m": 60, "layout": {"center": {"east_m": -300}}},
    ],
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
