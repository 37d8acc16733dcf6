"""The cell, typed: config/cell.yaml loaded and validated once (numpy + PyYAML, no ROS).

Every package builds what it needs from a ``CellConfig``: perception its fusion settings and
cameras, the driver its workspace limits and speeds, the policy server the limits its answers
must respect, the simulator the stage, clay, gripper and camera model. No other module opens
cell.yaml. Unknown keys and out-of-range values are errors that name the key
(``CellConfigError: cell.yaml: workspace.max_speed: must be > 0, got -1.0``).

Units are REP 103 (metres, radians) and every pose is in the robot base frame. Camera
extrinsics are base <- camera optical frame (z forward, x right, y down); a refined set from
``sculpt-calibrate`` (an extrinsics file, ``save_extrinsics``) overrides the cell's.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import schema
from .conventions import GRASP_FIELDS, GRASP_UNITS, wrap_yaw, yaw_from_hand_rotation
from .paths import config_path
from .schema import RGB, ColourRanges, OptFloat, OptVec3, Range, Vec2, Vec3  # noqa: F401
from .transforms import make_transform, matrix_to_quaternion, transform_from_config


class CellConfigError(schema.ConfigError):
    """The cell config is malformed; the message names the file and the key."""


class GraspRejected(ValueError):
    """A grasp breaks a workspace limit (the message names it)."""


# A policy whose normaliser spans the workspace lands on its edge up to float rounding
# (0.6800000000000002); a micrometre/microradian is no motion anyone can see.
LIMIT_TOLERANCE = 1e-6


# Values are parsed by sculpt_core.schema, keyed by each field's annotation.
def _build(cls, data, key: str):
    return schema.build(cls, data, key, CellConfigError)


def _parse(kind: str, value, key: str):
    return schema.parse(kind, value, key, CellConfigError)


def _positive(key, **values):
    for name, v in values.items():
        if not v > 0:
            raise CellConfigError(f"{key}.{name}: must be > 0, got {v}")


# --- sections ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Stage:
    """The elevated stage the clay is fixed to."""

    centre: Vec2                  # xy of the stage centre
    top_z: float                  # height of the stage top
    half_size: Vec2               # half extent of the stage top in x and y
    colour: RGB = (150, 150, 155)

    def check(self, key):
        _positive(key, **{"half_size[0]": self.half_size[0], "half_size[1]": self.half_size[1]})

    @property
    def centre_xy(self) -> np.ndarray:
        return np.asarray(self.centre, np.float64)


@dataclass(frozen=True)
class Clay:
    """The default block (simulator) and the clay's colour."""

    size: Vec3
    colour: RGB = (55, 150, 70)

    def check(self, key):
        _positive(key, **{f"size[{i}]": s for i, s in enumerate(self.size)})


@dataclass(frozen=True)
class Gripper:
    """A Franka hand with flat fingertips; the grasp point is the fingertip midpoint."""

    max_opening: float            # fingertip distance when fully open
    pad_width: float              # fingertip extent along the finger plane
    pad_height: float             # fingertip height, centred on the fingertip midpoint
    finger_thickness: float       # fingertip extent along the closing axis
    # Fingertip midpoint in the flange frame (the robot's end-effector / TCP setting).
    tcp_from_flange: Vec3 = (0.0, 0.0, 0.1034)
    colour: RGB = (40, 40, 40)

    def check(self, key):
        _positive(key, max_opening=self.max_opening, pad_width=self.pad_width,
                  pad_height=self.pad_height, finger_thickness=self.finger_thickness)


