"""sensor_msgs/PointCloud2 <-> numpy, vectorised.

Decoding reads the message buffer through a structured numpy view (np.frombuffer), so a
307,200-point RealSense cloud decodes without any per-point Python.

Decoding takes any little-endian layout (fields in any order, padding, row padding). Two
layouts are written:
- ``arrays_to_cloud`` (our own clouds: fused, goals): ``x, y, z`` float32 at offsets 0, 4, 8
  and, when colour is given, ``rgb`` at offset 12 as a float32 whose bytes are b, g, r, 0 (the
  uint32 0x00RRGGBB reinterpreted), point_step 16;
- ``realsense_cloud`` (what a camera publishes, sculpt_core.realsense): rgb at offset 16,
  point_step 20, organised clouds with invalid depth as (0, 0, 0) (or NaN, as an option).
``cloud_to_arrays`` drops both kinds of invalid point (non-finite and exactly (0, 0, 0): no
real point sits at a camera's optical centre, nor is one of our base-frame clouds there).
A cloud that declares a field name twice is refused: which of the two a reader would take is
undefined.
"""
from __future__ import annotations

import array
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import PointCloud2, PointField

# sensor_msgs/PointField datatype -> numpy little-endian type.
_POINTFIELD_DTYPES = {
    PointField.INT8: "i1", PointField.UINT8: "u1",
    PointField.INT16: "<i2", PointField.UINT16: "<u2",
    PointField.INT32: "<i4", PointField.UINT32: "<u4",
    PointField.FLOAT32: "<f4", PointField.FLOAT64: "<f8",
}


@dataclass
class CloudArrays:
    """A decoded cloud: finite points only."""

    xyz: np.ndarray            # (N, 3) float32, metres
    rgb: np.ndarray | None     # (N, 3) uint8 (r, g, b), or None when the cloud has no colour
    frame_id: str
    stamp_ns: int              # header stamp in nanoseconds


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _field_dtype(msg: PointCloud2, name: str, allowed: tuple[int, ...], required: bool):
    fields = [f for f in msg.fields if f.name == name]
    if not fields:
        if required:
            have = ", ".join(f.name for f in msg.fields) or "none"
            raise ValueError(f"PointCloud2 has no '{name}' field (fields: {have})")
        return None
    field = fields[0]
    if field.datatype not in allowed:
        raise ValueError(
            f"PointCloud2 field '{name}' has datatype {field.datatype}; expected one of {allowed}")
    if field.count != 1:
        raise ValueError(f"PointCloud2 field '{name}' has count {field.count}; expected 1")
    size = np.dtype(_POINTFIELD_DTYPES[field.datatype]).itemsize
    if field.offset + size > msg.point_step:
        raise ValueError(
            f"PointCloud2 field '{name}' at offset {field.offset} does not fit in "
            f"point_step {msg.point_step}")
    return field


def point_records(msg: PointCloud2, names: dict[str, str]) -> np.ndarray:
    """Structured (height*width,) view of the named fields; ``names`` maps field -> numpy type."""
    if msg.is_bigendian:
        raise ValueError("PointCloud2 is big-endian; only little-endian clouds are supported")
    width, height, step = int(msg.width), int(msg.height), int(msg.point_step)
    if step <= 0 and width * height > 0:
        raise ValueError(f"PointCloud2 point_step is {step}")
    if msg.row_step < width * step:
        raise ValueError(
            f"PointCloud2 row_step {msg.row_step} is smaller than width*point_step "
            f"{width}*{step}={width * step}")
    data = np.frombuffer(msg.data, dtype=np.uint8)
    needed = int(msg.row_step) * height
    if data.size < needed:
        raise ValueError(
            f"PointCloud2 data holds {data.size} bytes; row_step*height needs {needed}")
    offsets = {f.name: f.offset for f in msg.fields}
    dtype = np.dtype({"names": list(names), "formats": list(names.values()),
                      "offsets": [offsets[n] for n in names], "itemsize": step})
    if width * height == 0:
        return np.zeros(0, dtype=dtype)
    if msg.row_step == width * step:
        return np.frombuffer(data[:needed], dtype=dtype)
    # Padded rows: drop the padding, then view.
    rows = data[:needed].reshape(height, int(msg.row_step))[:, : width * step]
    return np.ascontiguousarray(rows).view(dtype).reshape(-1)


def check_unique_fields(msg: PointCloud2) -> None:
    seen = set()
    for f in msg.fields:
        if f.name in seen:
            raise ValueError(f"PointCloud2 declares the field '{f.name}' more than once")
        seen.add(f.name)


