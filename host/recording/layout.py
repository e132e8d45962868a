"""The Foxglove layout shipped as config/foxglove-layout.json, built from the channels' topics with
foxglove-sdk's layout types: the trajectory seen from above (scene, robot and reference frames),
the tracking errors, the velocities, the adapted weights Û, the link statistics and the events.

`python -m host.recording.layout` writes the file again (a test checks that it matches).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

from host.recording.channels import CONTROLLER, EVENTS, LINK, SCENE, TF, WORLD
from model.config_file import REPO_ROOT

LAYOUT_FILE = REPO_ROOT / "config" / "foxglove-layout.json"


def _plot(title: str, series: dict[str, str]) -> fl.PlotPanel:
    """A plot against time of FIELD of TOPIC for each label: "TOPIC.FIELD"."""
    paths = [fl.PlotSeries(value=path, label=label) for label, path in series.items()]
    return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=paths, show_legend=True))


def _c(field: str) -> str:
    return f"{CONTROLLER}.{field}"


def layout() -> fl.Layout:
    trajectory = fl.ThreeDeePanel(
        title="trajectory",
        config=fl.ThreeDeeConfig(
            follow_tf=WORLD,
            fixed_frame=WORLD,
            camera_state=fl.ThreeDeeCameraState(perspective=False, distance=3.0),
            topics={
                SCENE: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                TF: fl.BaseRendererBaseSettings(visible=True),
            },
        ),
    )
    errors = _plot("tracking errors", {"e1 [m]": _c("e1"), "e2 [m]": _c("e2"), "e3 [rad]": _c("e3")})
    velocities = _plot(
        "velocities",
        {
            "vc [m/s]": _c("vc"),
            "ωc [rad/s]": _c("wc"),
            "v encoders [m/s]": _c("v"),
            "ω encoders [rad/s]": _c("w"),
        },
    )
    weights = _plot(
        "adapted weights Û", {"U1 [kg]": _c("U1"), "U2 [kg m²]": _c("U2"), "U3 [kg m²]": _c("U3")}
    )
    link = _plot(
        "link statistics",
        {
            "lost samples": f"{LINK}.lost_samples",
            "skipped samples": f"{LINK}.skipped_samples",
            "late flags": f"{LINK}.late_flags",
            "receive errors": f"{LINK}.rx_errors",
            "reboots": f"{LINK}.reboots",
        },
    )
    latency = _plot("response latency", {"SAMPLE read -> PWM written [ms]": f"{LINK}.latency_ms"})
    events = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render=EVENTS))

    def column(*panels: object) -> fl.SplitContainer:
        return fl.SplitContainer(direction="column", items=[fl.SplitItem(content=p) for p in panels])

    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=2, content=column(trajectory, events)),
                fl.SplitItem(proportion=2, content=column(errors, velocities, weights)),
                fl.SplitItem(proportion=1, content=column(link, latency)),
            ],
        )
    )


def layout_json() -> str:
    """The layout as the file holds it: indented, for readable diffs."""
    return json.dumps(json.loads(layout().to_json()), indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str]) -> int:
    path = Path(argv[0]) if argv else LAYOUT_FILE
    path.write_text(layout_json(), encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