@dataclass(frozen=True)
class Workspace:
    """Limits every grasp must respect (the driver and the policy server refuse, never clamp,
    a grasp outside them), and the speeds and timings of the grasp primitive."""

    x: Range
    y: Range
    z: Range                      # fingertip midpoint; the pad bottom must stay above the stage
    width: Range
    yaw: Range
    clearance: float = 0.08       # approach height above the grasp z
    max_speed: float = 0.10       # m/s, Cartesian
    max_gripper_speed: float = 0.05   # m/s, fingers
    hold_time: float = 1.0        # s, squeeze hold
    floor_margin: float = 0.001   # m: the pad bottom never comes closer to the stage top

    def check(self, key):
        _positive(key, clearance=self.clearance, max_speed=self.max_speed,
                  max_gripper_speed=self.max_gripper_speed)
        if self.hold_time < 0:
            raise CellConfigError(f"{key}.hold_time: must be >= 0, got {self.hold_time}")
        if self.floor_margin < 0:
            raise CellConfigError(f"{key}.floor_margin: must be >= 0, got {self.floor_margin}")
        if self.width[0] < 0:
            raise CellConfigError(f"{key}.width: must be >= 0, got {list(self.width)}")
        half_pi = math.pi / 2 + LIMIT_TOLERANCE
        if self.yaw[0] < -half_pi or self.yaw[1] > half_pi:
            raise CellConfigError(f"{key}.yaw: within [-pi/2, pi/2] (the gripper's half-turn "
                                  f"symmetry), got {list(self.yaw)}")

    def check_grasp(self, grasp) -> np.ndarray:
        """The grasp as a 5-vector with yaw wrapped, or GraspRejected naming the broken limit."""
        g = np.array(grasp, dtype=np.float64).reshape(-1)
        if g.size != 5:
            raise GraspRejected(f"a grasp has 5 values (x, y, z, yaw, width), got {g.size}")
        if not np.isfinite(g).all():
            raise GraspRejected(f"grasp has non-finite values: {g.tolist()}")
        g[3] = wrap_yaw(g[3])
        for i, (name, unit) in enumerate(zip(GRASP_FIELDS, GRASP_UNITS)):
            lo, hi = getattr(self, name)
            if not lo - LIMIT_TOLERANCE <= g[i] <= hi + LIMIT_TOLERANCE:
                raise GraspRejected(f"grasp {name}={g[i]:.4f} {unit} outside the workspace "
                                    f"limit [{lo:.4f}, {hi:.4f}]")
        return g


@dataclass(frozen=True)
class CameraModel:
    """Depth intrinsics and the error model of a RealSense D415 (simulator and benchmarks)."""

    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 320.0
    cy: float = 240.0
    min_range: float = 0.16
    max_range: float = 3.0
    noise_at_1m: float = 0.002    # depth noise std at 1 m, growing with range squared
    grazing_dropout_deg: float = 75.0

    def check(self, key):
        _positive(key, width=self.width, height=self.height, fx=self.fx, fy=self.fy,
                  max_range=self.max_range)
        if not 0 <= self.min_range < self.max_range:
            raise CellConfigError(f"{key}.min_range: in [0, max_range), got {self.min_range}")


@dataclass(frozen=True, eq=False)
class Camera:
    name: str
    topic: str
    frame_id: str
    base_from_camera: np.ndarray      # 4x4, base <- camera optical frame

    @classmethod
    def from_dict(cls, d, key: str) -> "Camera":
        if not isinstance(d, dict):
            raise CellConfigError(f"{key}: expected a mapping, got {d!r}")
        unknown = sorted(set(d) - {"name", "topic", "frame_id", "extrinsics"})
        if unknown:
            raise CellConfigError(f"{key}.{unknown[0]}: unknown key "
                                  "(known: name, topic, frame_id, extrinsics)")
        for name in ("name", "topic", "frame_id", "extrinsics"):
            if name not in d:
                raise CellConfigError(f"{key}.{name}: missing")
        try:
            t = transform_from_config(d["extrinsics"])
        except (ValueError, TypeError, KeyError) as exc:
            raise CellConfigError(f"{key}.extrinsics: {exc}") from None
        return cls(_parse("str", d["name"], f"{key}.name"),
                   _parse("str", d["topic"], f"{key}.topic"),
                   _parse("str", d["frame_id"], f"{key}.frame_id"), t)


