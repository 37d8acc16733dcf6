"""PointCloud2 and Grasp codecs: round trips and every bad-input case."""
import math

import numpy as np
import pytest
from sensor_msgs.msg import PointCloud2, PointField

from sculpt_core.conventions import wrap_yaw
from sculpt_msgs_py.grasp import grasp_to_vector, vector_to_grasp
from sculpt_msgs_py.point_cloud2 import (arrays_to_cloud, check_layout, cloud_to_arrays,
                                         decode_points, ns_to_stamp, realsense_cloud,
                                         stamp_to_ns)
from sculpt_core.realsense import optical_frame, points_topic


def _cloud(n=100, seed=0, rgb=True):
    rng = np.random.default_rng(seed)
    xyz = rng.normal(size=(n, 3)).astype(np.float32)
    colour = rng.integers(0, 256, (n, 3), dtype=np.uint8) if rgb else None
    return xyz, colour


def test_round_trip_xyz_rgb_frame_and_stamp():
    xyz, rgb = _cloud()
    msg = arrays_to_cloud(xyz, "base_link", 1_700_000_000_123_456_789, rgb=rgb)
    assert msg.point_step == 16 and [f.name for f in msg.fields] == ["x", "y", "z", "rgb"]
    out = cloud_to_arrays(msg)
    np.testing.assert_array_equal(out.xyz, xyz)
    np.testing.assert_array_equal(out.rgb, rgb)
    assert out.frame_id == "base_link" and out.stamp_ns == 1_700_000_000_123_456_789


def test_round_trip_without_colour_and_organized():
    xyz, _ = _cloud(n=12, rgb=False)
    msg = arrays_to_cloud(xyz, "cam", 5, organized_width=4)
    assert (msg.width, msg.height, msg.point_step) == (4, 3, 12)
    out = cloud_to_arrays(msg)
    np.testing.assert_array_equal(out.xyz, xyz)
    assert out.rgb is None


def test_realsense_rgb_byte_order_is_b_g_r():
    msg = arrays_to_cloud(np.zeros((1, 3)), "cam", 0, rgb=np.array([[10, 20, 30]], np.uint8))
    assert bytes(msg.data[12:16]) == bytes([30, 20, 10, 0])


def _realsense_bytes(points):
    """A cloud byte by byte as realsense-ros 4.x writes it (independent of our encoder):
    x, y, z float32 at 0/4/8, 4 bytes unused, rgb at 16 as b, g, r, 0; point_step 20."""
    out = bytearray()
    for (x, y, z), (r, g, b) in points:
        out += np.array([x, y, z], "<f4").tobytes() + bytes(4) + bytes([b, g, r, 0])
    return bytes(out)


def test_realsense_layout_organised_with_zero_holes_both_ways():
    xyz = np.array([[0.1, 0.2, 0.5], [np.nan] * 3, [-0.1, 0.0, 0.6], [0.0, 0.1, 0.7]],
                   np.float32)
    rgb = np.array([[10, 20, 30], [0, 0, 0], [40, 50, 60], [70, 80, 90]], np.uint8)
    msg = realsense_cloud(xyz, rgb, "cam1_depth_optical_frame", 7, width=2)
    assert (msg.width, msg.height, msg.point_step, msg.row_step) == (2, 2, 20, 40)
    assert [(f.name, f.offset) for f in msg.fields] == [("x", 0), ("y", 4), ("z", 8),
                                                        ("rgb", 16)]
    expected = [(p, c) for p, c in zip(np.nan_to_num(xyz).tolist(), rgb.tolist())]
    assert bytes(msg.data) == _realsense_bytes(expected)      # the hole is (0, 0, 0)
    raw = PointCloud2(height=2, width=2, point_step=20, row_step=40, is_bigendian=False,
                      fields=msg.fields, data=_realsense_bytes(expected))
    for cloud in (msg, raw):
        out = cloud_to_arrays(cloud)
        np.testing.assert_array_equal(out.xyz, xyz[[0, 2, 3]])      # the zero hole dropped
        np.testing.assert_array_equal(out.rgb, rgb[[0, 2, 3]])
    nan_holes = realsense_cloud(xyz, rgb, "cam", 7, width=2, invalid="nan")
    assert np.isnan(decode_points(nan_holes)[0][1]).all()
    unordered = realsense_cloud(xyz, rgb, "cam", 7)
    assert (unordered.width, unordered.height) == (3, 1)
    check_layout(msg)
    with pytest.raises(ValueError, match="invalid must be"):
        realsense_cloud(xyz, rgb, "cam", 7, width=2, invalid="inf")


def test_realsense_names():
    assert points_topic("cam2") == "/cam2/cam2/depth/color/points"
    assert optical_frame("cam2") == "cam2_depth_optical_frame"
    assert optical_frame("cam2", align_depth=True) == "cam2_color_optical_frame"


def test_nan_and_inf_points_dropped_with_their_colour():
    xyz, rgb = _cloud(n=6)
    xyz[1, 0], xyz[4, 2] = np.nan, np.inf
    out = cloud_to_arrays(arrays_to_cloud(xyz, "cam", 0, rgb=rgb))
    keep = [0, 2, 3, 5]
    np.testing.assert_array_equal(out.xyz, xyz[keep])
    np.testing.assert_array_equal(out.rgb, rgb[keep])


