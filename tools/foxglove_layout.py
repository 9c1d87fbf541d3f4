"""The Foxglove layout shipped as ``docs/foxglove/khepera.json``, built with ``foxglove.layouts``.

``python -m khepera.tools.foxglove_layout docs/foxglove/khepera.json`` writes it (robot ``k1``); the
test suite fails when the committed file differs. Left: a 3D panel in the ``arena`` frame with the walls,
the robot (ground truth and odometry), its IR rays, the goal and the learner's map. Right: plots of the
discounted return and reward (Fig. 4), the wheel commands and the IR readings, and the latest episode.
"""

from __future__ import annotations

import sys
from pathlib import Path

import foxglove.layouts as fl

from khepera.tools.foxglove_map import ARENA, VIZ


def _plot(title: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=v, label=label) for v, label in series], show_legend=True))


def layout(robot: str = "k1") -> fl.Layout:
    ns = f"khepera/{robot}"
    scene = {f"{ns}/{VIZ}/{t}": fl.BaseRendererSceneUpdateTopicSettings(visible=True)
             for t in ("arena", "goal", "ir", "map")}
    poses = {f"{ns}/{VIZ}/truth": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#1f77b4"),
             f"{ns}/{VIZ}/odometry": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#aaaaaa")}
    three = fl.ThreeDeePanel(title="arena", config=fl.ThreeDeeConfig(
        follow_tf=ARENA, fixed_frame=ARENA, follow_mode="follow-none", topics={**scene, **poses}))
    step = f"{ns}/learner/step"
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=_plot("Fig. 4: discounted return", [(f"{step}.discounted_return", "G"),
                                                                  (f"{step}.reward", "reward")])),
        fl.SplitItem(content=_plot("wheels", [(f"{ns}/cmd/wheels.left", "left"), (f"{ns}/cmd/wheels.right", "right")])),
        fl.SplitItem(content=_plot("IR", [(f"{ns}/sensors/proximity.values[{i}]", f"IR {i}") for i in range(8)])),
        fl.SplitItem(content=fl.RawMessagesPanel(title="episodes", config=fl.RawMessagesConfig(
            topic_path=f"{ns}/episode"))),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=three), fl.SplitItem(proportion=2, content=plots)]))


def render(robot: str = "k1") -> str:
    import json

    return json.dumps(json.loads(layout(robot).to_json()), indent=2) + "\n"




def main(argv: list[str]) -> int:
    """Write the layout to ``argv[1]``, or print it."""
    Path(argv[1]).write_text(render(), encoding="utf-8") if len(argv) > 1 else sys.stdout.write(render())
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
