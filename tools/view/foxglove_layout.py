"""The Foxglove layout shipped as ``docs/foxglove/khepera.json``.

``python -m khepera.tools.view.foxglove_layout docs/foxglove/khepera.json`` writes it (robot ``k1``); the
test suite fails when the committed file differs. It is in the app's own layout format (what *Export
layout* writes and *Import from file* reads: ``configById`` panels, a ``layout`` tree of splits).
Left: a 3D panel in the ``arena`` frame with the walls, the robot (ground truth and odometry), its IR
rays, the goal and the learner's map. Right: plots of the discounted return and reward (Fig. 4), the
wheel commands and the IR readings, and the latest episode.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from khepera.tools.record.foxglove import ARENA, VIZ


def _plot(title: str, series: list[tuple[str, str]]) -> dict[str, Any]:
    return {"title": title, "paths": [{"value": v, "label": label, "enabled": True, "timestampMethod": "receiveTime"}
                                      for v, label in series],
            "showLegend": True, "legendDisplay": "floating", "showXAxisLabels": True, "showYAxisLabels": True,
            "isSynced": True, "xAxisVal": "timestamp"}


def _three_d(ns: str) -> dict[str, Any]:
    topics: dict[str, Any] = {f"{ns}/{VIZ}/{t}": {"visible": True} for t in ("arena", "goal", "ir", "map")}
    topics[f"{ns}/{VIZ}/truth"] = {"visible": True, "type": "arrow", "color": "#1f77b4ff"}
    topics[f"{ns}/{VIZ}/odometry"] = {"visible": True, "type": "arrow", "color": "#aaaaaaff"}
    return {"followTf": ARENA, "followMode": "follow-none", "topics": topics,
            "cameraState": {"perspective": False, "distance": 0.6, "phi": 0, "thetaOffset": 0,
                            "target": [0.15, 0.15, 0], "targetOffset": [0, 0, 0], "targetOrientation": [0, 0, 0, 1],
                            "fovy": 45, "near": 0.001, "far": 100},
            "scene": {"backgroundColor": "#ffffffff"}}


def layout(robot: str = "k1") -> dict[str, Any]:
    ns = f"khepera/{robot}"
    step = f"{ns}/learner/step"
    panels = {
        "3D!arena": _three_d(ns),
        "Plot!fig4": _plot("Fig. 4: discounted return", [(f"{step}.discounted_return", "G"), (f"{step}.reward", "r")]),
        "Plot!wheels": _plot("wheels", [(f"{ns}/cmd/wheels.left", "left"), (f"{ns}/cmd/wheels.right", "right")]),
        "Plot!ir": _plot("IR", [(f"{ns}/sensors/proximity.values[{i}]", f"IR {i}") for i in range(8)]),
        "RawMessages!episodes": {"topicPath": f"{ns}/episode", "expansion": "all"},
    }
    side = {"direction": "column", "splitPercentage": 30, "first": "Plot!fig4",
            "second": {"direction": "column", "splitPercentage": 33, "first": "Plot!wheels",
                       "second": {"direction": "column", "splitPercentage": 50, "first": "Plot!ir",
                                  "second": "RawMessages!episodes"}}}
    return {"configById": panels, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
            "playbackConfig": {"speed": 1, "messageOrder": "receiveTime"},
            "layout": {"direction": "row", "splitPercentage": 60, "first": "3D!arena", "second": side}}


def render(robot: str = "k1") -> str:
    return json.dumps(layout(robot), indent=2) + "\n"


def main(argv: list[str]) -> int:
    """Write the layout to ``argv[1]``, or print it."""
    Path(argv[1]).write_text(render(), encoding="utf-8") if len(argv) > 1 else sys.stdout.write(render())
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