# --- fusion settings (perception's pipeline, steps in sculpt_perception.fusion) -------------
@dataclass(frozen=True)
class CropConfig:
    box_min: Vec3 = (-np.inf, -np.inf, -np.inf)
    box_max: Vec3 = (np.inf, np.inf, np.inf)
    sphere_centre: OptVec3 = None
    sphere_radius: OptFloat = None
    z_above: OptFloat = None          # stage top: keep z > z_above + margin
    z_margin: float = 0.002

    def check(self, key):
        if any(lo > hi for lo, hi in zip(self.box_min, self.box_max)):
            raise CellConfigError(f"{key}.box_min: must be <= box_max")
        if (self.sphere_centre is None) != (self.sphere_radius is None):
            raise CellConfigError(f"{key}.sphere_radius: give sphere_centre and sphere_radius "
                                  "together")
        if self.sphere_radius is not None:
            _positive(key, sphere_radius=self.sphere_radius)


COLOUR_CHANNELS = {"lab": ("L", "a", "b"), "hsv": ("h", "s", "v")}


@dataclass(frozen=True)
class ColourConfig:
    """Keep a point when every channel lies in its [min, max] (None = unbounded). Default:
    green clay in CIELAB, a* < -5 and b* > -5, as the published reference code."""

    space: str = "lab"
    ranges: ColourRanges = field(default_factory=lambda: {"a": (None, -5.0), "b": (-5.0, None)})

    def check(self, key):
        if self.space not in COLOUR_CHANNELS:
            raise CellConfigError(f"{key}.space: 'lab' or 'hsv', got {self.space!r}")
        for name in self.ranges:
            if name not in COLOUR_CHANNELS[self.space]:
                raise CellConfigError(f"{key}.ranges.{name}: not a channel of {self.space} "
                                      f"{COLOUR_CHANNELS[self.space]}")


@dataclass(frozen=True)
class OutlierConfig:
    """Statistical outlier removal: ``grid`` (local density, O(N)) or ``knn`` (the open3d /
    reference rule); see sculpt_perception.fusion."""

    before_colour: bool = False
    after_colour: bool = True
    method: str = "grid"
    neighbours: int = 20
    std_ratio: float = 2.0
    cell: float = 0.004
    min_density: int = 8
    relative_density: float = 0.1

    def check(self, key):
        if self.method not in ("grid", "knn"):
            raise CellConfigError(f"{key}.method: 'grid' or 'knn', got {self.method!r}")
        _positive(key, neighbours=self.neighbours, std_ratio=self.std_ratio, cell=self.cell)


@dataclass(frozen=True)
class BasePlaneConfig:
    enabled: bool = True
    z: OptFloat = None                # default: crop.z_above (the stage top)
    spacing: float = 0.003            # grid spacing of the synthesised base (m)
    footprint_cell: float = 0.004     # occupancy grid cell for the clay footprint (m)
    closing_cells: int = 1            # morphological closing of the footprint, in cells

    def check(self, key):
        _positive(key, spacing=self.spacing, footprint_cell=self.footprint_cell)
        if self.closing_cells < 0:
            raise CellConfigError(f"{key}.closing_cells: must be >= 0")


@dataclass(frozen=True)
class DownsampleConfig:
    points: int = 2048                # the clay cloud's size: what the policy is handed
    method: str = "fps"               # "fps" (fpsample) or "uniform" (without replacement)
    seed: int = 0
    when_too_few: str = "upsample"    # "upsample": repeat points and warn; "refuse": raise
    # FPS over a uniform random subset of at most this many points: 4x oversampling keeps
    # FPS's even coverage and cuts its cost (13 ms -> 3 ms for 44k clay points here).
    fps_candidates: int = 8192

    def check(self, key):
        _positive(key, points=self.points)
        if self.method not in ("fps", "uniform"):
            raise CellConfigError(f"{key}.method: 'fps' or 'uniform', got {self.method!r}")
        if self.when_too_few not in ("upsample", "refuse"):
            raise CellConfigError(f"{key}.when_too_few: 'upsample' or 'refuse', "
                                  f"got {self.when_too_few!r}")


