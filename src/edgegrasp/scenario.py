"""The one frozen Scenario that owns a run's configuration and seed (design/STYLE.md section 6).

World W: z up, floor at z = 0; the torso T stands at X_WT (shoulders at 1.0 m). The table top is near
z_B = -0.33 m in the right arm's base. A fixed RGB-D camera C (OpenCV axes) looks down at the grasp
zone from X_WC (eye-to-hand). Randomness for a trial comes from ``np.random.default_rng([seed, ...])``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from edgegrasp.arm.spec import default_arm
from edgegrasp.frames import inv_X, make_X

# 2: CameraSpec.renderer (a format-1 scenario was rendered "supersampled"); 3: Scenario.sensor, .suite
# and ObjectSpec.gloss (formats 1-2 read as the "gaussian" sensor, no suite and matte objects: what they
# were made with); 4: URDF objects (ObjectSpec.urdf, scale, rest_rpy_rad; older formats have none)
SCENARIO_FORMAT = 4
READABLE_SCENARIO_FORMATS = (1, 2, 3, 4)
RENDERERS = ("composite", "supersampled")


def look_at(eye_W: np.ndarray, target_W: np.ndarray, up_W: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """X_WC of an OpenCV camera at eye looking at target (z forward, x right, y down)."""
    z = np.asarray(target_W, float) - np.asarray(eye_W, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_W, float))
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_X(np.column_stack([x, y, z]), np.asarray(eye_W, float))


@dataclass(frozen=True)
class CameraSpec:
    """Ground-truth camera: pinhole K, Brown-Conrady distortion, pose, sensor noise."""

    width_px: int = 640
    height_px: int = 480
    fx_px: float = 600.0
    fy_px: float = 600.0
    cx_px: float = 322.5
    cy_px: float = 236.0
    dist: tuple[float, float, float, float, float] = (-0.12, 0.06, 0.0008, -0.0006, -0.01)  # k1 k2 p1 p2 k3
    eye_W_m: tuple[float, float, float] = (0.78, -0.30, 1.40)
    target_W_m: tuple[float, float, float] = (0.27, -0.30, 0.67)
    near_m: float = 0.05
    far_m: float = 4.0
    supersample: int = 3  # s x s colour samples per pixel (odd: depth at the exact pixel centre)
    # "composite": 1x render, supersampled windows around the objects, the board's print computed
    # exactly (sim/cell.py); "supersampled": every pixel rendered s x s (9x the cost at s = 3)
    renderer: str = "composite"
    colour_noise_std: float = 1.5  # 8-bit levels
    depth_noise_m: tuple[float, float] = (0.0005, 0.0015)  # std = a + b z^2

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def X_WC(self) -> np.ndarray:
        return look_at(np.array(self.eye_W_m), np.array(self.target_W_m))

    @property
    def size_px(self) -> tuple[int, int]:
        return (self.width_px, self.height_px)

    def nominal_K(self) -> np.ndarray:
        """What a datasheet would say: fx = fy = nominal focal, principal point at the image centre."""
        f = round(0.5 * (self.fx_px + self.fy_px), -1)
        return np.array([[f, 0.0, self.width_px / 2], [0.0, f, self.height_px / 2], [0.0, 0.0, 1.0]])


SENSOR_MODELS = ("gaussian", "active_stereo")
SUITE_NAMES = ("easy", "clutter", "shapes", "shapes_tune", "dark", "reflective", "edge", "large")  # edgegrasp.suites


@dataclass(frozen=True)
class SensorSpec:
    """The RGB-D sensor's failure model (sim/sensor.py: the effects, the sources of these numbers).
    "gaussian": colour and depth noise only (camera.colour_noise_std, camera.depth_noise_m), the
    kind world of formats 1-2; "active_stereo": every effect whose flag is on."""

    model: str = "gaussian"
    baseline_m: float = 0.050  # projector / second view along +x_C
    quantise: bool = True
    disparity_step_px: float = 0.125
    dark: bool = True
    min_return: float = 0.06  # albedo (1 - gloss) cos(incidence) (z_ref / z)^2 below this: no depth
    return_ref_z_m: float = 1.0
    specular: bool = True
    specular_half_angle_deg: float = 12.0
    occlusion: bool = True
    grazing: bool = True
    grazing_deg: float = 78.0
    flying: bool = True
    flying_jump_m: float = 0.015
    flying_probability: float = 0.6
    min_range_m: float = 0.28
    max_range_m: float = 3.0
    exposure: bool = True
    exposure_target: float = 0.40  # mean linear signal auto-exposure aims at
    full_well_e: float = 6000.0
    read_noise_e: float = 5.0
    max_exposure_ratio: float = 4.0
    max_gain: float = 16.0
    highlights: bool = True
    highlight_strength: float = 0.8  # peak of the specular lobe at gloss 1 (fraction of white)
    shininess: float = 60.0


@dataclass(frozen=True)
class Lighting:
    direction_W: tuple[float, float, float] = (0.4, 0.3, 1.0)  # towards the light
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 0.55
    diffuse: float = 0.45
    specular: float = 0.05
    shadows: bool = True
    intensity: float = 1.0  # scales the rendered colour (robustness sweeps: 0.3 .. 1.5)


@dataclass(frozen=True)
class TableSpec:
    """Table top centred at centre_B (in the right arm's base frame) with its top face at top_z_B."""

    centre_xy_B_m: tuple[float, float] = (0.37, -0.10)  # near edge at x_B = 0.12, clear of the torso
    size_xy_m: tuple[float, float] = (0.50, 0.80)
    top_z_B_m: float = -0.33
    thickness_m: float = 0.04
    rgba: tuple[float, float, float, float] = (0.62, 0.52, 0.40, 1.0)

    @property
    def box_centre_B_m(self) -> tuple[float, float, float]:
        """The centre of the table top's box (axes along B's) in B."""
        return (self.centre_xy_B_m[0], self.centre_xy_B_m[1], self.top_z_B_m - self.thickness_m / 2)

    @property
    def box_size_m(self) -> tuple[float, float, float]:
        return (self.size_xy_m[0], self.size_xy_m[1], self.thickness_m)


@dataclass(frozen=True)
class ObjectSpec:
    """A box (size = lx, ly, lz), a cylinder (size = diameter, diameter, height) or a URDF object
    (kind "urdf": the file ``urdf`` names, scaled by ``scale``, turned by rest_rpy_rad on the table;
    size = its extents along O's axes, measured from the mesh: edgegrasp/meshes.py) resting on the
    table at xy_B_m (a URDF object's footprint-hull centroid), turned by yaw_rad about z_B."""

    name: str
    kind: str
    size_m: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    xy_B_m: tuple[float, float]
    yaw_rad: float
    gloss: float = 0.0  # 0 matte .. 1 polished metal (sim/sensor.py: highlights, specular and dark returns)
    urdf: str = ""  # kind "urdf": "random_urdfs/N" (pybullet_data's shapes, 0 <= N < 1000) or a .urdf path
    scale: float = 1.0
    rest_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def geometry(self):  # type: ignore[no-untyped-def]
        """meshes.ObjectGeometry of a URDF object (ValueError for a box or cylinder)."""
        from edgegrasp.meshes import object_geometry

        if self.kind != "urdf":
            raise ValueError(f"{self.name}: a {self.kind} has no mesh geometry")
        return object_geometry(self.urdf, self.scale, self.rest_rpy_rad)


@dataclass(frozen=True)
class Scenario:
    seed: int = 0
    camera: CameraSpec = field(default_factory=CameraSpec)
    lighting: Lighting = field(default_factory=Lighting)
    table: TableSpec = field(default_factory=TableSpec)
    torso_W_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    board: str = "chessboard:9x6:0.03"
    board_margin_m: float = 0.02
    calibration_views: int = 20
    handeye_views: int = 18
    board_mount_offset_m: float = 0.06  # eye-to-hand: board plate on the gripper, facing +x_G, clear of the fingers
    objects: tuple[ObjectSpec, ...] = ()
    sensor: SensorSpec = field(default_factory=SensorSpec)
    suite: str = ""  # "": trials placed as scenes.place_objects; else edgegrasp.suites draws them

    @property
    def X_WT(self) -> np.ndarray:
        return make_X(np.eye(3), np.array(self.torso_W_m))

    @property
    def X_WB(self) -> np.ndarray:
        """The right arm's base in W."""
        return self.X_WT @ default_arm("right").X_TB

    @property
    def X_BC(self) -> np.ndarray:
        """Ground truth: the camera in the right arm's base (what hand-eye calibration estimates)."""
        return inv_X(self.X_WB) @ self.camera.X_WC

    @property
    def X_GK(self) -> np.ndarray:
        """Ground truth of the board on the gripper (eye-to-hand): its face looks along +x_G, its centre
        board_mount_offset_m out from the TCP."""
        from edgegrasp.camera.board import BoardSpec
        from edgegrasp.frames import rot_y

        centre = BoardSpec.parse(self.board).object_points().astype(float).mean(axis=0)
        return make_X(rot_y(-math.pi / 2), np.array([self.board_mount_offset_m, 0.0, 0.0])) @ make_X(np.eye(3), -centre)

    def to_json_dict(self) -> dict:
        d = asdict(self)
        d["format"] = SCENARIO_FORMAT
        return d

    @staticmethod
    def from_json_dict(d: dict) -> Scenario:
        """The scenario a JSON object describes (Scenario.to_json_dict's form). Every field is checked
        against its type on the way in: ValueError naming the field (``scenario: camera.fx_px must be a
        number, got 'abc'``); unknown fields are refused, missing ones take their defaults."""
        if not isinstance(d, dict):
            raise ValueError(f"scenario must be a JSON object, not a {type(d).__name__}")
        fmt = d.get("format")
        if fmt not in READABLE_SCENARIO_FORMATS:
            raise ValueError(f"unknown scenario format {fmt!r} (readable: {READABLE_SCENARIO_FORMATS})")
        d = {k: v for k, v in d.items() if k != "format"}
        if fmt == 1 and isinstance(d.get("camera", {}), dict):  # rendered before "composite" existed
            d["camera"] = {"renderer": "supersampled", **d.get("camera", {})}
        parts = {}
        for name, cls in (("camera", CameraSpec), ("lighting", Lighting), ("table", TableSpec), ("sensor", SensorSpec)):
            if name in d:
                parts[name] = _typed(cls, d.pop(name), name)
        objs = d.pop("objects", [])
        if not isinstance(objs, list | tuple):
            raise ValueError(f"scenario: objects must be a list, got {type(objs).__name__}")
        if len(objs) > MAX_OBJECTS:
            raise ValueError(f"scenario: at most {MAX_OBJECTS} objects (each is a simulated body), got {len(objs)}")
        objects = tuple(_typed(ObjectSpec, _measured(o, i), f"objects[{i}]") for i, o in enumerate(objs))
        return _typed(Scenario, d, "scenario", **parts, objects=objects)

    def to_json(self) -> str:
        return json.dumps(self.to_json_dict(), sort_keys=True)

    def memory_estimate_bytes(self) -> int:
        """Peak memory of a run of this scenario, roughly: the supersampled render buffers (colour, depth
        and segmentation, 4 bytes each per sample), a frame's rgb + depth + noise work arrays, and every
        calibration view's grey image held for calibration, plus the ~400 MB the libraries take."""
        c = self.camera
        pixels = c.width_px * c.height_px
        samples = c.supersample**2 if c.renderer == "supersampled" else 2  # composite: 1x + object windows
        render = pixels * samples * 12 * 2  # PyBullet's buffers and our copy of them
        frame = pixels * (3 + 4) * 6
        views = pixels * max(self.calibration_views, self.handeye_views)
        return int(render + frame + views + 400e6)

    def validate(self) -> Scenario:
        """ValueError naming the first field that makes no sense; returns self. Upper bounds say why."""
        from edgegrasp.camera.board import BoardSpec

        _all_finite(self, "")
        c = self.camera
        side = MAX_CAMERA_SIDE_PX
        checks = [
            (0 <= self.seed < 2**63, f"seed must be within 0 .. 2**63 - 1, got {self.seed}"),
            (16 <= c.width_px <= side and 16 <= c.height_px <= side,
             f"camera size must be within 16 .. {side} px a side (rendered on the CPU), got "
             f"{c.width_px}x{c.height_px}"),
            (c.fx_px > 0 and c.fy_px > 0, "camera focal lengths must be positive"),
            (0 <= c.cx_px < c.width_px and 0 <= c.cy_px < c.height_px, "camera principal point outside the image"),
            (1 <= c.supersample <= MAX_SUPERSAMPLE and c.supersample % 2 == 1,
             f"camera supersample must be an odd integer within 1 .. {MAX_SUPERSAMPLE} (render cost grows with "
             "its square)"),
            (c.renderer in RENDERERS, f"camera renderer must be one of {', '.join(RENDERERS)}, got {c.renderer!r}"),
            (0 < c.near_m < c.far_m <= 100, "camera near/far clip planes must satisfy 0 < near < far <= 100 m"),
            (math.dist(c.eye_W_m, c.target_W_m) > 0.01, "camera eye and target must be at least 1 cm apart"),
            (min(c.colour_noise_std, *c.depth_noise_m) >= 0, "camera noise levels must be non-negative"),
            (0 < self.lighting.intensity <= 10, "lighting intensity must be within (0, 10]"),
            (math.hypot(*self.lighting.direction_W) > 0, "lighting direction must not be zero"),
            (4 <= self.calibration_views <= MAX_VIEWS,
             f"calibration_views must be within 4 .. {MAX_VIEWS} (each is rendered and held for calibration)"),
            (3 <= self.handeye_views <= MAX_VIEWS, f"handeye_views must be within 3 .. {MAX_VIEWS}"),
            (all(0 < v <= 5 for v in self.table.size_xy_m), "table size must be within (0, 5] m"),
            (0 < self.table.thickness_m <= 1, "table thickness must be within (0, 1] m"),
            (self.board_margin_m >= 0, "board_margin_m must be non-negative"),
            (self.sensor.model in SENSOR_MODELS,
             f"sensor model must be one of {', '.join(SENSOR_MODELS)}, got {self.sensor.model!r}"),
            (0 < self.sensor.baseline_m <= 1 and 0 < self.sensor.disparity_step_px <= 4,
             "sensor baseline must be within (0, 1] m and its disparity step within (0, 4] px"),
            (0 < self.sensor.min_range_m < self.sensor.max_range_m, "sensor range must satisfy 0 < min < max"),
            (0 <= self.sensor.flying_probability <= 1, "sensor flying_probability must be within [0, 1]"),
            (self.suite in ("", *SUITE_NAMES),
             f"unknown suite {self.suite!r}; expected one of {', '.join(SUITE_NAMES)}"),
            (min(self.sensor.full_well_e, self.sensor.exposure_target, self.sensor.max_exposure_ratio,
                 self.sensor.max_gain) > 0 and self.sensor.read_noise_e >= 0,
             "sensor exposure settings must be positive (read noise non-negative)"),
        ]  # fmt: skip
        for ok, msg in checks:
            if not ok:
                raise ValueError(f"scenario: {msg}")
        _colour(self.table.rgba, "table.rgba")
        _colour(self.lighting.colour, "lighting.colour")
        BoardSpec.parse(self.board)
        names = set()
        for i, o in enumerate(self.objects):
            where = f"objects[{i}] {o.name!r}"
            if not _NAME.match(o.name):
                why = "a name is 1-64 letters, digits, '_', '-' or '.', not starting with '.'"
                raise ValueError(f"scenario: {where}: {why}")
            if o.name in names:
                raise ValueError(f"scenario: {where}: the name is used twice")
            names.add(o.name)
            if o.kind == "urdf":
                _check_urdf_object(o, where)
            elif o.kind not in ("box", "cylinder"):
                raise ValueError(f"scenario: {where}: kind must be box, cylinder or urdf, got {o.kind!r}")
            if not all(0.005 <= v <= 1.0 for v in o.size_m):
                raise ValueError(f"scenario: {where}: sides must be within 5 mm .. 1 m, got {list(o.size_m)}")
            _colour(o.rgba, f"{where} rgba")
            if not 0 <= o.gloss <= 1:
                raise ValueError(f"scenario: {where}: gloss must be within [0, 1], got {o.gloss}")
        return self


def available_memory_bytes() -> int | None:
    """MemAvailable from /proc/meminfo (None where there is none)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_memory(scenario: Scenario) -> int:
    """The scenario's memory estimate (bytes); ValueError when it exceeds the memory available now."""
    need = scenario.memory_estimate_bytes()
    have = available_memory_bytes()
    if have is not None and need > have:
        raise ValueError(
            f"scenario: a run needs about {need / 1e9:.1f} GB (camera {scenario.camera.width_px}x"
            f"{scenario.camera.height_px} px, supersample {scenario.camera.supersample}), {have / 1e9:.1f} GB are free"
        )
    return need


MAX_CAMERA_SIDE_PX = 4096
MAX_SUPERSAMPLE = 7
MAX_VIEWS = 200
MAX_OBJECTS = 30
_NAME = re.compile(r"^(?!\.)[A-Za-z0-9_.-]{1,64}$")


def _measured(o: object, i: int) -> object:
    """An object's JSON with a URDF object's size_m measured from its mesh when the file gives none."""
    if not isinstance(o, dict) or o.get("kind") != "urdf" or "size_m" in o:
        return o
    from edgegrasp.meshes import object_geometry

    rest = o.get("rest_rpy_rad", (0.0, 0.0, 0.0))
    try:
        g = object_geometry(str(o.get("urdf", "")), float(o.get("scale", 1.0)), tuple(float(v) for v in rest))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"scenario: objects[{i}]: {exc}"[:300]) from None
    return {**o, "size_m": list(g.size_m)}


