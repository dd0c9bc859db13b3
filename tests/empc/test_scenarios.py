"""Scenarios beyond the paper's: path kinds, vehicle presets, plant mismatch, measurement noise."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest
from pydantic import ValidationError

from worker.config import RunConfig, ScenarioConfig, validation_error_location
from worker.config.methods import method_label
from worker.config.paths import (
    MAX_WAYPOINTS,
    ConstantRadiusPath,
    DoubleLaneChangePath,
    SinePath,
    WaypointsPath,
)
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.evaluation import run_episode
from worker.empc.paths import ReferencePath, reference_expression
from worker.empc.triggers import ThresholdTrigger
from worker.empc.vehicle import (
    MPC_MODEL_PARAMETERS,
    PLANT_PARAMETERS,
    VEHICLE_PRESETS,
    model_parameters,
    plant_parameters,
)
from worker.runner.training import baseline_policy

ROOT = Path(__file__).resolve().parents[2]

WAYPOINTS = [[float(x), float(2.0 * math.sin(x / 30.0))] for x in np.linspace(0.0, 300.0, 61)]
PATHS: dict[str, Any] = {
    "sine": SinePath(),
    "double_lane_change": DoubleLaneChangePath(),
    "double_lane_change_right": DoubleLaneChangePath(start_m=5.0, lateral_offset_m=-2.0),
    "constant_radius": ConstantRadiusPath(),
    "constant_radius_right": ConstantRadiusPath(
        radius_m=40.0, turn_angle_deg=70.0, direction="right"
    ),
    "waypoints": WaypointsPath.model_validate({"points": WAYPOINTS}),
}


def _symbolic(path: Any) -> ca.Function:
    l_x = ca.SX.sym("l_x")
    y = reference_expression(path, l_x)
    return ca.Function("reference", [l_x], [y, ca.jacobian(y, l_x)])


@pytest.mark.parametrize("name", sorted(PATHS))
def test_numeric_reference_equals_the_symbolic_one(name: str) -> None:
    """The env's observation and reset use the numeric form, the MPC and the compiled env step
    the symbolic one: the same values and slopes, also past both ends of the path."""
    path = PATHS[name]
    numeric, symbolic = ReferencePath(path), _symbolic(path)
    points = np.concatenate([np.linspace(-30.0, 330.0, 721), np.array([w[0] for w in WAYPOINTS])])
    for l_x in points:
        value, slope = (float(v) for v in symbolic(l_x))
        assert numeric.value(float(l_x)) == pytest.approx(value, abs=1e-12), l_x
        assert numeric.slope(float(l_x)) == pytest.approx(slope, abs=1e-9), l_x


def test_double_lane_change_follows_the_iso_sections() -> None:
    path = DoubleLaneChangePath(start_m=20.0)  # sections: 15, 30, 25, 25, 15 m from l_x = 20
    reference = ReferencePath(path)
    assert [reference.value(x) for x in (0.0, 20.0, 35.0)] == [0.0, 0.0, 0.0]
    for x in (65.0, 77.5, 90.0):  # section 3, the side lane
        assert reference.value(x) == pytest.approx(3.5, abs=1e-12)
    assert reference.value(50.0) == pytest.approx(1.75, abs=1e-12)  # halfway through the change
    for x in (115.0, 130.0, 500.0):  # back in the lane
        assert reference.value(x) == pytest.approx(0.0, abs=1e-12)
    # The quintic's steepest slope is 15/8 of the mean: 3.5 m over the 25 m change back.
    steepest = max(abs(reference.slope(x)) for x in np.linspace(0, 200, 2001))
    assert steepest == pytest.approx(3.5 / 25.0 * 15.0 / 8.0, rel=1e-6)


def test_constant_radius_turn_has_its_radius_and_exit_heading() -> None:
    path = ConstantRadiusPath(radius_m=50.0, turn_angle_deg=60.0, start_m=10.0)
    reference = ReferencePath(path)
    assert reference.value(10.0) == 0.0 and reference.slope(5.0) == 0.0
    # On the arc: the centre is at (10, 50), every point 50 m from it.
    for along in (5.0, 20.0, 40.0):
        y = reference.value(10.0 + along)
        assert math.hypot(along, y - 50.0) == pytest.approx(50.0, rel=1e-12)
    end = 10.0 + 50.0 * math.sin(math.radians(60.0))
    assert math.degrees(reference.heading(end + 30.0)) == pytest.approx(60.0, abs=1e-9)
    right = ReferencePath(path.model_copy(update={"direction": "right"}))
    assert right.value(end + 30.0) == pytest.approx(-reference.value(end + 30.0))


def test_waypoints_are_straight_between_points_and_past_the_ends() -> None:
    reference = ReferencePath(WaypointsPath.model_validate({"points": [[0, 0], [10, 5], [20, 5]]}))
    assert reference.value(5.0) == 2.5 and reference.value(15.0) == 5.0
    assert reference.value(-10.0) == -5.0 and reference.value(40.0) == 5.0
    assert reference.slope(10.0) == 0.0  # at a point: the segment that starts there


def _scenario_error(scenario: dict[str, Any]) -> tuple[str, str]:
    with pytest.raises(ValidationError) as caught:
        RunConfig.model_validate({"algorithm": "always", "scenario": scenario})
    return validation_error_location(caught.value)


def test_waypoints_are_validated_with_their_location() -> None:
    too_many = [[float(i), 0.0] for i in range(MAX_WAYPOINTS + 1)]
    where, message = _scenario_error({"path": {"kind": "waypoints", "points": too_many}})
    assert where == "scenario.path.waypoints.points" and "10000" in message
    ok = [[float(i), 0.0] for i in range(MAX_WAYPOINTS)]
    assert RunConfig.model_validate(
        {"algorithm": "always", "scenario": {"path": {"kind": "waypoints", "points": ok}}}
    )
    where, message = _scenario_error({"path": {"kind": "waypoints", "points": [[0, 0], [0, 1]]}})
    assert where == "scenario.path.waypoints.points" and "point 1" in message
    where, message = _scenario_error(
        {"path": {"kind": "waypoints", "points": [[0, 0], [1, 0], [1.5, 30]]}}
    )
    assert "point 2" in message and "steeper" in message
    where, _ = _scenario_error({"path": {"kind": "waypoints", "points": [[0, 0]]}})
    assert where == "scenario.path.waypoints.points"
    where, _ = _scenario_error({"path": {"kind": "waypoints", "points": [[0, 0], [1e7, 0]]}})
    assert where == "scenario.path.waypoints.points"
    where, _ = _scenario_error({"path": {"kind": "spiral"}})
    assert where == "scenario.path"
    where, _ = _scenario_error({"path": {"kind": "double_lane_change", "amplitude_m": 4}})
    assert where == "scenario.path.double_lane_change.amplitude_m"
    where, _ = _scenario_error({"path": {"kind": "constant_radius", "turn_angle_deg": 85}})
    assert where == "scenario.path.constant_radius.turn_angle_deg"


def test_stored_scenarios_with_the_sine_fields_keep_loading() -> None:
    stored: dict[str, Any] = {
        "algorithm": "periodic",
        "hyperparameters": {"period_steps": 3},
        "scenario": {"path_amplitude_m": 3.0, "path_period_m": 100.0, "dt_s": 0.2},
    }
    config = RunConfig.model_validate(stored)
    assert config.scenario.path == SinePath(amplitude_m=3.0, period_m=100.0)
    dumped = config.model_dump(mode="json")
    assert "path_period_m" not in dumped["scenario"]
    assert RunConfig.model_validate(dumped) == config
    assert stored["scenario"]["path_period_m"] == 100.0  # the input is left alone
    # The method label (and so every planned run name) is the same before and after.
    assert method_label("periodic", stored) == method_label("periodic", dumped) == "periodic[k3]"
    # A path without a kind is a sine path; a legacy field beside another kind is refused.
    partial = RunConfig.model_validate(
        {"algorithm": "always", "scenario": {"path": {"period_m": 100}}}
    )
    assert partial.scenario.path == SinePath(period_m=100.0)
    where, _ = _scenario_error({"path_period_m": 100.0, "path": {"kind": "constant_radius"}})
    assert where == "scenario.path.constant_radius.period_m"


def test_method_labels_name_the_scenario_departures() -> None:
    config = RunConfig.model_validate(
        {
            "algorithm": "always",
            "scenario": {
                "path": {"kind": "double_lane_change"},
                "vehicle": "heavy",
                "plant_mismatch": "none",
                "measurement_noise_std": [0, 0.1, 0.05, 0.01, 0.005, 0.005],
            },
        }
    )
    assert (
        method_label("always", config.model_dump(mode="json"))
        == "always[path=double_lane_change,vehicle=heavy,plant=none,meas-noise]"
    )
    assert method_label("always", RunConfig(algorithm="always").model_dump(mode="json")) == "always"


def test_vehicle_presets_match_the_config_choices() -> None:
    properties: dict[str, Any] = ScenarioConfig.model_json_schema()["properties"]
    choices = properties["vehicle"]["enum"]
    assert sorted(choices) == sorted(VEHICLE_PRESETS)
    mismatches = properties["plant_mismatch"]["enum"]
    for vehicle in choices:
        for mismatch in mismatches:
            assert plant_parameters(vehicle, mismatch).mass > 0
    # The defaults are the paper's two sets.
    assert model_parameters("paper") == MPC_MODEL_PARAMETERS
    assert plant_parameters("paper", "paper") == PLANT_PARAMETERS
    assert plant_parameters("heavy", "none") == VEHICLE_PRESETS["heavy"]
    wet = plant_parameters("paper", "low_friction")
    assert wet.road_friction == pytest.approx(0.6) and wet.mass == PLANT_PARAMETERS.mass


def _always_episode(scenario: dict[str, Any], **config: Any) -> Any:
    run = RunConfig.model_validate({"algorithm": "always", "scenario": scenario, **config})
    env = EventTriggeredMPCEnv(run, record_solve_time=False)
    return env, run_episode(baseline_policy(run), env, seed=0)


def test_always_triggering_follows_a_double_lane_change() -> None:
    _, episode = _always_episode({"path": {"kind": "double_lane_change"}})
    trace = episode.trace
    assert not episode.terminated and episode.length == 100
    reference = ReferencePath(DoubleLaneChangePath())
    expected = [reference.value(x) for x in trace["l_x"]]
    assert np.allclose(trace["l_y_ref"], expected, atol=1e-9)
    assert max(trace["l_y_ref"]) == pytest.approx(3.5, abs=1e-3)  # it reaches the side lane
    assert np.allclose(trace["tracking_error"], trace["l_y"] - trace["l_y_ref"], atol=1e-9)
    side_lane = (trace["l_x"] > 75.0) & (trace["l_x"] < 90.0)
    assert side_lane.any() and np.all(np.abs(trace["tracking_error"][side_lane]) < 0.5)
    assert math.isfinite(episode.E_mpc) and episode.E_mpc < 1.0


@pytest.mark.parametrize("kind", ["constant_radius", "waypoints"])
def test_features_stay_bounded_on_other_paths(kind: str) -> None:
    path: dict[str, Any] = {"kind": kind}
    if kind == "waypoints":
        path["points"] = WAYPOINTS
    run = RunConfig.model_validate(
        {"algorithm": "always", "scenario": {"path": path}, "observation": {"kind": "features"}}
    )
    env = EventTriggeredMPCEnv(run, record_solve_time=False)
    observation, _ = env.reset(seed=0)
    observations = [observation]
    done = False
    while not done:
        observation, _, terminated, truncated, _ = env.step(1)
        observations.append(observation)
        done = terminated or truncated
    stacked = np.array(observations)
    assert not terminated
    assert np.all(np.isfinite(stacked)) and np.all(np.abs(stacked) <= 10.0)
    heading = np.arctan2(stacked[:, 0], stacked[:, 1])  # sin and cos of the tangent direction
    assert np.all(np.abs(heading) < math.pi / 2)


def test_the_vehicle_preset_reaches_the_mpc_and_the_plant() -> None:
    _, paper = _always_episode({})
    env, heavy = _always_episode({"vehicle": "heavy"})
    assert env.nmpc is not None
    assert not np.allclose(paper.trace["l_y"], heavy.trace["l_y"])
    _, exact = _always_episode({"plant_mismatch": "none"})
    assert exact.E_mpc != paper.E_mpc


NOISE = [0.0, 0.05, 0.05, 0.01, 0.005, 0.005]


def test_measurement_noise_reaches_what_the_controller_sees_only() -> None:
    env = EventTriggeredMPCEnv(
        RunConfig.model_validate(
            {"algorithm": "always", "scenario": {"measurement_noise_std": NOISE}}
        ),
        record_solve_time=False,
    )
    observation, info = env.reset(seed=3)
    for _ in range(20):
        observation, _, _, _, info = env.step(1)
    true_state = np.array([info["l_x"], info["l_y"]])
    measured = np.asarray(info["x_hat"])
    assert measured[2] != true_state[1]  # the measurement is noisy...
    assert abs(measured[2] - true_state[1]) < 0.5
    assert info["tracking_error"] == pytest.approx(info["l_y"] - info["l_y_ref"])  # ...scores not
    assert info["measured_tracking_error"] != info["tracking_error"]
    assert np.allclose(observation[:6], measured, atol=1e-5)  # the policy observes x_hat
    # Seeded: the same seed gives the same noisy episode.
    first = _always_episode({"measurement_noise_std": NOISE})[1]
    second = _always_episode({"measurement_noise_std": NOISE})[1]
    assert np.array_equal(first.trace["l_y"], second.trace["l_y"])
    exact = _always_episode({})[1]
    assert not np.array_equal(first.trace["l_y"], exact.trace["l_y"])


def test_threshold_rule_acts_on_the_measured_error() -> None:
    rule = ThresholdTrigger("tracking_error", threshold=0.01)
    observation = np.zeros(12, dtype=np.float32)
    assert rule.act(observation, {"tracking_error": 0.0, "measured_tracking_error": 0.2}) == 1
    assert rule.act(observation, {"tracking_error": 0.2, "measured_tracking_error": 0.0}) == 0
    assert rule.act(observation, {"tracking_error": 0.2}) == 1  # exact measurements


def test_empc_run_on_a_double_lane_change(tmp_path: Path) -> None:
    env = {**os.environ, "EMPC_DATA_DIR": str(tmp_path)}
    completed = subprocess.run(
        [sys.executable, "-m", "worker.cli", "run", "--algorithm", "always", "--set",
         "scenario.path.kind=double_lane_change", "--json"],
        capture_output=True, text=True, cwd=ROOT, env=env, timeout=300, check=False,
    )  # fmt: skip
    assert completed.returncode == 0, completed.stderr[-2000:]
    result = json.loads(completed.stdout.strip().splitlines()[-1])
    assert result["A_f"] == 1.0
    for key in ("return", "E_mpc", "cost"):
        assert math.isfinite(result[key])
    assert result["outcome_ok"] == 1.0