@dataclass(frozen=True)
class FusionSettings:
    crop: CropConfig = field(default_factory=CropConfig)
    colour: ColourConfig = field(default_factory=ColourConfig)
    outliers: OutlierConfig = field(default_factory=OutlierConfig)
    base_plane: BasePlaneConfig = field(default_factory=BasePlaneConfig)
    downsample: DownsampleConfig = field(default_factory=DownsampleConfig)
    min_clay_points: int = 64

    SECTIONS = {"crop": CropConfig, "colour": ColourConfig, "outliers": OutlierConfig,
                "base_plane": BasePlaneConfig, "downsample": DownsampleConfig}

    @classmethod
    def from_dict(cls, d, key: str) -> "FusionSettings":
        if d is not None and not isinstance(d, dict):
            raise CellConfigError(f"{key}: expected a mapping, got {d!r}")
        d = dict(d or {})
        unknown = sorted(set(d) - set(cls.SECTIONS) - {"min_clay_points"})
        if unknown:
            raise CellConfigError(f"{key}.{unknown[0]}: unknown key (known: "
                                  f"{', '.join(cls.SECTIONS)}, min_clay_points)")
        parts = {name: _build(kind, d.get(name), f"{key}.{name}")
                 for name, kind in cls.SECTIONS.items()}
        n = _parse("int", d.get("min_clay_points", 64), f"{key}.min_clay_points")
        if n < 1:
            raise CellConfigError(f"{key}.min_clay_points: must be >= 1")
        return cls(**parts, min_clay_points=n)


# --- the cell --------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CellConfig:
    base_frame: str
    stage: Stage
    clay: Clay
    gripper: Gripper
    workspace: Workspace
    observation_pose: tuple           # xyz of the fingertip midpoint while the cameras look
    camera_model: CameraModel
    cameras: tuple                    # of Camera
    fusion: FusionSettings
    source: str = "cell config"

    KEYS = ("base_frame", "stage", "clay", "gripper", "workspace", "observation_pose",
            "camera_model", "cameras", "fusion")

    @classmethod
    def from_dict(cls, raw, source: str = "cell config") -> "CellConfig":
        if not isinstance(raw, dict):
            raise CellConfigError(f"{source}: expected a mapping at the top level")
        unknown = sorted(set(raw) - set(cls.KEYS))
        if unknown:
            raise CellConfigError(f"{source}: {unknown[0]}: unknown key (known: "
                                  f"{', '.join(cls.KEYS)})")
        for name in ("base_frame", "stage", "gripper", "workspace", "observation_pose",
                     "cameras", "clay"):
            if name not in raw:
                raise CellConfigError(f"{source}: {name}: missing")
        try:
            cams = raw["cameras"]
            if not isinstance(cams, list) or not cams:
                raise CellConfigError("cameras: expected a non-empty list")
            cameras = tuple(Camera.from_dict(c, f"cameras[{i}]") for i, c in enumerate(cams))
            names = [c.name for c in cameras]
            if len(set(names)) != len(names):
                raise CellConfigError(f"cameras: names must be unique, got {names}")
            cell = cls(base_frame=_parse("str", raw["base_frame"], "base_frame"),
                       stage=_build(Stage, raw["stage"], "stage"),
                       clay=_build(Clay, raw["clay"], "clay"),
                       gripper=_build(Gripper, raw["gripper"], "gripper"),
                       workspace=_build(Workspace, raw["workspace"], "workspace"),
                       observation_pose=_parse("Vec3", raw["observation_pose"],
                                                               "observation_pose"),
                       camera_model=_build(CameraModel, raw.get("camera_model"),
                                           "camera_model"),
                       cameras=cameras,
                       fusion=FusionSettings.from_dict(raw.get("fusion"), "fusion"),
                       source=source)
            cell._check_across()
        except CellConfigError as exc:
            raise CellConfigError(f"{source}: {exc}") from None
        return cell

    def _check_across(self) -> None:
        w, g = self.workspace, self.gripper
        if w.width[1] > g.max_opening + LIMIT_TOLERANCE:
            raise CellConfigError(f"workspace.width: the maximum {w.width[1]} is more than "
                                  f"gripper.max_opening {g.max_opening}")
        if self.observation_pose[2] < w.z[1] + w.clearance:
            raise CellConfigError(f"observation_pose: z {self.observation_pose[2]} is below the "
                                  f"highest approach (workspace.z max + clearance = "
                                  f"{w.z[1] + w.clearance:.3f})")
        if w.z[0] < self.z_floor - LIMIT_TOLERANCE:
            raise CellConfigError(
                f"workspace.z: the lowest grasp puts the pad bottom at "
                f"{w.z[0] - g.pad_height / 2:.4f} m, less than workspace.floor_margin "
                f"{w.floor_margin} above the stage top {self.stage.top_z}")

    # --- views --------------------------------------------------------------------------
    def camera(self, name: str) -> Camera:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise KeyError(f"no camera named {name!r} in {self.source} "
                       f"(cameras: {[c.name for c in self.cameras]})")

    def with_extrinsics(self, extrinsics: dict) -> "CellConfig":
        """A copy whose named cameras have these base <- camera transforms."""
        for name in extrinsics:
            self.camera(name)
        cams = tuple(replace(c, base_from_camera=np.asarray(extrinsics[c.name], np.float64))
                     if c.name in extrinsics else c for c in self.cameras)
        return replace(self, cameras=cams)

    def with_camera_model(self, **changes) -> "CellConfig":
        model = replace(self.camera_model, **changes)
        model.check("camera_model")
        return replace(self, camera_model=model)

    @property
    def z_floor(self) -> float:
        """The lowest fingertip-midpoint z any motion may reach: the pad bottom a floor margin
        above the stage top."""
        return self.stage.top_z + self.gripper.pad_height / 2 + self.workspace.floor_margin

    @property
    def observation_pose_with_yaw(self) -> tuple:
        """x, y, z of the observation pose and the closing yaw of the hand there: the home
        orientation (hand rotation 0, the wrist unwound)."""
        return (*self.observation_pose, float(yaw_from_hand_rotation(0.0)))


