"""The surgery description parser: the issue's example, every kind of bad input, units."""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ssts_engine.errors import SurgeryFormatError
from ssts_engine.kinematics import joints_from_raw
from ssts_engine.surgery import parse_surgery, surgery_from_dict, surgery_to_dict

# The example of the issue, with a hand-eye guess filled in (robot origin 80 mm ahead).
EXAMPLE = """
{
  "name": "porcine-07",
  "camera": {"width": 760, "height": 570, "fx": 560.0, "fy": 560.0,
             "cx": 383.0, "cy": 281.0, "distortion": [0, 0, 0, 0, 0]},
  "robot": {"arms": [{
      "name": "left",
      "base_pose": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],
      "diameter_mm": 3.2, "bending_length_mm": 16.0, "tip_length_mm": 6.0,
      "joints": {"rotation": "left.rotation", "insertion": "left.translation",
                 "bending": "left.bending"},
      "units": {"angle": "deg", "length": "mm"}}]},
  "hand_eye_guess": [[1,0,0,0],[0,1,0,0],[0,0,1,80],[0,0,0,1]],
  "search_bounds": {"rotation_deg": 15.0, "translation_mm": 15.0}
}
"""


def example() -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(EXAMPLE)
    return doc


def rot_x(deg: float) -> list[list[float]]:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return [[1, 0, 0, 5.0], [0, c, -s, -2.0], [0, s, c, 30.0], [0, 0, 0, 1]]


def test_the_issue_example_parses() -> None:
    s = parse_surgery(EXAMPLE)
    assert s.name == "porcine-07"
    cam = s.camera
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (
        760,
        570,
        560.0,
        560.0,
        383.0,
        281.0,
    )
    assert not cam.has_distortion
    (arm,) = s.arms
    assert arm.name == "left"
    assert (arm.diameter_mm, arm.bending_length_mm, arm.tip_length_mm) == (3.2, 16.0, 6.0)
    assert arm.radius_mm == pytest.approx(1.6)
    np.testing.assert_array_equal(arm.T_robot_arm, np.eye(4))
    assert s.joint_columns() == ["left.rotation", "left.translation", "left.bending"]
    assert s.T_cam_robot_guess[2, 3] == 80.0
    assert (s.search_bounds.rotation_deg, s.search_bounds.translation_mm) == (15.0, 15.0)
    assert s.search_bounds.pivot_mm is None
    assert parse_surgery(EXAMPLE.encode("utf-8")).name == "porcine-07"


DOCS = Path(__file__).resolve().parents[2] / "docs" / "surgery-format.md"


def documented_example() -> str:
    """The full example of docs/surgery-format.md (its first json block)."""
    return re.findall(r"```json\n(.*?)```", DOCS.read_text(), re.DOTALL)[0]


def test_the_documented_two_arm_example_parses() -> None:
    s = parse_surgery(documented_example())
    assert [a.name for a in s.arms] == ["left", "right"]
    left, right = s.arms
    assert (left.angle_scale, left.length_scale) == (pytest.approx(math.pi / 180), 1.0)
    assert (right.angle_scale, right.length_scale) == (1.0, 1000.0)
    assert s.camera.has_distortion
    # The channels sit either side of the lens, tilted towards the optical axis.
    assert left.T_robot_arm[0, 3] == -7.0 and left.T_robot_arm[0, 2] > 0
    assert right.T_robot_arm[0, 3] == 7.0 and right.T_robot_arm[0, 2] < 0


