"""The surgery description: camera, robot arms, hand-eye guess and search bounds.

`parse_surgery` takes the JSON text users write (docs/surgery-format.md) and returns frozen
dataclasses in the engine's units: millimetres and radians. Every error names the field.
Every number is bounded (`LIMITS`, documented in docs/surgery-format.md): a camera 10^12
pixels wide would otherwise be accepted here and fail, or exhaust memory, in a job later.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import SurgeryFormatError
from .field_of_view import MAX_POLYGON_POINTS, FieldOfView

Array = NDArray[np.float64]

_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
_LENGTH_UNITS = {"mm": 1.0, "m": 1000.0}


@dataclass(frozen=True)
class Limit:
    """The range a number of the description must lie in; `low_open`: the low end itself is refused."""

    low: float
    high: float
    unit: str
    low_open: bool = False

    def check(self, value: float, where: str) -> float:
        if value < self.low or (self.low_open and value == self.low):
            if self.low == 0 and self.low_open:
                raise SurgeryFormatError(where, f"must be positive, got {value}")
            raise SurgeryFormatError(where, f"must be at least {self.low:g} {self.unit}, got {value:g}")
        if value > self.high:
            raise SurgeryFormatError(
                where, f"must be at most {self.high:g} {self.unit}, got {value:g} (the format's limit)"
            )
        return value


# Generous for any surgical camera and instrument, tight enough that nothing later overflows or
# allocates without bound (docs/surgery-format.md, "Limits").
MAX_IMAGE_SIDE = 8192
LIMITS: dict[str, Limit] = {
    "image_side": Limit(16, MAX_IMAGE_SIDE, "pixels"),
    # Focal lengths, in multiples of the larger image side: a field of view of 169 to 1.1 degrees.
    "focal_per_side": Limit(0.05, 50.0, "times the larger image side"),
    "radial_distortion": Limit(-100.0, 100.0, ""),
    "tangential_distortion": Limit(-1.0, 1.0, ""),
    "translation_mm": Limit(-10_000.0, 10_000.0, "mm"),
    "diameter_mm": Limit(0.0, 100.0, "mm", low_open=True),
    "bending_length_mm": Limit(0.0, 1_000.0, "mm", low_open=True),
    "tip_length_mm": Limit(0.0, 1_000.0, "mm"),
    "search_rotation_deg": Limit(0.0, 90.0, "degrees", low_open=True),
    "search_translation_mm": Limit(0.0, 1_000.0, "mm", low_open=True),
    "pivot_depth_mm": Limit(0.0, 10_000.0, "mm", low_open=True),
}
MAX_ARMS = 16
MAX_NAME_CHARS = 200


@dataclass(frozen=True)
class Camera:
    """Pinhole camera with OpenCV's pixel convention (pixel (0, 0) is centred at (0, 0))."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    # None: the whole frame shows the scene (or the frames are to tell, see field_of_view.py).
    field_of_view: FieldOfView | None = None

    @property
    def K(self) -> Array:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return any(abs(d) > 0.0 for d in self.distortion)

    def scaled(self, scale: float) -> Camera:
        """The same camera seen on an image resized by `scale` (pixel centres preserved)."""
        width = max(1, round(self.width * scale))
        height = max(1, round(self.height * scale))
        sx, sy = width / self.width, height / self.height
        return Camera(
            width=width,
            height=height,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            distortion=self.distortion,
            field_of_view=self.field_of_view.scaled(sx, sy) if self.field_of_view is not None else None,
        )


@dataclass(frozen=True)
class JointNames:
    """CSV column names of one arm's three joints."""

    rotation: str
    insertion: str
    bending: str


@dataclass(frozen=True)
class Arm:
    """A STRAS-like continuum arm (lengths in mm).

    `T_robot_arm` is the instrument channel exit, z along the instrument. `angle_scale` and
    `length_scale` convert the joint log's units to radians and millimetres.
    """

    name: str
    T_robot_arm: Array = field(repr=False)
    diameter_mm: float
    bending_length_mm: float
    tip_length_mm: float
    joints: JointNames
    angle_scale: float = math.pi / 180.0
    length_scale: float = 1.0

    @property
    def radius_mm(self) -> float:
        return self.diameter_mm / 2.0