def _check_urdf_object(o: ObjectSpec, where: str) -> None:
    """ValueError unless the URDF object's file reads, its scale is sane and size_m is its mesh's."""
    if not 0 < o.scale <= 100:
        raise ValueError(f"scenario: {where}: scale must be within (0, 100], got {o.scale}")
    try:
        g = o.geometry()
    except ValueError as exc:
        raise ValueError(f"scenario: {where}: {exc}"[:300]) from None
    if max(abs(a - b) for a, b in zip(g.size_m, o.size_m, strict=True)) > 1e-4:
        raise ValueError(f"scenario: {where}: size_m {list(o.size_m)} is not its mesh's "
                         f"{[round(v, 4) for v in g.size_m]} (leave size_m out to have it measured)")  # fmt: skip


def _colour(rgba: tuple[float, ...], where: str) -> None:
    if not all(0.0 <= v <= 1.0 for v in rgba):
        raise ValueError(f"scenario: {where} components must be within 0 .. 1, got {list(rgba)}")


def _all_finite(obj: object, where: str) -> None:
    """ValueError naming the first NaN or infinite number in a (nested) scenario record."""
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            _all_finite(getattr(obj, f.name), f"{where}.{f.name}")
    elif isinstance(obj, tuple | list):
        for i, v in enumerate(obj):
            _all_finite(v, f"{where}[{i}]")
    elif isinstance(obj, float) and not math.isfinite(obj):
        raise ValueError(f"scenario: {where.lstrip('.')} must be a finite number, got {obj}")