def _custom_layout(n=5, point_step=32, order=("rgb", "z", "x", "y"), row_pad=0):
    """A cloud with fields in another order, at other offsets, and padded rows."""
    rng = np.random.default_rng(1)
    xyz = rng.normal(size=(n, 3)).astype(np.float32)
    offsets = {name: 4 + 6 * i for i, name in enumerate(order)}
    row = bytearray(n * point_step + row_pad)
    for i in range(n):
        base = i * point_step
        for axis, name in enumerate("xyz"):
            o = base + offsets[name]
            row[o:o + 4] = np.float32(xyz[i, axis]).tobytes()
        o = base + offsets["rgb"]
        row[o:o + 4] = bytes([3, 2, 1, 0])
    msg = PointCloud2(height=2, width=n, point_step=point_step,
                      row_step=n * point_step + row_pad, is_bigendian=False)
    msg.fields = [PointField(name=k, offset=v, datatype=PointField.FLOAT32, count=1)
                  for k, v in offsets.items()]
    msg.data = bytes(row) * 2
    return msg, np.vstack([xyz, xyz])


def test_any_field_order_offsets_point_step_and_row_padding():
    msg, xyz = _custom_layout(row_pad=8)
    out = cloud_to_arrays(msg)
    np.testing.assert_array_equal(out.xyz, xyz)
    assert (out.rgb == [1, 2, 3]).all()


@pytest.mark.parametrize("breakage, reason", [
    (lambda m: setattr(m, "is_bigendian", True), "big-endian"),
    (lambda m: setattr(m, "fields", [f for f in m.fields if f.name != "y"]), "no 'y' field"),
    (lambda m: setattr(m.fields[1], "datatype", PointField.FLOAT64), "datatype"),
    (lambda m: setattr(m.fields[0], "count", 3), "count"),
    (lambda m: setattr(m.fields[2], "offset", 14), "does not fit in point_step"),
    (lambda m: setattr(m, "data", bytes(m.data)[:-1]), "data holds"),
    (lambda m: setattr(m, "row_step", m.row_step - 1), "row_step"),
    (lambda m: setattr(m, "width", m.width + 1), "row_step"),
])
def test_bad_clouds_raise_value_error_saying_why(breakage, reason):
    xyz, _ = _cloud(n=10, rgb=False)
    msg = arrays_to_cloud(xyz, "cam", 0)
    breakage(msg)
    with pytest.raises(ValueError, match=reason):
        cloud_to_arrays(msg)


@pytest.mark.parametrize("offset", [12, 20])
def test_a_field_declared_twice_is_refused_naming_it(offset):
    """Once inside point_step (a reader would take either declaration) and once outside it
    (numpy failed with its own error): both are refused, naming the field."""
    xyz, rgb = _cloud(n=10, rgb=True)
    msg = arrays_to_cloud(xyz, "cam", 0, rgb=rgb)
    msg.fields = list(msg.fields) + [PointField(name="x", offset=offset,
                                                datatype=PointField.FLOAT32, count=1)]
    with pytest.raises(ValueError, match="field 'x' more than once"):
        cloud_to_arrays(msg)


def test_empty_cloud_decodes_to_no_points():
    out = cloud_to_arrays(arrays_to_cloud(np.zeros((0, 3)), "cam", 0))
    assert out.xyz.shape == (0, 3)


def test_encode_rejects_bad_arrays():
    with pytest.raises(ValueError, match="frame_id"):
        arrays_to_cloud(np.zeros((2, 3)), "", 0)
    with pytest.raises(ValueError, match="shape"):
        arrays_to_cloud(np.zeros((2, 2)), "cam", 0)
    with pytest.raises(ValueError, match="rgb"):
        arrays_to_cloud(np.zeros((2, 3)), "cam", 0, rgb=np.zeros((3, 3), np.uint8))


def test_stamp_conversion_round_trip():
    assert stamp_to_ns(ns_to_stamp(12_345_678_901)) == 12_345_678_901


def test_yaw_wrap_uses_half_turn_symmetry():
    assert wrap_yaw(math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_yaw(-math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_yaw(math.pi + 0.3) == pytest.approx(0.3)
    arr = wrap_yaw(np.array([0.0, 3.0, -3.0]))
    assert ((arr >= -math.pi / 2) & (arr < math.pi / 2)).all()


def test_grasp_vector_round_trip_and_validation():
    v = [0.01, -0.02, 0.11, 2.0, 0.015]
    g = vector_to_grasp(v)
    out = grasp_to_vector(g)
    np.testing.assert_allclose(out, [0.01, -0.02, 0.11, 2.0 - math.pi, 0.015])
    with pytest.raises(ValueError, match="5 values"):
        vector_to_grasp([1, 2, 3])
    with pytest.raises(ValueError, match="non-finite"):
        vector_to_grasp([0, 0, np.nan, 0, 0])
