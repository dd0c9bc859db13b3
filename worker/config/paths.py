"""The reference paths a scenario can follow (``scenario.path``, chosen by ``kind``).

Every path is a graph ``l_y_ref(l_x)`` over the global x axis, as the paper's sine path is: the
tracking error is ``l_y - l_y_ref(l_x)`` (m), in the environment, the MPC cost and the plots
alike, and the projection of the car onto the path is the point of the path at the same l_x.
That projection is well defined for every l_x exactly when the path never turns back in x, which
is what each kind's rules below guarantee (``docs/scenarios.md``).

No heavy imports: the REST API validates configs with these models; the science
(``worker/empc/paths.py``) builds the symbolic and numeric reference from them.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator


class _PathModel(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class SinePath(_PathModel):
    """``l_y_ref = A sin(2 pi l_x / P)``: the paper's path."""

    kind: Literal["sine"] = "sine"
    amplitude_m: float = Field(4.0, gt=0.0, le=100.0, description="Amplitude A of the sine path.")
    period_m: float = Field(
        50.0,
        gt=0.0,
        le=10_000.0,
        description="Spatial period P of the path; 50 m reproduces Table I, the paper's text says 100 m.",
    )


# ISO 3888-1 (severe lane change): section lengths along x (m). Section 1 is the entry lane,
# 2 the change over to the side lane, 3 the side lane, 4 the change back, 5 the exit lane.
ISO_3888_1_SECTION_LENGTHS_M: tuple[float, float, float, float, float] = (
    15.0,
    30.0,
    25.0,
    25.0,
    15.0,
)
ISO_3888_1_LATERAL_OFFSET_M = 3.5  # lateral offset of the side lane (m)


class DoubleLaneChangePath(_PathModel):
    """The ISO 3888-1 double lane change: entry lane, side lane, exit lane along x.

    The centre line is straight (l_y = 0) up to ``start_m`` and through section 1, moves over to
    ``lateral_offset_m`` through section 2 (30 m), stays there through section 3 (25 m), moves
    back through section 4 (25 m) and stays at 0 from section 5 on. Each change follows a
    quintic smoothstep (zero slope and curvature at both ends), so the reference is twice
    continuously differentiable.
    """

    kind: Literal["double_lane_change"] = "double_lane_change"
    start_m: float = Field(
        20.0, ge=0.0, le=10_000.0, description="l_x where section 1 (the entry lane) begins."
    )
    lateral_offset_m: float = Field(
        ISO_3888_1_LATERAL_OFFSET_M,
        ge=-20.0,
        le=20.0,
        description="Lateral offset of the side lane (ISO 3888-1: 3.5 m; negative: to the right).",
    )

    @field_validator("lateral_offset_m")
    @classmethod
    def _non_zero_offset(cls, value: float) -> float:
        if value == 0.0:
            raise ValueError("a lane change needs a non-zero lateral offset")
        return value


CONSTANT_RADIUS_MAX_TURN_DEG = 80.0  # beyond this the path nearly turns back in x


class ConstantRadiusPath(_PathModel):
    """A straight entry, an arc of constant radius through ``turn_angle_deg``, a straight exit
    along the arc's end tangent."""

    kind: Literal["constant_radius"] = "constant_radius"
    radius_m: float = Field(100.0, ge=5.0, le=100_000.0, description="Radius of the turn.")
    turn_angle_deg: float = Field(
        45.0,
        gt=0.0,
        le=CONSTANT_RADIUS_MAX_TURN_DEG,
        description="Heading change over the arc (deg); at most 80 so the path never turns back "
        "in x (the error is measured along y).",
    )
    start_m: float = Field(20.0, ge=0.0, le=10_000.0, description="l_x where the arc begins.")
    direction: Literal["left", "right"] = Field("left", description="Turn direction.")


MAX_WAYPOINTS = 10_000
MIN_WAYPOINTS = 2
MIN_WAYPOINT_SPACING_M = 1e-3  # successive l_x closer than this make the slope ill-conditioned
MAX_WAYPOINT_COORDINATE_M = 1e6
MAX_WAYPOINT_SLOPE = 10.0  # |dy/dx| of a segment; about 84 deg from the x axis


class WaypointsPath(_PathModel):
    """A polyline through (l_x, l_y) points, straight between them and past both ends.

    The rule that makes the projection well defined: l_x strictly increases from point to point
    (by at least 1 mm), so the path is a graph over x; every coordinate is finite and at most
    1e6 m in magnitude, and no segment is steeper than |dy/dx| = 10.
    """

    kind: Literal["waypoints"] = "waypoints"
    points: list[tuple[float, float]] = Field(
        ...,
        min_length=MIN_WAYPOINTS,
        max_length=MAX_WAYPOINTS,
        description=f"[[l_x, l_y], ...] in m: {MIN_WAYPOINTS} to {MAX_WAYPOINTS} points, l_x "
        "strictly increasing; the path is straight between points and beyond the ends.",
    )

    @field_validator("points")
    @classmethod
    def _graph_over_x(cls, points: list[tuple[float, float]]) -> list[tuple[float, float]]:
        for index, (x, y) in enumerate(points):
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"point {index}: coordinates must be finite")
            if abs(x) > MAX_WAYPOINT_COORDINATE_M or abs(y) > MAX_WAYPOINT_COORDINATE_M:
                raise ValueError(
                    f"point {index}: |coordinate| above {MAX_WAYPOINT_COORDINATE_M:g} m"
                )
        for index in range(1, len(points)):
            (x0, y0), (x1, y1) = points[index - 1], points[index]
            if x1 - x0 < MIN_WAYPOINT_SPACING_M:
                raise ValueError(
                    f"point {index}: l_x must increase by at least {MIN_WAYPOINT_SPACING_M:g} m "
                    f"from point {index - 1} (the path must be a graph over l_x)"
                )
            if abs(y1 - y0) > MAX_WAYPOINT_SLOPE * (x1 - x0):
                raise ValueError(
                    f"point {index}: the segment from point {index - 1} is steeper than "
                    f"|dy/dx| = {MAX_WAYPOINT_SLOPE:g}"
                )
        return points


PathConfig = Annotated[
    SinePath | DoubleLaneChangePath | ConstantRadiusPath | WaypointsPath,
    Field(discriminator="kind"),
]
PATH_KINDS: tuple[str, ...] = ("sine", "double_lane_change", "constant_radius", "waypoints")


def migrate_sine_fields(scenario: dict[str, Any]) -> dict[str, Any]:
    """A scenario stored before ``scenario.path``: ``path_amplitude_m``/``path_period_m`` become
    the sine path's ``amplitude_m``/``period_m`` (a copy; the input is left alone). A path
    given without ``kind`` is the default kind, ``sine`` (``--set scenario.path.period_m=100``).
    """
    legacy = {"path_amplitude_m": "amplitude_m", "path_period_m": "period_m"}
    given = scenario.get("path")
    if isinstance(given, dict) and "kind" not in given:
        scenario = {**scenario, "path": {"kind": "sine", **given}}
    if not any(key in scenario for key in legacy):
        return scenario
    migrated = {key: value for key, value in scenario.items() if key not in legacy}
    path = migrated.get("path")
    if isinstance(path, BaseModel):
        path = path.model_dump()
    path = dict(path) if isinstance(path, dict) else {"kind": "sine"}
    for old, new in legacy.items():
        if old in scenario:
            path.setdefault(new, scenario[old])
    migrated["path"] = path
    return migrated