def _set(path: str, value: Any) -> Any:
    """A mutation of the example: set (or, with value=DELETE, delete) a dotted path."""

    def mutate(doc: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        node: Any = doc
        for key in parents:
            node = node[int(key)] if key.isdigit() else node[key]
        if value is DELETE:
            del node[last]
        elif last.isdigit():
            node[int(last)] = value
        else:
            node[last] = value

    return mutate


DELETE = object()
SCALED = [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
MIRRORED = [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]


def _two_lefts(doc: dict[str, Any]) -> None:
    arm = copy.deepcopy(doc["robot"]["arms"][0])
    arm["joints"] = {"rotation": "b.rot", "insertion": "b.ins", "bending": "b.bend"}
    doc["robot"]["arms"].append(arm)


def _shared_column(doc: dict[str, Any]) -> None:
    arm = copy.deepcopy(doc["robot"]["arms"][0])
    arm["name"] = "right"
    arm["joints"]["rotation"] = "right.rotation"
    arm["joints"]["insertion"] = "right.translation"
    doc["robot"]["arms"].append(arm)  # bending column still "left.bending"


BAD = [
    ("missing fx", _set("camera.fx", DELETE), "camera.fx", "required field is missing"),
    ("fx as text", _set("camera.fx", "560"), "camera.fx", "expected a number"),
    ("negative fx", _set("camera.fx", -1.0), "camera.fx", "must be positive"),
    ("cx outside", _set("camera.cx", 800.0), "camera.cx", "principal point"),
    ("3 distortion", _set("camera.distortion", [0.1, 0, 0]), "camera.distortion", "k1, k2"),
    ("unknown camera key", _set("camera.k1", 0.1), "camera.k1", "unknown field"),
    ("unknown top key", _set("colour", "red"), "colour", "unknown field"),
    ("unknown arm key", _set("robot.arms.0.length_mm", 3), "robot.arms[0].length_mm", "unknown"),
    ("no arms", _set("robot.arms", []), "robot.arms", "at least one arm"),
    ("scaled base", _set("robot.arms.0.base_pose", SCALED), "robot.arms[0].base_pose", "rotation"),
    ("mirror base", _set("robot.arms.0.base_pose", MIRRORED), "robot.arms[0].base_pose", "-1.0"),
    ("3x4 base", _set("robot.arms.0.base_pose", SCALED[:3]), "robot.arms[0].base_pose", "4x4"),
    (
        "last row",
        _set("hand_eye_guess", [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]),
        "hand_eye_guess[3]",
        "[0, 0, 0, 1]",
    ),
    (
        "angle unit",
        _set("robot.arms.0.units.angle", "degrees"),
        "robot.arms[0].units.angle",
        "'deg'",
    ),
    ("length unit", _set("robot.arms.0.units.length", "cm"), "robot.arms[0].units.length", "'mm'"),
    ("duplicate arm names", _two_lefts, "robot.arms", "unique"),
    ("shared joint column", _shared_column, "robot.arms", "left.bending"),
    (
        "joint name number",
        _set("robot.arms.0.joints.bending", 3),
        "robot.arms[0].joints.bending",
        "string",
    ),
    (
        "zero rotation bound",
        _set("search_bounds.rotation_deg", 0),
        "search_bounds.rotation_deg",
        "positive",
    ),
    ("pivot behind", _set("search_bounds.pivot_mm", [0, 0, -5]), "search_bounds.pivot_mm", "z > 0"),
    # The format's limits (docs/surgery-format.md, "Limits"): each number is bounded.
    ("huge width", _set("camera.width", 10**12), "camera.width", "at most 8192 pixels, got 1e+12"),
    ("huge height", _set("camera.height", 8193), "camera.height", "at most 8192 pixels"),
    ("tiny width", _set("camera.width", 8), "camera.width", "at least 16 pixels"),
    ("huge fx", _set("camera.fx", 1e9), "camera.fx", "at most 38000 pixels"),
    ("tiny fy", _set("camera.fy", 1.0), "camera.fy", "at least 38 pixels"),
    ("huge k2", _set("camera.distortion", [0, 1e6, 0, 0, 0]), "camera.distortion[1]", "k2 must lie in [-100, 100]"),
    ("huge p1", _set("camera.distortion", [0, 0, 2.0, 0]), "camera.distortion[2]", "p1 must lie in [-1, 1]"),
    ("huge diameter", _set("robot.arms.0.diameter_mm", 1e12), "robot.arms[0].diameter_mm", "at most 100 mm"),
    ("huge bending", _set("robot.arms.0.bending_length_mm", 1e4), "robot.arms[0].bending_length_mm", "at most 1000"),
    ("huge tip", _set("robot.arms.0.tip_length_mm", 1e4), "robot.arms[0].tip_length_mm", "at most 1000 mm"),
    ("negative tip", _set("robot.arms.0.tip_length_mm", -1), "robot.arms[0].tip_length_mm", "at least 0 mm"),
    ("far base", _set("robot.arms.0.base_pose.0.3", -2e4), "robot.arms[0].base_pose[0][3]", "at least -10000 mm"),
    ("far guess", _set("hand_eye_guess.2.3", 1e12), "hand_eye_guess[2][3]", "at most 10000 mm"),
    ("wide box", _set("search_bounds.translation_mm", 5000), "search_bounds.translation_mm", "at most 1000 mm"),
    ("wide turn", _set("search_bounds.rotation_deg", 91), "search_bounds.rotation_deg", "at most 90 degrees"),
    ("far pivot", _set("search_bounds.pivot_mm", [0, 1e9, 50]), "search_bounds.pivot_mm[1]", "at most 10000 mm"),
    ("deep pivot", _set("search_bounds.pivot_mm", [0, 0, 1e9]), "search_bounds.pivot_mm[2]", "at most 10000 mm"),
    ("long name", _set("name", "n" * 201), "name", "at most 200 characters"),
    ("long column", _set("robot.arms.0.joints.rotation", "c" * 201), "robot.arms[0].joints.rotation", "200 char"),
    ("many arms", lambda doc: doc["robot"]["arms"].extend(
        {**copy.deepcopy(doc["robot"]["arms"][0]), "name": f"arm{i}",
         "joints": {"rotation": f"r{i}", "insertion": f"i{i}", "bending": f"b{i}"}} for i in range(16)),
     "robot.arms", "at most 16 arms, got 17"),
]


@pytest.mark.parametrize(("mutate", "field", "fragment"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input_names_the_field(mutate: Any, field: str, fragment: str) -> None:
    doc = example()
    mutate(doc)
    with pytest.raises(SurgeryFormatError) as info:
        parse_surgery(json.dumps(doc))
    assert info.value.field == field
    assert fragment in info.value.message
    assert str(info.value).startswith(f"surgery description: {field}: ")


def test_numbers_at_the_limits_are_accepted() -> None:
    doc = example()
    doc["camera"].update(width=8192, height=16, fx=0.05 * 8192, fy=50 * 8192, cx=8191.5, cy=15.0,
                         distortion=[-100, 100, -1, 1, 100])
    arm = doc["robot"]["arms"][0]
    arm.update(diameter_mm=100, bending_length_mm=1000, tip_length_mm=0)
    arm["base_pose"][0][3] = -10_000
    doc["hand_eye_guess"][2][3] = 10_000
    doc["search_bounds"] = {"rotation_deg": 90, "translation_mm": 1000, "pivot_mm": [-10_000, 10_000, 10_000]}
    surgery = surgery_from_dict(doc)
    assert (surgery.camera.width, surgery.camera.fy) == (8192, 50 * 8192)
    assert surgery.arms[0].diameter_mm == 100 and surgery.search_bounds.pivot_mm == (-10_000, 10_000, 10_000)


def test_bad_json_says_where() -> None:
    with pytest.raises(SurgeryFormatError) as info:
        parse_surgery('{"name": "x",\n "camera": }')
    assert info.value.field == "$"
    assert "not valid JSON" in info.value.message
    assert "line 2" in info.value.message


def test_nan_literal_is_rejected() -> None:
    # Python's json accepts NaN, which JSON does not: the parser must still refuse it.
    with pytest.raises(SurgeryFormatError) as info:
        parse_surgery(EXAMPLE.replace('"fx": 560.0', '"fx": NaN'))
    assert info.value.field == "camera.fx"


def test_metres_and_radians_convert_to_mm_and_rad() -> None:
    doc = example()
    doc["robot"]["arms"][0]["units"] = {"angle": "rad", "length": "m"}
    (arm,) = parse_surgery(json.dumps(doc)).arms
    q = joints_from_raw(arm, rotation=0.5, insertion=0.02, bending=-1.2)
    assert q.rotation == pytest.approx(0.5)
    assert q.insertion == pytest.approx(20.0)  # 0.02 m
    assert q.bending == pytest.approx(-1.2)
    # Lengths of the arm itself are always millimetres, whatever the joints' units.
    assert arm.bending_length_mm == 16.0


def test_degrees_and_millimetres_convert() -> None:
    (arm,) = parse_surgery(EXAMPLE).arms
    q = joints_from_raw(arm, rotation=90.0, insertion=12.5, bending=-45.0)
    assert q.rotation == pytest.approx(math.pi / 2)
    assert q.insertion == pytest.approx(12.5)
    assert q.bending == pytest.approx(-math.pi / 4)


def test_units_default_to_degrees_and_millimetres() -> None:
    doc = example()
    del doc["robot"]["arms"][0]["units"]
    (arm,) = parse_surgery(json.dumps(doc)).arms
    assert arm.angle_scale == pytest.approx(math.pi / 180)
    assert arm.length_scale == 1.0


def test_four_distortion_coefficients_pad_k3() -> None:
    doc = example()
    doc["camera"]["distortion"] = [-0.3, 0.1, 0.001, -0.002]
    cam = parse_surgery(json.dumps(doc)).camera
    assert cam.distortion == (-0.3, 0.1, 0.001, -0.002, 0.0)
    assert cam.has_distortion


def test_rounded_rotation_is_reorthonormalised() -> None:
    doc = example()
    pose = rot_x(30.0)
    doc["robot"]["arms"][0]["base_pose"] = [[round(v, 5) for v in row] for row in pose]
    R = parse_surgery(json.dumps(doc)).arms[0].T_robot_arm[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R, np.array(pose)[:3, :3], atol=1e-5)


def test_round_trip_through_dict_and_json() -> None:
    doc = example()
    right = copy.deepcopy(doc["robot"]["arms"][0])
    right.update(name="right", base_pose=rot_x(-20.0), diameter_mm=2.8, tip_length_mm=0.0)
    right["joints"] = {"rotation": "r.rot", "insertion": "r.ins", "bending": "r.bend"}
    right["units"] = {"angle": "rad", "length": "m"}
    doc["robot"]["arms"].append(right)
    doc["camera"]["distortion"] = [-0.2, 0.05, 0.0, 0.0, 0.01]
    doc["search_bounds"]["pivot_mm"] = [1.0, -2.0, 60.0]
    original = parse_surgery(json.dumps(doc))

    again = surgery_from_dict(json.loads(json.dumps(surgery_to_dict(original))))
    assert again.name == original.name
    assert again.camera == original.camera
    assert again.search_bounds == original.search_bounds
    np.testing.assert_allclose(again.T_cam_robot_guess, original.T_cam_robot_guess, atol=1e-12)
    assert len(again.arms) == 2
    for a, b in zip(again.arms, original.arms, strict=True):
        assert (a.name, a.joints, a.diameter_mm) == (b.name, b.joints, b.diameter_mm)
        assert (a.bending_length_mm, a.tip_length_mm) == (b.bending_length_mm, b.tip_length_mm)
        assert (a.angle_scale, a.length_scale) == (b.angle_scale, b.length_scale)
        np.testing.assert_allclose(a.T_robot_arm, b.T_robot_arm, atol=1e-12)


# Found while writing these tests; surgery.py belongs to another engineer (reported).
def test_unknown_field_in_robot_is_rejected() -> None:
    doc = example()
    doc["robot"]["camera"] = {}
    with pytest.raises(SurgeryFormatError) as info:
        parse_surgery(json.dumps(doc))
    assert info.value.field == "robot.camera"


def test_unit_given_as_a_list_is_a_format_error() -> None:
    doc = example()
    doc["robot"]["arms"][0]["units"]["angle"] = ["deg"]
    with pytest.raises(SurgeryFormatError):
        parse_surgery(json.dumps(doc))


def test_infinite_width_is_a_format_error() -> None:
    with pytest.raises(SurgeryFormatError):
        parse_surgery(EXAMPLE.replace('"width": 760', '"width": Infinity'))


def test_a_field_of_view_is_part_of_the_camera_and_survives_a_round_trip() -> None:
    doc = example()
    doc["camera"]["field_of_view"] = {"shape": "circle", "centre_px": [380.0, 284.0], "radius_px": 300.0}
    camera = parse_surgery(json.dumps(doc)).camera
    assert camera.field_of_view is not None and camera.field_of_view.shape == "circle"
    mask = camera.field_of_view.mask(camera.width, camera.height)
    assert mask[284, 380] and not mask[0, 0] and not mask[569, 759]
    again = surgery_from_dict(surgery_to_dict(parse_surgery(json.dumps(doc))))
    assert again.camera == camera
    octagon = [[80, 0], [680, 0], [759, 80], [759, 490], [680, 569], [80, 569], [0, 490], [0, 80]]
    doc["camera"]["field_of_view"] = {"shape": "polygon", "points_px": octagon}
    polygon = parse_surgery(json.dumps(doc)).camera
    assert polygon.field_of_view is not None and len(polygon.field_of_view.points_px) == 8
    assert surgery_from_dict(surgery_to_dict(parse_surgery(json.dumps(doc)))).camera == polygon
    # A camera of a resized frame carries the field of view, resized.
    half = polygon.scaled(0.5).field_of_view
    assert half is not None and half.points_px[1] == (339.75, -0.25)


@pytest.mark.parametrize(
    ("fov", "where", "says"),
    [
        ({"shape": "ellipse"}, "camera.field_of_view.shape", "'circle' or 'polygon'"),
        ({"shape": "circle", "centre_px": [380.0], "radius_px": 300.0}, "camera.field_of_view.centre_px", "[x, y]"),
        ({"shape": "circle", "centre_px": [380.0, 284.0], "radius_px": 0}, "camera.field_of_view.radius_px",
         "positive"),
        ({"shape": "circle", "centre_px": [380.0, 284.0], "radius_px": 300.0, "edge": 2},
         "camera.field_of_view.edge", "unknown field"),
        ({"shape": "circle", "centre_px": [5000.0, 284.0], "radius_px": 300.0}, "camera.field_of_view.centre_px[0]",
         "at most"),
        ({"shape": "circle", "centre_px": [0.0, 0.0], "radius_px": 20.0}, "camera.field_of_view", "covers 0.1%"),
        ({"shape": "polygon", "points_px": [[0, 0], [10, 10]]}, "camera.field_of_view.points_px", "3 to 256"),
        ({"shape": "polygon", "points_px": [[0, 0], [700, 0], "x"]}, "camera.field_of_view.points_px[2]", "[x, y]"),
        ({"shape": "polygon", "points_px": [[0, 0], [700, 0], [700, "a"]]},
         "camera.field_of_view.points_px[2][1]", "number"),
    ],
)
def test_a_bad_field_of_view_names_its_field(fov: dict[str, Any], where: str, says: str) -> None:
    doc = example()
    doc["camera"]["field_of_view"] = fov
    with pytest.raises(SurgeryFormatError) as err:
        parse_surgery(json.dumps(doc))
    assert err.value.field == where, err.value
    assert says in str(err.value)
