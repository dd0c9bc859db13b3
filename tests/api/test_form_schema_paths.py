"""The New run form's description of ``scenario.path`` (a union chosen by ``kind``).

``backend/form_schema.py`` flattens the discriminated union into a ``scenario.path.kind`` select
and each kind's fields, tagged with the kinds they apply to (``variants``); the form sends
``{"kind": ..., <that kind's fields>}``, which POST /api/runs must take, and refuses what the
config refuses, naming the field.
"""

from __future__ import annotations

from typing import Any, Literal

from fastapi.testclient import TestClient
from pydantic import BaseModel, Field

from backend.form_schema import form_fields
from worker.config.paths import (
    MAX_WAYPOINTS,
    PATH_KINDS,
    ConstantRadiusPath,
    DoubleLaneChangePath,
    SinePath,
    WaypointsPath,
)

PATH_MODELS: dict[str, type[BaseModel]] = {
    "sine": SinePath,
    "double_lane_change": DoubleLaneChangePath,
    "constant_radius": ConstantRadiusPath,
    "waypoints": WaypointsPath,
}
PREFIX = "scenario.path."


def run_config_fields(client: TestClient) -> list[dict[str, Any]]:
    response = client.get("/api/algorithms")
    assert response.status_code == 200, response.text
    return list(response.json()["run_config"]["fields"])


def fields_of(response: Any) -> list[str]:
    return [error["field"] for error in response.json()["detail"]]


def test_the_path_is_a_kind_select_then_each_kinds_fields(client: TestClient) -> None:
    fields = run_config_fields(client)
    names = [field["name"] for field in fields]
    by_name = {field["name"]: field for field in fields}
    assert len(names) == len(set(names))  # no two kinds declare a shared name differently
    assert "scenario.path" not in by_name  # the union itself is no field
    assert not {"scenario.path_amplitude_m", "scenario.path_period_m"} & set(names)

    kind = by_name["scenario.path.kind"]
    assert kind["type"] == "string" and kind["enum"] == list(PATH_KINDS)
    assert kind["default"] == "sine" and kind["variants"] is None and kind["nullable"] is False
    # the selector first, then the kinds' fields, all before the next scenario field
    path_names = [name for name in names if name.startswith(PREFIX)]
    start = names.index("scenario.path.kind")
    assert names[start : start + len(path_names)] == path_names

    # Each kind's tagged fields are exactly its model's fields, less the tag.
    for path_kind, model in PATH_MODELS.items():
        tagged = {
            name.removeprefix(PREFIX)
            for name, field in by_name.items()
            if field["variants"] and path_kind in field["variants"]
        }
        assert tagged == set(model.model_fields) - {"kind"}, path_kind
    assert all(set(field["variants"]) <= set(PATH_KINDS) for field in fields if field["variants"])
    # Nothing outside the union is tagged.
    assert all(
        field["variants"] is None for field in fields if not field["name"].startswith(PREFIX)
    )


def test_each_kinds_fields_carry_type_bounds_and_default(client: TestClient) -> None:
    by_name = {field["name"]: field for field in run_config_fields(client)}
    amplitude = by_name["scenario.path.amplitude_m"]
    assert amplitude["variants"] == ["sine"]
    assert amplitude["type"] == "number" and amplitude["default"] == 4.0
    assert amplitude["exclusive_minimum"] == 0.0 and amplitude["maximum"] == 100.0
    assert by_name["scenario.path.period_m"]["default"] == 50.0
    # start_m: declared alike by two kinds, listed once with both, and both descriptions
    start = by_name["scenario.path.start_m"]
    assert start["variants"] == ["double_lane_change", "constant_radius"]
    assert start["default"] == 20.0 and start["minimum"] == 0.0 and start["maximum"] == 10_000.0
    assert "double_lane_change:" in start["description"]
    assert "constant_radius:" in start["description"]
    offset = by_name["scenario.path.lateral_offset_m"]
    assert offset["variants"] == ["double_lane_change"] and offset["default"] == 3.5
    direction = by_name["scenario.path.direction"]
    assert direction["enum"] == ["left", "right"] and direction["default"] == "left"
    assert by_name["scenario.path.turn_angle_deg"]["maximum"] == 80.0
    points = by_name["scenario.path.points"]
    assert points["variants"] == ["waypoints"]
    assert points["type"] == "array" and points["items_type"] == "array"
    assert points["min_items"] == 2 and points["max_items"] == MAX_WAYPOINTS
    assert points["default"] is None and points["nullable"] is False


