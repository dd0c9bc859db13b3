"""Reference paths ``l_y_ref(l_x)``: the symbolic form the MPC cost and the compiled env step use,
and a numeric form (value and slope) for the observation and the reset state.

The kinds and their rules are in ``worker/config/paths.py``; ``docs/scenarios.md`` draws them.
Both forms evaluate the same formula, so the error the env reports, the error the MPC minimises
and the reference the plots draw agree.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import casadi as ca

from worker.config.paths import (
    ISO_3888_1_SECTION_LENGTHS_M,
    ConstantRadiusPath,
    DoubleLaneChangePath,
    SinePath,
    WaypointsPath,
)

Path = SinePath | DoubleLaneChangePath | ConstantRadiusPath | WaypointsPath


def _clip(value: ca.SX, low: float, high: float) -> ca.SX:
    return ca.fmin(ca.fmax(value, low), high)


def _smoothstep(t: Any) -> Any:
    """Quintic 0 -> 1 on [0, 1] with zero slope and curvature at both ends."""
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t))


def _smoothstep_slope(t: float) -> float:
    return 30.0 * t * t * (1.0 - t) * (1.0 - t)


@dataclass(frozen=True)
class _LaneChangeGeometry:
    first_change_m: float  # l_x where the move to the side lane begins (end of section 1)
    first_length_m: float
    second_change_m: float  # l_x where the move back begins (end of section 3)
    second_length_m: float
    offset_m: float

    @classmethod
    def of(cls, path: DoubleLaneChangePath) -> _LaneChangeGeometry:
        entry, change, side, back, _ = ISO_3888_1_SECTION_LENGTHS_M
        first = path.start_m + entry
        return cls(first, change, first + change + side, back, path.lateral_offset_m)


@dataclass(frozen=True)
class _ArcGeometry:
    start_m: float
    radius_m: float
    arc_extent_m: float  # x extent of the arc, R sin(theta)
    arc_rise_m: float  # y gained over the arc, R (1 - cos(theta))
    exit_slope: float  # tan(theta)
    sign: float  # +1 left, -1 right

    @classmethod
    def of(cls, path: ConstantRadiusPath) -> _ArcGeometry:
        theta = math.radians(path.turn_angle_deg)
        return cls(
            path.start_m,
            path.radius_m,
            path.radius_m * math.sin(theta),
            path.radius_m * (1.0 - math.cos(theta)),
            math.tan(theta),
            1.0 if path.direction == "left" else -1.0,
        )


def reference_expression(path: Path, l_x: ca.SX) -> ca.SX:
    """``l_y_ref(l_x)`` as a CasADi expression (differentiable almost everywhere)."""
    if isinstance(path, SinePath):
        # The paper's eq. 5, written exactly as before paths had kinds (same compiled code).
        return path.amplitude_m * ca.sin(2.0 * math.pi * l_x / path.period_m)
    if isinstance(path, DoubleLaneChangePath):
        g = _LaneChangeGeometry.of(path)
        t1 = _clip((l_x - g.first_change_m) / g.first_length_m, 0.0, 1.0)
        t2 = _clip((l_x - g.second_change_m) / g.second_length_m, 0.0, 1.0)
        return g.offset_m * (_smoothstep(t1) - _smoothstep(t2))
    if isinstance(path, ConstantRadiusPath):
        a = _ArcGeometry.of(path)
        along = _clip(l_x - a.start_m, 0.0, a.arc_extent_m)
        arc = a.radius_m - ca.sqrt(a.radius_m * a.radius_m - along * along)
        beyond = ca.fmax(l_x - a.start_m - a.arc_extent_m, 0.0)
        return a.sign * (arc + a.exit_slope * beyond)
    xs = [point[0] for point in path.points]
    ys = [point[1] for point in path.points]
    # CasADi's linear interpolant: straight between points, extrapolated along the end
    # segments, and at a point the slope of the segment that starts there (as ReferencePath).
    table = ca.interpolant("empc_waypoints", "linear", [xs], ys)
    return table(l_x)


class ReferencePath:
    """Numeric ``value(l_x)`` and ``slope(l_x)`` (dy/dx) of a path, in plain floats."""

    def __init__(self, path: Path) -> None:
        self.path = path
        if isinstance(path, DoubleLaneChangePath):
            self._lane = _LaneChangeGeometry.of(path)
        elif isinstance(path, ConstantRadiusPath):
            self._arc = _ArcGeometry.of(path)
        elif isinstance(path, WaypointsPath):
            self._xs = [point[0] for point in path.points]
            self._ys = [point[1] for point in path.points]
            self._slopes = [
                (self._ys[i + 1] - self._ys[i]) / (self._xs[i + 1] - self._xs[i])
                for i in range(len(self._xs) - 1)
            ]

    def value(self, l_x: float) -> float:
        path = self.path
        if isinstance(path, SinePath):
            return path.amplitude_m * math.sin(2.0 * math.pi * l_x / path.period_m)
        if isinstance(path, DoubleLaneChangePath):
            g = self._lane
            t1 = min(max((l_x - g.first_change_m) / g.first_length_m, 0.0), 1.0)
            t2 = min(max((l_x - g.second_change_m) / g.second_length_m, 0.0), 1.0)
            return g.offset_m * (_smoothstep(t1) - _smoothstep(t2))
        if isinstance(path, ConstantRadiusPath):
            a = self._arc
            along = min(max(l_x - a.start_m, 0.0), a.arc_extent_m)
            arc = a.radius_m - math.sqrt(a.radius_m * a.radius_m - along * along)
            beyond = max(l_x - a.start_m - a.arc_extent_m, 0.0)
            return a.sign * (arc + a.exit_slope * beyond)
        index = self._segment(l_x)
        return self._ys[index] + (l_x - self._xs[index]) * self._slopes[index]

    def slope(self, l_x: float) -> float:
        path = self.path
        if isinstance(path, SinePath):
            wavenumber = 2.0 * math.pi / path.period_m
            return path.amplitude_m * wavenumber * math.cos(wavenumber * l_x)
        if isinstance(path, DoubleLaneChangePath):
            g = self._lane
            slope = 0.0
            for begin, length, sign in (
                (g.first_change_m, g.first_length_m, 1.0),
                (g.second_change_m, g.second_length_m, -1.0),
            ):
                t = (l_x - begin) / length
                if 0.0 < t < 1.0:
                    slope += sign * _smoothstep_slope(t) / length
            return g.offset_m * slope
        if isinstance(path, ConstantRadiusPath):
            a = self._arc
            along = l_x - a.start_m
            if along <= 0.0:
                return 0.0
            if along >= a.arc_extent_m:
                return a.sign * a.exit_slope
            return a.sign * along / math.sqrt(a.radius_m * a.radius_m - along * along)
        return self._slopes[self._segment(l_x)]

    def heading(self, l_x: float) -> float:
        """Direction of the path's tangent (rad from the x axis)."""
        return math.atan(self.slope(l_x))

    def _segment(self, l_x: float) -> int:
        index = bisect.bisect_right(self._xs, l_x) - 1
        return min(max(index, 0), len(self._xs) - 2)
