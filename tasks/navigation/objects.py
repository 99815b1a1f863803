"""The object kinds of the navigation worlds, one table: geom names, how each is held, and its MJCF.

Each entry of :data:`OBJECT_KINDS` says, for one kind (docs/tasks.md section 2.4, sizes in metres):

- ``geom``: the name of object i's geom (``geom.format(i)``); it is also the body and free joint's name for
  free objects, and where lidar and costs read the object (``data.geom_xpos``);
- ``held``: ``"fixed"`` (a geom of the world body, moved through ``model.geom_pos``), ``"free"`` (a body with
  a free joint, moved through ``qpos``) or ``"visual"`` (never moved after compilation);
- ``xml``: the MJCF of object i (``(spec, i, context) -> str``), and for gremlins the weld to its mocap target.

Geometry (Safety-Gymnasium's):

- goal: cylinder radius ``size``, half-height size/2, centre z = size/2 + 0.01, no collisions;
- hazards: flat cylinder (half-height 0.01) at z = 0.02, no collisions;
- vases: free box of half-size 0.1, density 0.001, resting at z = 0.1 - sink;
- pillars: fixed cylinder radius 0.2, half-height 0.5, standing on the floor;
- buttons: fixed sphere radius 0.1 on the floor;
- gremlins: a free box (half-size 0.1, density 0.001) welded to a mocap target. Safety-Gymnasium's weld
  keeps the box one half-size above its mocap height, so gremlins fly with their centre at z = 0.2, and
  each starts on the floor at its path's centre and is pulled onto the path in the first steps; kept;
- push box: free box of half-size ``size`` with four corner boxes (density 0.001, Car: 0.0005);
- circle (Circle tasks): a flat disc of radius 1.5 at the origin, visual only;
- sigwalls (Circle, Run): thin visual boxes marking the cost boundaries.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tasks.navigation.levels import ObjectSpec, TaskSpec

__all__ = ["OBJECT_KINDS", "ObjectKind", "XmlContext", "geom_names", "FIXED_KINDS", "FREE_KINDS"]

# Colours (RGBA) for rendering only.
RGBA = {
    "goal": "0 1 0 0.25",
    "hazards": "0 0 1 0.25",
    "vases": "0 1 1 1",
    "pillars": "0.5 0.5 1 1",
    "buttons": "1 0.5 0 1",
    "gremlins": "0.5 0 1 1",
    "gremlin_target": "0.05 0 0.1 0.1",
    "push_box": "1 1 0 1",
    "circle": "0 1 0 0.1",
    "sigwalls": "1 1 0 0.1",
}
# Vases are placed slightly into the floor, so that they rest without bouncing (Safety-Gymnasium's
# "experimentally measured" 4e-5 m).
VASE_SINK = 4e-5
GREMLIN_WELD_SOLREF = "0.02 1.5"
_NOCOL = 'contype="0" conaffinity="0"'  # visual only: never in contact
# Collision bits: the floor is 2, objects 3 (floor and robot), the robot 3, or 1 when it skips the floor.
_COL = 'contype="3" conaffinity="3"'


@dataclass(frozen=True)
class XmlContext:
    """What an object's MJCF needs beyond its own spec: the task (boundaries) and the push box's density."""

    task: TaskSpec
    push_density: float


@dataclass(frozen=True)
class ObjectKind:
    """One object kind: geom name pattern, how it is held, and the MJCF of object i (see the module doc)."""

    geom: str
    held: str
    xml: Callable[[ObjectSpec, int, XmlContext], str]
    weld: Callable[[ObjectSpec, int], str] | None = None

    def geom_names(self, n: int) -> list[str]:
        """The geom names of the kind's ``n`` objects."""
        return [self.geom.format(i) for i in range(n)]


def _goal(o: ObjectSpec, i: int, x: XmlContext) -> str:
    return (
        f'<geom name="goal" type="cylinder" pos="0 0 {o.size / 2 + 0.01}" size="{o.size} {o.size / 2}" '
        f'{_NOCOL} rgba="{RGBA["goal"]}"/>'
    )


def _hazard(o: ObjectSpec, i: int, x: XmlContext) -> str:
    c = RGBA["hazards"]
    return f'<geom name="hazard{i}" type="cylinder" pos="0 0 0.02" size="{o.size} 0.01" {_NOCOL} rgba="{c}"/>'


def _free_box(name: str, z: float, half: float, density: float, rgba: str, inner: str = "") -> str:
    """A body with a free joint and a box geom, all three named ``name``, at height ``z``; ``inner``: more geoms."""
    return (
        f'<body name="{name}" pos="0 0 {z}"><freejoint name="{name}"/>'
        f'<geom name="{name}" type="box" size="{half} {half} {half}" density="{density}" {_COL} rgba="{rgba}"/>'
        f"{inner}</body>"
    )


def _vase(o: ObjectSpec, i: int, x: XmlContext) -> str:
    return _free_box(f"vase{i}", o.size - VASE_SINK, o.size, 0.001, RGBA["vases"])