_SCALARS = {"int": int, "float": float, "bool": bool, "str": str}


def _coerce(value: object, annotation: str, where: str) -> object:
    """value checked against a field annotation ("float", "tuple[float, float]", ...)."""
    if annotation in _SCALARS:
        want = _SCALARS[annotation]
        if want is float and isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if want is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if want in (bool, str) and isinstance(value, want):
            return value
        kind = "a number" if want is float else f"an {want.__name__}" if want is int else f"a {want.__name__}"
        raise ValueError(f"scenario: {where} must be {kind}, got {value!r}"[:200])
    if annotation.startswith("tuple[") and annotation.endswith("]"):
        items = [a.strip() for a in annotation[6:-1].split(",")]
        if not isinstance(value, list | tuple) or len(value) != len(items):
            raise ValueError(f"scenario: {where} must be a list of {len(items)} numbers, got {value!r}"[:200])
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, items, strict=True)))
    raise TypeError(f"no coercion for {annotation}")  # a field type this module does not know: a bug here


def _typed(cls, d: object, where: str, **given: object):  # type: ignore[no-untyped-def]
    """cls(**d) with every field of d checked against its annotation (see _coerce); ``given`` are
    fields already built (nested records)."""
    if not isinstance(d, dict):
        raise ValueError(f"scenario: {where} must be an object, got {type(d).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - set(fields))
    if unknown:
        raise ValueError(f"scenario: {where} has no field {unknown[0]!r} (has: {', '.join(fields)})"[:300])
    kwargs = dict(given)
    for name, f in fields.items():
        if name in given:
            continue
        if name in d:
            kwargs[name] = _coerce(d[name], str(f.type), f"{where}.{name}" if where != "scenario" else name)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ValueError(f"scenario: {where} lacks the field {name!r}")
    return cls(**kwargs)


def load_scenario(path: str | Path) -> Scenario:
    """A scenario JSON file (Scenario.to_json; a run's meta/info.json 'scenario' has the same form),
    validated; ValueError with one line naming the problem."""
    p = Path(path)
    try:
        d = json.loads(p.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise ValueError(f"scenario file {p} does not exist") from None
    except OSError as exc:
        raise ValueError(f"cannot read scenario file {p}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ValueError(f"scenario file {p} is not a UTF-8 JSON file") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"scenario file {p} is not JSON: {exc}") from None
    if isinstance(d, dict) and "scenario" in d and "format_version" in d:
        d = d["scenario"]  # a run's meta/info.json
    try:
        return Scenario.from_json_dict(d).validate()
    except ValueError as exc:
        raise ValueError(f"scenario file {p}: {exc}") from None