def load_cell(path: str | os.PathLike = "cell.yaml", extrinsics_file: str = "") -> CellConfig:
    """The cell config (config/cell.yaml by default; relative paths are looked up in the
    working directory, then in config/), with the extrinsics of ``extrinsics_file`` (written
    by ``sculpt-calibrate``) over the cell's, when given."""
    cell = CellConfig.from_dict(load_cell_dict(path), source=str(Path(path).name))
    if extrinsics_file:
        cell = cell.with_extrinsics(load_extrinsics(extrinsics_file))
    return cell


def load_cell_dict(path: str | os.PathLike = "cell.yaml") -> dict:
    """The raw mapping of a cell YAML (for tools and tests that derive variations of it)."""
    import yaml
    resolved = config_path(path)
    try:
        with open(resolved) as f:
            return yaml.safe_load(f)
    except FileNotFoundError:
        raise CellConfigError(f"no cell config at {resolved}") from None
    except yaml.YAMLError as exc:
        raise CellConfigError(f"{resolved}: not valid YAML: {exc}") from None


def save_extrinsics(path, extrinsics: dict) -> None:
    """Write {camera: 4x4 base <- camera} as position + quaternion (atomically)."""
    import yaml
    cams = []
    for name, t in extrinsics.items():
        t = np.asarray(t, np.float64)
        cams.append({"name": name, "extrinsics": {
            "position": [round(float(v), 6) for v in t[:3, 3]],
            "orientation": [round(float(v), 8) for v in matrix_to_quaternion(t[:3, :3])]}})
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(yaml.safe_dump({"cameras": cams}, sort_keys=False))
    tmp.replace(path)


def load_extrinsics(path) -> dict:
    """{camera: 4x4} from an extrinsics file."""
    raw = load_cell_dict(path)
    try:
        return {c["name"]: transform_from_config(c["extrinsics"]) for c in raw["cameras"]}
    except (KeyError, TypeError, ValueError) as exc:
        raise CellConfigError(f"{path}: not an extrinsics file ({exc})") from None


__all__ = ["CellConfig", "CellConfigError", "GraspRejected", "load_cell", "load_cell_dict",
           "save_extrinsics", "load_extrinsics", "make_transform", "LIMIT_TOLERANCE"]
