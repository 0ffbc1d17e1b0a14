"""The Foxglove layout that ships as ``docs/foxglove-layout.json`` (Foxglove: Layouts, Import from file).

The classic layout file (``configById``, ``layout``) for one vehicle's topics of ``transports.foxglove_scene``:
a 3D panel following ``world`` with the scene and ``/tf``, Plot panels of the position error (m) and the
swing (deg) from the state topic, a Parameters panel and a Log panel of the events topic. Pure data.
"""

from __future__ import annotations

from typing import Any

from transports.foxglove_scene import TF_TOPIC, WORLD_FRAME, events_topic, scene_topic, state_topic


def _series(topic: str, field: str, label: str) -> dict[str, Any]:
    return {"value": f"{topic}.{field}", "enabled": True, "timestampMethod": "receiveTime", "label": label}


def _plot(title: str, series: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "foxglovePanelTitle": title,
        "paths": series,
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "isSynced": True,
        "xAxisVal": "timestamp",
    }


def foxglove_layout(vehicle: str = "quad1") -> dict[str, Any]:
    """The Foxglove layout of ``docs/foxglove-layout.json`` (Layouts, Import from file) for ``vehicle``: a 3D
    panel in ``world`` with the scene and ``/tf``, Plot panels of the position error (m) and the swing
    (deg) from the state topic, a Parameters panel and a Log panel of the events topic."""
    scene, state, events = scene_topic(vehicle), state_topic(vehicle), events_topic(vehicle)
    three_d = {
        "followTf": WORLD_FRAME,
        "followMode": "follow-none",
        "cameraState": {
            "distance": 7.0,
            "perspective": True,
            "phi": 60.0,
            "thetaOffset": 45.0,
            "targetOffset": [0.0, 0.0, -1.5],
            "target": [0.0, 0.0, 0.0],
            "targetOrientation": [0.0, 0.0, 0.0, 1.0],
            "fovy": 45.0,
            "near": 0.05,
            "far": 500.0,
        },
        "scene": {"transforms": {"showLabel": True, "axisSize": 0.2}},
        "topics": {scene: {"visible": True}, TF_TOPIC: {"visible": True}},
        "layers": {
            "grid": {
                "layerId": "foxglove.Grid",
                "visible": True,
                "frameId": WORLD_FRAME,
                "size": 10,
                "divisions": 10,
            }
        },
    }
    error = _plot(
        "position error (m)",
        [_series(state, f, f"{f} (m)") for f in ("e_x", "e_y", "e_z", "e_norm")],
    )
    swing = _plot(
        "swing (deg)",
        [_series(state, f, f"{f} (deg)") for f in ("gamma_x", "gamma_y", "swing")],
    )
    return {
        "configById": {
            "3D!swingfree": three_d,
            "Plot!error": error,
            "Plot!swing": swing,
            "Parameters!swingfree": {"title": "Parameters"},
            "RosOut!events": {"searchTerms": [], "minLogLevel": 1, "topicToRender": events},
        },
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": {
            "direction": "row",
            "first": "3D!swingfree",
            "second": {
                "direction": "column",
                "first": {
                    "direction": "column",
                    "first": "Plot!error",
                    "second": "Plot!swing",
                    "splitPercentage": 50,
                },
                "second": {
                    "direction": "row",
                    "first": "Parameters!swingfree",
                    "second": "RosOut!events",
                    "splitPercentage": 40,
                },
                "splitPercentage": 65,
            },
            "splitPercentage": 55,
        },
    }