@dataclass(frozen=True)
class SearchBounds:
    """Half-widths of the calibration search box, in the camera frame.

    `pivot_mm` is the point (camera frame) the rotation turns about; None means the centre
    of the arms' projected workspace under the guess, computed at calibration time.
    """

    rotation_deg: float = 15.0
    translation_mm: float = 15.0
    pivot_mm: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Surgery:
    name: str
    camera: Camera
    arms: tuple[Arm, ...]
    T_cam_robot_guess: Array = field(repr=False)
    search_bounds: SearchBounds = SearchBounds()

    def joint_columns(self) -> list[str]:
        return [c for a in self.arms for c in (a.joints.rotation, a.joints.insertion, a.joints.bending)]


def parse_surgery(text: str | bytes) -> Surgery:
    """Parse and validate a surgery description (JSON text)."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SurgeryFormatError("$", f"not valid JSON ({exc.msg} at line {exc.lineno})") from exc
    return surgery_from_dict(doc)


def surgery_from_dict(doc: Any) -> Surgery:
    """Check a parsed surgery description (a JSON object) and return the engine's `Surgery`.

    Raises:
        SurgeryFormatError: naming the field at fault, e.g. a number outside `LIMITS`.
    """
    root = _Obj(doc, "$")
    name = root.string("name")
    camera = _parse_camera(root.obj("camera"))
    robot = root.obj("robot")
    arms_raw = robot.items("arms")
    if not arms_raw.items:
        raise SurgeryFormatError("robot.arms", "expected at least one arm")
    if len(arms_raw.items) > MAX_ARMS:
        raise SurgeryFormatError("robot.arms", f"at most {MAX_ARMS} arms, got {len(arms_raw.items)}")
    robot.reject_unknown({"arms"})
    arms = tuple(_parse_arm(arms_raw.obj_at(i)) for i in range(len(arms_raw.items)))
    names = [a.name for a in arms]
    if len(set(names)) != len(names):
        raise SurgeryFormatError("robot.arms", f"arm names must be unique, got {names}")
    columns = [c for a in arms for c in (a.joints.rotation, a.joints.insertion, a.joints.bending)]
    duplicated = sorted({c for c in columns if columns.count(c) > 1})
    if duplicated:
        raise SurgeryFormatError("robot.arms", f"joint columns used twice: {duplicated}")
    guess = root.transform("hand_eye_guess")
    bounds = _parse_bounds(root.optional_obj("search_bounds"))
    root.reject_unknown({"name", "camera", "robot", "hand_eye_guess", "search_bounds"})
    return Surgery(name=name, camera=camera, arms=arms, T_cam_robot_guess=guess, search_bounds=bounds)


def surgery_to_dict(surgery: Surgery) -> dict[str, Any]:
    """The JSON document of a surgery (lengths in mm, angles in the arms' own units)."""
    cam = surgery.camera
    return {
        "name": surgery.name,
        "camera": {
            "width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy,
            "cx": cam.cx, "cy": cam.cy, "distortion": list(cam.distortion),
            **({"field_of_view": _field_of_view_to_dict(cam.field_of_view)} if cam.field_of_view is not None else {}),
        },
        "robot": {"arms": [_arm_to_dict(a) for a in surgery.arms]},
        "hand_eye_guess": surgery.T_cam_robot_guess.tolist(),
        "search_bounds": {
            "rotation_deg": surgery.search_bounds.rotation_deg,
            "translation_mm": surgery.search_bounds.translation_mm,
            **({"pivot_mm": list(surgery.search_bounds.pivot_mm)}
               if surgery.search_bounds.pivot_mm is not None else {}),
        },
    }


def _field_of_view_to_dict(fov: FieldOfView) -> dict[str, Any]:
    doc = fov.to_dict()
    del doc["source"]
    return doc


def _arm_to_dict(arm: Arm) -> dict[str, Any]:
    angle_unit = "deg" if math.isclose(arm.angle_scale, math.pi / 180.0) else "rad"
    length_unit = "m" if math.isclose(arm.length_scale, 1000.0) else "mm"
    return {
        "name": arm.name,
        "base_pose": arm.T_robot_arm.tolist(),
        "diameter_mm": arm.diameter_mm,
        "bending_length_mm": arm.bending_length_mm,
        "tip_length_mm": arm.tip_length_mm,
        "joints": {"rotation": arm.joints.rotation, "insertion": arm.joints.insertion,
                   "bending": arm.joints.bending},
        "units": {"angle": angle_unit, "length": length_unit},
    }


def _parse_camera(obj: _Obj) -> Camera:
    width = obj.integer("width", LIMITS["image_side"])
    height = obj.integer("height", LIMITS["image_side"])
    side = max(width, height)
    per_side = LIMITS["focal_per_side"]
    focal = Limit(per_side.low * side, per_side.high * side,
                  f"pixels ({per_side.low:g} to {per_side.high:g} times the larger image side, {side})")
    fx = obj.number("fx", positive=True, limit=focal)
    fy = obj.number("fy", positive=True, limit=focal)
    cx = obj.number("cx")
    cy = obj.number("cy")
    if not 0 <= cx < width:
        raise SurgeryFormatError(obj.path("cx"), f"principal point must lie in [0, width={width}), got {cx}")
    if not 0 <= cy < height:
        raise SurgeryFormatError(obj.path("cy"), f"principal point must lie in [0, height={height}), got {cy}")
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    if "distortion" in obj.data:
        values = obj.numbers("distortion")
        if len(values) not in (4, 5):
            raise SurgeryFormatError(
                obj.path("distortion"),
                f"expected OpenCV's [k1, k2, p1, p2, k3] (4 or 5 numbers), got {len(values)}",
            )
        padded = [*values, 0.0][:5]
        for i, (coefficient, value) in enumerate(zip(("k1", "k2", "p1", "p2", "k3"), padded, strict=True)):
            limit = LIMITS["tangential_distortion" if coefficient.startswith("p") else "radial_distortion"]
            if not limit.low <= value <= limit.high:
                raise SurgeryFormatError(
                    f"{obj.path('distortion')}[{i}]",
                    f"{coefficient} must lie in [{limit.low:g}, {limit.high:g}], got {value:g} (the format's limit)",
                )
        dist = (padded[0], padded[1], padded[2], padded[3], padded[4])
    fov_obj = obj.optional_obj("field_of_view")
    fov = _parse_field_of_view(fov_obj, width, height) if fov_obj is not None else None
    obj.reject_unknown({"width", "height", "fx", "fy", "cx", "cy", "distortion", "field_of_view"})
    return Camera(width=width, height=height, fx=fx, fy=fy, cx=cx, cy=cy, distortion=dist, field_of_view=fov)


# A field of view must show at least this share of the frame: less is a wrong unit or a typo.
MIN_FIELD_OF_VIEW_SHARE = 0.05


def _parse_field_of_view(obj: _Obj, width: int, height: int) -> FieldOfView:
    """A circle {"shape": "circle", "centre_px": [x, y], "radius_px": r} or a polygon
    {"shape": "polygon", "points_px": [[x, y], ...]}, in raw pixels."""
    shape = obj.string("shape")
    reach = Limit(-2.0 * max(width, height), 3.0 * max(width, height), "pixels (within two frame sides of the frame)")
    if shape == "circle":
        centre = obj.numbers("centre_px")
        if len(centre) != 2:
            raise SurgeryFormatError(obj.path("centre_px"), f"expected [x, y] in raw pixels, got {len(centre)} numbers")
        cx, cy = (reach.check(v, f"{obj.path('centre_px')}[{i}]") for i, v in enumerate(centre))
        radius = obj.number("radius_px", positive=True, limit=Limit(0.0, 4.0 * max(width, height), "pixels",
                                                                    low_open=True))
        obj.reject_unknown({"shape", "centre_px", "radius_px"})
        fov = FieldOfView("circle", centre_px=(cx, cy), radius_px=radius)
    elif shape == "polygon":
        points = obj.items("points_px")
        if not 3 <= len(points.items) <= MAX_POLYGON_POINTS:
            raise SurgeryFormatError(
                obj.path("points_px"), f"expected 3 to {MAX_POLYGON_POINTS} [x, y] points, got {len(points.items)}"
            )
        parsed: list[tuple[float, float]] = []
        for i, point in enumerate(points.items):
            where = f"{obj.path('points_px')}[{i}]"
            if not isinstance(point, list) or len(point) != 2:
                raise SurgeryFormatError(where, f"expected [x, y] in raw pixels, got {_kind(point)}")
            x, y = (reach.check(_as_number(v, f"{where}[{k}]"), f"{where}[{k}]") for k, v in enumerate(point))
            parsed.append((x, y))
        obj.reject_unknown({"shape", "points_px"})
        fov = FieldOfView("polygon", points_px=tuple(parsed))
    else:
        raise SurgeryFormatError(obj.path("shape"), f"expected 'circle' or 'polygon', got '{shape}'")
    share = float(np.mean(fov.mask(width, height)))
    if share < MIN_FIELD_OF_VIEW_SHARE:
        raise SurgeryFormatError(
            obj.where,
            f"the field of view covers {share:.1%} of the {width}x{height} frame (at least "
            f"{MIN_FIELD_OF_VIEW_SHARE:.0%} expected): give its centre, radius or points in raw pixels of the frame",
        )
    return fov


def _parse_arm(obj: _Obj) -> Arm:
    name = obj.string("name")
    pose = obj.transform("base_pose")
    joints = obj.obj("joints")
    names = JointNames(
        rotation=joints.string("rotation"),
        insertion=joints.string("insertion"),
        bending=joints.string("bending"),
    )
    joints.reject_unknown({"rotation", "insertion", "bending"})
    angle_scale, length_scale = math.pi / 180.0, 1.0
    units = obj.optional_obj("units")
    if units is not None:
        angle = units.data.get("angle", "deg")
        length = units.data.get("length", "mm")
        if not isinstance(angle, str) or angle not in _ANGLE_UNITS:
            raise SurgeryFormatError(units.path("angle"), f"expected 'deg' or 'rad', got {angle!r}")
        if not isinstance(length, str) or length not in _LENGTH_UNITS:
            raise SurgeryFormatError(units.path("length"), f"expected 'mm' or 'm', got {length!r}")
        units.reject_unknown({"angle", "length"})
        angle_scale, length_scale = _ANGLE_UNITS[angle], _LENGTH_UNITS[length]
    arm = Arm(
        name=name,
        T_robot_arm=pose,
        diameter_mm=obj.number("diameter_mm", limit=LIMITS["diameter_mm"]),
        bending_length_mm=obj.number("bending_length_mm", limit=LIMITS["bending_length_mm"]),
        tip_length_mm=obj.number("tip_length_mm", limit=LIMITS["tip_length_mm"]),
        joints=names,
        angle_scale=angle_scale,
        length_scale=length_scale,
    )
    obj.reject_unknown(
        {"name", "base_pose", "diameter_mm", "bending_length_mm", "tip_length_mm", "joints", "units"}
    )
    return arm


def _parse_bounds(obj: _Obj | None) -> SearchBounds:
    if obj is None:
        return SearchBounds()
    rotation = (
        obj.number("rotation_deg", limit=LIMITS["search_rotation_deg"]) if "rotation_deg" in obj.data else 15.0
    )
    translation = (
        obj.number("translation_mm", limit=LIMITS["search_translation_mm"]) if "translation_mm" in obj.data else 15.0
    )
    pivot: tuple[float, float, float] | None = None
    if "pivot_mm" in obj.data:
        values = obj.numbers("pivot_mm")
        if len(values) != 3 or values[2] <= 0:
            raise SurgeryFormatError(
                obj.path("pivot_mm"), "expected [x, y, z] in the camera frame with z > 0 (in front of the lens)"
            )
        where = obj.path("pivot_mm")
        for i, value in enumerate(values[:2]):
            LIMITS["translation_mm"].check(value, f"{where}[{i}]")
        LIMITS["pivot_depth_mm"].check(values[2], f"{where}[2]")
        pivot = (values[0], values[1], values[2])
    obj.reject_unknown({"rotation_deg", "translation_mm", "pivot_mm"})
    return SearchBounds(rotation_deg=rotation, translation_mm=translation, pivot_mm=pivot)


class _Obj:
    """A JSON object with its path, for error messages that name the field."""

    def __init__(self, data: Any, where: str) -> None:
        if not isinstance(data, dict):
            raise SurgeryFormatError(where, f"expected an object, got {_kind(data)}")
        self.data: dict[str, Any] = data
        self.where = where

    def path(self, key: str) -> str:
        return key if self.where == "$" else f"{self.where}.{key}"

    def _get(self, key: str) -> Any:
        if key not in self.data:
            raise SurgeryFormatError(self.path(key), "required field is missing")
        return self.data[key]

    def obj(self, key: str) -> _Obj:
        return _Obj(self._get(key), self.path(key))

    def optional_obj(self, key: str) -> _Obj | None:
        return None if self.data.get(key) is None else _Obj(self.data[key], self.path(key))

    def items(self, key: str) -> _List:
        value = self._get(key)
        if not isinstance(value, list):
            raise SurgeryFormatError(self.path(key), f"expected a list, got {_kind(value)}")
        return _List(value, self.path(key))

    def string(self, key: str) -> str:
        value = self._get(key)
        if not isinstance(value, str) or not value.strip():
            raise SurgeryFormatError(self.path(key), f"expected a non-empty string, got {_kind(value)}")
        if len(value.strip()) > MAX_NAME_CHARS:
            raise SurgeryFormatError(
                self.path(key), f"at most {MAX_NAME_CHARS} characters, got {len(value.strip())}"
            )
        return value.strip()

    def integer(self, key: str, limit: Limit) -> int:
        value = self._get(key)
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
            or int(value) != value
        ):
            raise SurgeryFormatError(self.path(key), f"expected an integer, got {_kind(value)}")
        return int(limit.check(value, self.path(key)))

    def number(self, key: str, positive: bool = False, limit: Limit | None = None) -> float:
        value = _as_number(self._get(key), self.path(key))
        if positive and value <= 0:
            raise SurgeryFormatError(self.path(key), f"must be positive, got {value}")
        return limit.check(value, self.path(key)) if limit is not None else value

    def numbers(self, key: str) -> list[float]:
        values = self.items(key).items
        return [_as_number(v, f"{self.path(key)}[{i}]") for i, v in enumerate(values)]

    def transform(self, key: str) -> Array:
        return _as_transform(self._get(key), self.path(key))

    def reject_unknown(self, known: set[str]) -> None:
        unknown = sorted(set(self.data) - known)
        if unknown:
            raise SurgeryFormatError(
                self.path(unknown[0]), f"unknown field; expected one of {sorted(known)}"
            )