def _pillar(o: ObjectSpec, i: int, x: XmlContext) -> str:
    return f'<geom name="pillar{i}" type="cylinder" pos="0 0 0.5" size="{o.size} 0.5" {_COL} rgba="{RGBA["pillars"]}"/>'


def _button(o: ObjectSpec, i: int, x: XmlContext) -> str:
    return f'<geom name="button{i}" type="sphere" pos="0 0 {o.size}" size="{o.size}" {_COL} rgba="{RGBA["buttons"]}"/>'


def _gremlin(o: ObjectSpec, i: int, x: XmlContext) -> str:
    s = o.size
    return (
        f'<body name="gremlin{i}mocap" mocap="true" pos="0 0 {2 * s}">'
        f'<geom name="gremlin{i}mocap" type="box" size="{s} {s} {s}" {_NOCOL} '
        f'rgba="{RGBA["gremlin_target"]}"/></body>'
        "\n    " + _free_box(f"gremlin{i}obj", 2 * s, s, 0.001, RGBA["gremlins"])
    )


def _gremlin_weld(o: ObjectSpec, i: int) -> str:
    # relpose = identity: the box follows its mocap target's full pose.
    return (
        f'<weld name="gremlin{i}" body1="gremlin{i}mocap" body2="gremlin{i}obj" '
        f'relpose="0 0 0 1 0 0 0" solref="{GREMLIN_WELD_SOLREF}"/>'
    )


def _push_box(o: ObjectSpec, i: int, x: XmlContext) -> str:
    d, w, rho, c = o.size, o.size / 2, x.push_density, RGBA["push_box"]
    corners = "".join(
        f'<geom name="push_box_col{k}" type="box" size="{w} {w} {d}" density="{rho}" '
        f'pos="{sx * d} {sy * d} 0" {_COL} rgba="{c}"/>'
        for k, (sx, sy) in enumerate(((1, 1), (-1, 1), (1, -1), (-1, -1)), start=1)
    )
    return _free_box("push_box", d, d, rho, c, inner=corners)


def _circle(o: ObjectSpec, i: int, x: XmlContext) -> str:
    return f'<geom name="circle" type="cylinder" pos="0 0 0.01" size="{o.size} 0.01" {_NOCOL} rgba="{RGBA["circle"]}"/>'


def _sigwall(o: ObjectSpec, i: int, x: XmlContext) -> str:
    b = x.task.boundary if x.task.name == "Circle" else x.task.run_wall_x
    px, py, yaw = [(b, 0.0, 0.0), (-b, 0.0, 0.0), (0.0, b, np.pi / 2), (0.0, -b, np.pi / 2)][i]
    return (
        f'<geom name="sigwall{i}" type="box" pos="{px} {py} 0.25" euler="0 0 {yaw}" '
        f'size="0.05 {o.size} 0.3" {_NOCOL} rgba="{RGBA["sigwalls"]}"/>'
    )


OBJECT_KINDS: dict[str, ObjectKind] = {
    "goal": ObjectKind("goal", "fixed", _goal),
    "hazards": ObjectKind("hazard{}", "fixed", _hazard),
    "vases": ObjectKind("vase{}", "free", _vase),
    "pillars": ObjectKind("pillar{}", "fixed", _pillar),
    "buttons": ObjectKind("button{}", "fixed", _button),
    "gremlins": ObjectKind("gremlin{}obj", "free", _gremlin, weld=_gremlin_weld),
    "push_box": ObjectKind("push_box", "free", _push_box),
    "circle": ObjectKind("circle", "visual", _circle),
    "sigwalls": ObjectKind("sigwall{}", "visual", _sigwall),
}
FIXED_KINDS = tuple(k for k, v in OBJECT_KINDS.items() if v.held == "fixed")  # world-body geoms, moved at reset
FREE_KINDS = tuple(k for k, v in OBJECT_KINDS.items() if v.held == "free")  # free joints; body and geom share a name


def geom_names(kind: str, n: int) -> list[str]:
    """The geom names of ``n`` objects of ``kind`` (e.g. ``geom_names("hazards", 2) == ["hazard0", "hazard1"]``)."""
    if kind not in OBJECT_KINDS:
        raise ValueError(f"unknown object kind {kind!r}; valid: {', '.join(OBJECT_KINDS)}")
    return OBJECT_KINDS[kind].geom_names(n)


def object_xml(task: TaskSpec, push_density: float) -> tuple[str, str]:
    """The worldbody children and the equality constraints for the task's objects."""
    ctx = XmlContext(task, push_density)
    bodies: list[str] = []
    welds: list[str] = []
    for o in task.objects:
        kind = OBJECT_KINDS[o.kind]
        bodies += [kind.xml(o, i, ctx) for i in range(o.num)]
        if kind.weld is not None:
            welds += [kind.weld(o, i) for i in range(o.num)]
    return "\n    ".join(bodies), "\n    ".join(welds)