def _layout(msg: PointCloud2, with_rgb: bool):
    """(records view, xyz fields, rgb field or None): every check of the layout, no copy."""
    check_unique_fields(msg)
    fields = {axis: _field_dtype(msg, axis, (PointField.FLOAT32,), required=True)
              for axis in "xyz"}
    rgb_field = _field_dtype(msg, "rgb", (PointField.FLOAT32, PointField.UINT32),
                             required=False) if with_rgb else None
    names = {"x": "<f4", "y": "<f4", "z": "<f4"}
    if rgb_field is not None:
        names["rgb"] = "<u4"
    return point_records(msg, names), fields, rgb_field


def check_layout(msg: PointCloud2, with_rgb: bool = True) -> None:
    """ValueError if ``decode_points`` would refuse the cloud; microseconds, as nothing is
    copied (a node can validate every cloud on arrival and decode only those it uses)."""
    _layout(msg, with_rgb)


def decode_points(msg: PointCloud2, with_rgb: bool = True
                  ) -> tuple[np.ndarray, np.ndarray | None]:
    """x, y, z as (N, 3) float32 and rgb as (N, 3) uint8 (or None), invalid points kept.

    For pipelines that filter anyway (a crop drops NaN, as every comparison with NaN is
    false): they save the compaction pass. Validation is the same as ``cloud_to_arrays``.
    """
    records, fields, rgb_field = _layout(msg, with_rgb)
    ox = fields["x"].offset
    step = int(msg.point_step)
    if step % 4 == 0 and ox % 4 == 0 and fields["y"].offset == ox + 4 \
            and fields["z"].offset == ox + 8 and records.size:
        # The realsense-ros layout: x, y, z adjacent; one strided copy of a float32 view.
        words = records.view(np.uint8).reshape(-1, step).view("<f4")
        xyz = np.ascontiguousarray(words[:, ox // 4: ox // 4 + 3])
    else:
        xyz = np.empty((records.size, 3), dtype=np.float32)
        xyz[:, 0], xyz[:, 1], xyz[:, 2] = records["x"], records["y"], records["z"]
    rgb = None
    if rgb_field is not None:
        # Packed 0x00RRGGBB little-endian: bytes b, g, r at offset, offset+1, offset+2.
        raw = records.view(np.uint8).reshape(-1, step)
        o = rgb_field.offset
        rgb = np.ascontiguousarray(raw[:, o: o + 3][:, ::-1])
    return xyz, rgb


def finite_mask(xyz: np.ndarray) -> np.ndarray:
    """True where x, y and z are all finite (NaN and inf propagate through the sum)."""
    with np.errstate(invalid="ignore", over="ignore"):
        return np.isfinite(xyz[:, 0] + xyz[:, 1] + xyz[:, 2])


def valid_mask(xyz: np.ndarray) -> np.ndarray:
    """Finite and not (0, 0, 0), realsense-ros' mark of a pixel without depth."""
    from sculpt_core.realsense import valid_depth
    return valid_depth(xyz)


def cloud_to_arrays(msg: PointCloud2, with_rgb: bool = True) -> CloudArrays:
    """Decode x, y, z (and rgb if present and asked for); invalid points (NaN/inf, and
    realsense-ros' (0, 0, 0)) are dropped.

    Raises ValueError naming the problem for big-endian data, missing, duplicated or mistyped
    x/y/z, fields outside point_step, data shorter than row_step*height, or row_step < width*point_step.
    """
    xyz, rgb = decode_points(msg, with_rgb)
    valid = valid_mask(xyz)
    if not valid.all():
        xyz = np.compress(valid, xyz, axis=0)
        rgb = None if rgb is None else np.compress(valid, rgb, axis=0)
    return CloudArrays(xyz=xyz, rgb=rgb, frame_id=msg.header.frame_id,
                       stamp_ns=stamp_to_ns(msg.header.stamp))


def pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 r, g, b -> (N,) uint32 0x00RRGGBB (bytes b, g, r, 0 in little-endian)."""
    rgb = np.asarray(rgb, dtype=np.uint32)
    return (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]


def arrays_to_cloud(xyz: np.ndarray, frame_id: str, stamp: Time | int | None = None,
                    rgb: np.ndarray | None = None, organized_width: int | None = None
                    ) -> PointCloud2:
    """Encode (N, 3) points (+ optional (N, 3) uint8 colour) in the realsense-ros layout.

    ``stamp`` is a builtin_interfaces/Time or nanoseconds. ``organized_width`` lays the points
    out as height = N / width rows (an ordered depth-image cloud); default is one row.
    """
    if not frame_id:
        raise ValueError("a PointCloud2 needs a frame_id")
    xyz = np.asarray(xyz, dtype=np.float32)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"xyz must have shape (N, 3), got {xyz.shape}")
    n = xyz.shape[0]
    fields = [PointField(name=a, offset=4 * i, datatype=PointField.FLOAT32, count=1)
              for i, a in enumerate("xyz")]
    if rgb is not None:
        rgb = np.asarray(rgb)
        if rgb.shape != (n, 3):
            raise ValueError(f"rgb must have shape ({n}, 3), got {rgb.shape}")
        fields.append(PointField(name="rgb", offset=12, datatype=PointField.FLOAT32, count=1))
        buf = np.empty((n, 4), dtype=np.float32)
        buf[:, :3] = xyz
        buf[:, 3] = pack_rgb(rgb).view(np.float32)
    else:
        buf = xyz
    width, height = n, 1
    if organized_width:
        if n % organized_width:
            raise ValueError(f"{n} points do not fill rows of {organized_width}")
        width, height = organized_width, n // organized_width
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = ns_to_stamp(stamp) if isinstance(stamp, (int, np.integer)) else stamp
    msg.height, msg.width = height, width
    msg.fields = fields
    msg.is_bigendian = False
    msg.point_step = 4 * buf.shape[1]
    msg.row_step = msg.point_step * width
    msg.is_dense = bool(np.isfinite(xyz).all())
    data = array.array("B")
    data.frombytes(np.ascontiguousarray(buf).tobytes())
    msg.data = data
    return msg


def realsense_cloud(xyz: np.ndarray, rgb: np.ndarray, frame_id: str,
                    stamp: Time | int | None = None, width: int | None = None,
                    invalid: str = "zero") -> PointCloud2:
    """A camera cloud exactly as realsense-ros 4.x lays it out (see sculpt_core.realsense).

    ``xyz`` (H*W, 3) in the optical frame with NaN where there is no depth, ``rgb`` (H*W, 3)
    uint8. With ``width`` the cloud is organised (rows of ``width``; ``pointcloud.ordered_pc``)
    and invalid pixels are written as ``invalid``: "zero" (realsense-ros) or "nan"; without it
    only the valid points are kept (realsense-ros' default, unordered).
    """
    from sculpt_core.realsense import POINT_STEP, RGB_OFFSET
    if invalid not in ("zero", "nan"):
        raise ValueError(f"invalid must be 'zero' or 'nan', got {invalid!r}")
    if not frame_id:
        raise ValueError("a PointCloud2 needs a frame_id")
    xyz = np.asarray(xyz, dtype=np.float32)
    rgb = np.asarray(rgb)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or rgb.shape != xyz.shape:
        raise ValueError(f"xyz and rgb must both have shape (N, 3), got {xyz.shape}, "
                         f"{rgb.shape}")
    valid = finite_mask(xyz)
    if width:
        if len(xyz) % width:
            raise ValueError(f"{len(xyz)} points do not fill rows of {width}")
        height = len(xyz) // width
    else:
        xyz, rgb = xyz[valid], rgb[valid]
        width, height = len(xyz), 1
    n = len(xyz)
    words = np.zeros((n, POINT_STEP // 4), np.float32)
    words[:, :3] = xyz
    words[:, RGB_OFFSET // 4] = pack_rgb(rgb).view(np.float32)
    if invalid == "zero" and n == len(valid):       # organised: holes are (0, 0, 0)
        words[~valid, :3] = 0.0
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = ns_to_stamp(stamp) if isinstance(stamp, (int, np.integer)) else stamp
    msg.height, msg.width = height, width
    msg.fields = [PointField(name=a, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, a in enumerate("xyz")]
    msg.fields.append(PointField(name="rgb", offset=RGB_OFFSET, datatype=PointField.FLOAT32,
                                 count=1))
    msg.is_bigendian = False
    msg.point_step = POINT_STEP
    msg.row_step = POINT_STEP * width
    msg.is_dense = bool(np.isfinite(words[:, :3]).all())
    data = array.array("B")
    data.frombytes(words.tobytes())
    msg.data = data
    return msg


def cloud_size(msg: PointCloud2) -> int:
    """Declared number of points (width * height), before any decoding."""
    return int(msg.width) * int(msg.height)


def checked_xyz(msg: PointCloud2, what: str, min_points: int, max_points: int,
                frame_id: str | None = None) -> np.ndarray:
    """The finite xyz of a cloud that a node was handed, or ValueError saying what is wrong
    with it (``what`` names it): declared size over ``max_points`` (checked before decoding),
    a malformed layout, fewer than ``min_points`` finite points, or another frame."""
    declared = cloud_size(msg)
    if declared > max_points:
        raise ValueError(f"{what} declares {declared} points, more than max_points="
                         f"{max_points}")
    if frame_id is not None and msg.header.frame_id != frame_id:
        raise ValueError(f"{what} is in frame '{msg.header.frame_id}', expected '{frame_id}'")
    try:
        xyz = cloud_to_arrays(msg, with_rgb=False).xyz
    except ValueError as exc:
        raise ValueError(f"{what}: {exc}") from None
    if len(xyz) < min_points:
        raise ValueError(f"{what} has {len(xyz)} finite points, fewer than min_points="
                         f"{min_points}")
    return xyz