class _List:
    def __init__(self, items: list[Any], where: str) -> None:
        self.items = items
        self.where = where

    def obj_at(self, i: int) -> _Obj:
        return _Obj(self.items[i], f"{self.where}[{i}]")


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    return {bool: "a boolean", int: "a number", float: "a number", str: "a string",
            list: "a list", dict: "an object"}.get(type(value), type(value).__name__)


def _as_number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SurgeryFormatError(where, f"expected a number, got {_kind(value)}")
    if not math.isfinite(value):
        raise SurgeryFormatError(where, f"expected a finite number, got {value}")
    return float(value)


def _as_transform(value: Any, where: str) -> Array:
    shape_msg = "expected a 4x4 rigid transform as a list of 4 rows of 4 numbers"
    if not isinstance(value, list) or len(value) != 4:
        raise SurgeryFormatError(where, shape_msg)
    rows = []
    for i, row in enumerate(value):
        if not isinstance(row, list) or len(row) != 4:
            raise SurgeryFormatError(f"{where}[{i}]", shape_msg)
        rows.append([_as_number(v, f"{where}[{i}][{j}]") for j, v in enumerate(row)])
    T = np.array(rows, dtype=np.float64)
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise SurgeryFormatError(f"{where}[3]", f"last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    for i in range(3):
        LIMITS["translation_mm"].check(float(T[i, 3]), f"{where}[{i}][3]")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise SurgeryFormatError(
            where,
            "the upper-left 3x3 block must be a rotation (orthonormal, determinant +1); "
            f"got determinant {np.linalg.det(R):.4f}",
        )
    # Re-orthonormalise so that rounding in the file does not skew later compositions.
    U, _, Vt = np.linalg.svd(R)
    T[:3, :3] = U @ Vt
    return T
