"""The shipped Foxglove layout, ``config/foxglove/robosalmon.json`` (tools/generate_config.py
writes it; a test checks the file and that every topic it names is one the graph or the bridge
has).

Panels: the 3D view (the scene, following the fish), heading against its reference (ENU, rad),
cross-track error, the tail joint angles, servo setpoint against measured (the plant's
tail/state in simulation), and the diagnostics. The classic layout format (``configById``, a
``layout`` tree and ``userNodes``), which Foxglove imports and Lichtblick and the older Foxglove
Studio open. Angles stay in radians and the heading comes from a user script: those viewers
know no message-path functions such as ``@rpy`` or ``@degrees``.
"""

import json
from typing import Any

from robosalmon_ros.interface import topics
from robosalmon_ros.live.scene import frame

NAMESPACE = '/robosalmon'
HEADING_SCRIPT_OUTPUT = '/studio_script/robosalmon_heading'
# a user script (TypeScript, run by the viewer): the heading (ENU yaw, rad) of odom
HEADING_SCRIPT = """\
import { Input } from "./types";

export const inputs = ["%(odom)s"];
export const output = "%(output)s";

type Out = { yaw_rad: number };

export default function script(event: Input<"%(odom)s">): Out {
  const q = event.message.pose.pose.orientation;
  const yaw = Math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z));
  return { yaw_rad: yaw };
}
"""


def _topic(entry: Any) -> str:
    return topics.qualified(NAMESPACE, entry.name)


def _series(path: str, label: str) -> dict[str, Any]:
    return {'value': path, 'enabled': True, 'timestampMethod': 'receiveTime', 'label': label}


def _plot(title: str, series: list[dict[str, Any]]) -> dict[str, Any]:
    return {'paths': series, 'showLegend': True, 'legendDisplay': 'floating',
            'showXAxisLabels': True, 'showYAxisLabels': True, 'isSynced': True,
            'xAxisVal': 'timestamp', 'followingViewWidth': 60, 'foxglovePanelTitle': title}


def layout() -> dict[str, Any]:
    """The layout document."""
    odom, ref = _topic(topics.ODOM), _topic(topics.HEADING_REFERENCE)
    status, state = _topic(topics.GUIDANCE_STATUS), _topic(topics.TAIL_STATE)
    measured = _topic(topics.SERVO_MEASURED)
    config = {
        '3D!scene': {
            'cameraState': {'distance': 6.0, 'perspective': True, 'phi': 50.0, 'thetaOffset': 0.0,
                            'targetOffset': [0, 0, 0], 'target': [0, 0, 0],
                            'targetOrientation': [0, 0, 0, 1], 'fovy': 45, 'near': 0.01,
                            'far': 5000},
            'followMode': 'follow-position',
            'followTf': frame(NAMESPACE, 'base_link'),
            'scene': {'enableStats': False,
                      'transforms': {'showLabel': False, 'axisScale': 0.3}},
            'transforms': {},
            'topics': {_topic(topics.SCENE): {'visible': True},
                       _topic(topics.TRANSFORMS): {'visible': True},
                       _topic(topics.MARKERS): {'visible': False}},
            'layers': {'grid': {'visible': True, 'layerId': 'foxglove.Grid', 'size': 20,
                                'divisions': 20, 'frameId': 'map'}},
            'publish': {'type': 'point', 'poseTopic': '/move_base_simple/goal',
                        'pointTopic': '/clicked_point', 'poseEstimateTopic': '/initialpose'},
            'foxglovePanelTitle': 'RoboSalmon',
        },
        'Plot!heading': _plot('heading (ENU, rad)', [
            _series(f'{ref}.yaw_rad', 'reference'),
            _series(f'{HEADING_SCRIPT_OUTPUT}.yaw_rad', 'heading')]),
        'Plot!crosstrack': _plot('cross-track (m)', [
            _series(f'{status}.cross_track_m', 'cross-track')]),
        'Plot!joints': _plot('tail joints (rad)', [
            _series(f'{state}.joint_angles_rad[{i}]', f'joint {i + 1}') for i in (0, 4, 9)]),
        'Plot!servo': _plot('servo (rad)', [
            _series(f'{state}.servo_setpoint_rad', 'setpoint'),
            _series(f'{state}.servo_angle_rad', 'simulated'),
            _series(f'{measured}.position[0]', 'measured (HIL, vehicle)')]),
        'DiagnosticSummary!diag': {'minLevel': 0, 'pinnedIds': [], 'hardwareIdFilter': '',
                                   'topicToRender': topics.DIAGNOSTICS.name,
                                   'sortByLevel': True},
    }
    tree = {
        'direction': 'row', 'splitPercentage': 55,
        'first': '3D!scene',
        'second': {
            'direction': 'column', 'splitPercentage': 75,
            'first': {'direction': 'column', 'splitPercentage': 50,
                      'first': {'direction': 'row', 'first': 'Plot!heading',
                                'second': 'Plot!crosstrack'},
                      'second': {'direction': 'row', 'first': 'Plot!joints',
                                 'second': 'Plot!servo'}},
            'second': 'DiagnosticSummary!diag',
        },
    }
    script = HEADING_SCRIPT % {'odom': odom, 'output': HEADING_SCRIPT_OUTPUT}
    return {'configById': config, 'globalVariables': {},
            'userNodes': {'robosalmon-heading': {'name': 'robosalmon heading',
                                                 'sourceCode': script}},
            'playbackConfig': {'speed': 1.0}, 'layout': tree}


def layout_json() -> str:
    return json.dumps(layout(), indent=2) + '\n'


def layout_topics() -> set[str]:
    """The topics the layout's panels read (the part of each path before the first '.'), and
    its user script's inputs; not the script's own output."""
    doc = layout()
    found: set[str] = {f'{NAMESPACE}/odom'} if doc['userNodes'] else set()
    for panel in doc['configById'].values():
        for series in panel.get('paths', []):
            found.add(series['value'].split('.', 1)[0])
        found.update(panel.get('topics', {}))
        if 'topicToRender' in panel:
            found.add(panel['topicToRender'])
    return found - {HEADING_SCRIPT_OUTPUT}