def test_the_new_scenario_settings_are_ordinary_fields(client: TestClient) -> None:
    by_name = {field["name"]: field for field in run_config_fields(client)}
    assert by_name["scenario.vehicle"]["enum"] == ["paper", "light", "heavy"]
    assert by_name["scenario.vehicle"]["default"] == "paper"
    assert by_name["scenario.plant_mismatch"]["enum"] == ["paper", "none", "low_friction"]
    noise = by_name["scenario.measurement_noise_std"]
    assert noise["type"] == "array" and noise["items_type"] == "number"
    assert noise["min_items"] == noise["max_items"] == 6
    assert noise["nullable"] is True and noise["default"] is None
    assert all(
        by_name[name]["variants"] is None
        for name in ("scenario.vehicle", "scenario.plant_mismatch", "scenario.dt_s")
    )


class _Circle(BaseModel):
    kind: Literal["circle"] = "circle"
    size: float = Field(1.0, gt=0.0, description="Radius.")


class _Square(BaseModel):
    kind: Literal["square"] = "square"
    size: float = Field(2.0, gt=0.0, description="Side.")  # another default: another field
    colour: str = "red"


class _Shape(BaseModel):
    shape: _Circle | _Square = Field(
        default_factory=_Circle, discriminator="kind", description="Which shape."
    )
    label: str = "x"


def test_a_name_declared_differently_by_two_kinds_is_listed_per_kind() -> None:
    fields = form_fields(_Shape)
    assert [(f["name"], f["variants"]) for f in fields] == [
        ("shape.kind", None),
        ("shape.size", ["circle"]),
        ("shape.size", ["square"]),
        ("shape.colour", ["square"]),
        ("label", None),
    ]
    assert fields[0]["enum"] == ["circle", "square"] and fields[0]["default"] == "circle"
    assert fields[0]["description"] == "Which shape."
    assert [f["default"] for f in fields[1:3]] == [1.0, 2.0]
    assert [f["description"] for f in fields[1:3]] == ["Radius.", "Side."]


# --- what the form sends ------------------------------------------------------------------


def submit(client: TestClient, path: dict[str, Any]) -> Any:
    body = {"algorithm": "always", "scenario": {"episode_duration_s": 2.0, "path": path}}
    return client.post("/api/runs", json=body)


def test_a_form_shaped_waypoints_run_is_accepted(client: TestClient) -> None:
    # What new-run.js sends for "0, 0 / 50, 2 / 100, 0" typed in the waypoints textarea.
    path = {"kind": "waypoints", "points": [[0, 0], [50, 2], [100, 0]]}
    response = submit(client, path)
    assert response.status_code == 201, response.text
    stored = client.get(f"/api/runs/{response.json()['id']}").json()
    assert stored["config"]["scenario"]["path"] == {
        "kind": "waypoints",
        "points": [[0.0, 0.0], [50.0, 2.0], [100.0, 0.0]],
    }


def test_a_form_shaped_lane_change_is_accepted_with_its_fields(client: TestClient) -> None:
    response = submit(
        client, {"kind": "double_lane_change", "start_m": 20, "lateral_offset_m": 3.5}
    )
    assert response.status_code == 201, response.text
    stored = client.get(f"/api/runs/{response.json()['id']}").json()
    assert stored["config"]["scenario"]["path"] == {
        "kind": "double_lane_change",
        "start_m": 20.0,
        "lateral_offset_m": 3.5,
    }


def test_too_many_waypoints_are_refused_naming_the_field(client: TestClient) -> None:
    points = [[float(i), 0.0] for i in range(MAX_WAYPOINTS + 1)]
    response = submit(client, {"kind": "waypoints", "points": points})
    assert response.status_code == 422, response.text[:500]
    assert fields_of(response) == ["scenario.path.waypoints.points"]
    assert client.get("/api/runs").json()["total"] == 0


def test_another_kinds_field_is_refused_naming_it(client: TestClient) -> None:
    # Why the form sends the selected kind's fields only: the others are extra fields.
    response = submit(client, {"kind": "sine", "amplitude_m": 2.0, "start_m": 20.0})
    assert response.status_code == 422, response.text
    assert fields_of(response) == ["scenario.path.sine.start_m"]
