"""The typed cell config (validated once, errors name the key), the grasp conventions and the
goal lookup: plain Python, no ROS."""
import copy
import math

import numpy as np
import pytest

from sculpt_core.cell_config import (CellConfig, CellConfigError, GraspRejected, load_cell,
                                        load_cell_dict, load_extrinsics, save_extrinsics)
from sculpt_core.conventions import (hand_quaternion, hand_rotation, nearest_hand_rotation,
                                        quaternion_of_hand_rotation, wrap_yaw,
                                        yaw_from_hand_quaternion, yaw_from_hand_rotation)
from sculpt_core.goals import goal_names, load_goal
from sculpt_core.transforms import matrix_to_quaternion, quaternion_to_matrix


@pytest.fixture
def raw():
    return copy.deepcopy(load_cell_dict())


def test_the_shipped_cell_loads_typed():
    cell = load_cell()
    assert cell.base_frame == "panda_link0" and len(cell.cameras) == 4
    assert cell.workspace.max_speed == pytest.approx(0.10)
    assert cell.cameras[0].base_from_camera.shape == (4, 4)
    assert cell.fusion.downsample.points == 2048 and cell.fusion.colour.space == "lab"


@pytest.mark.parametrize("change, key", [
    (lambda r: r["workspace"].update(max_sped=0.1), "workspace.max_sped: unknown key"),
    (lambda r: r["fusion"]["crop"].update(radius=0.1), "fusion.crop.radius: unknown key"),
    (lambda r: r.update(extra=1), "extra: unknown key"),
    (lambda r: r["workspace"].update(max_speed=-1.0), "workspace.max_speed: must be > 0"),
    (lambda r: r["workspace"].update(x=[0.7, 0.5]), "workspace.x: [min, max]"),
    (lambda r: r["workspace"].update(width=[0.004, 0.2]), "more than gripper.max_opening"),
    (lambda r: r["workspace"].update(z=[0.115, 0.2]), "less than workspace.floor_margin"),
    (lambda r: r["gripper"].pop("pad_width"), "gripper.pad_width: missing"),
    (lambda r: r["fusion"]["downsample"].update(method="random"), "fusion.downsample.method"),
    (lambda r: r["fusion"]["colour"].update(ranges={"q": [0, 1]}), "fusion.colour.ranges.q"),
    (lambda r: r["cameras"][1].update(name="cam1"), "names must be unique"),
    (lambda r: r["cameras"][2]["extrinsics"].pop("orientation"), "cameras[2].extrinsics"),
    (lambda r: r["stage"].update(top_z="high"), "stage.top_z: expected a number"),
    (lambda r: r["cameras"][0]["extrinsics"].update(orientation=[0, 0, 0, 0]), "not all zero"),
    (lambda r: r["fusion"]["colour"].update(ranges={"a": [5, -5]}), "fusion.colour.ranges.a"),
    (lambda r: r.update(observation_pose=[0.6, 0.0, 0.2]), "observation_pose: z 0.2"),
    (lambda r: r.update(fusion=[1, 2]), "fusion: expected a mapping"),
])
def test_bad_configs_are_errors_that_name_the_key(raw, change, key):
    change(raw)
    with pytest.raises(CellConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        CellConfig.from_dict(raw, source="cell.yaml")


def test_workspace_refuses_and_names_the_limit_never_clamps():
    w = load_cell().workspace
    g = w.check_grasp([0.6, 0.0, 0.13, math.pi / 2, 0.03])
    assert g[3] == pytest.approx(-math.pi / 2)             # yaw wrapped, not rejected
    for bad, name in [([0.9, 0, 0.13, 0, 0.03], "x=0.9000"), ([0.6, 0, 0.13, 0, 0.2], "width="),
                      ([0.6, 0, np.inf, 0, 0.03], "non-finite"), ([0.6, 0, 0.13], "5 values")]:
        with pytest.raises(GraspRejected, match=name):
            w.check_grasp(bad)


def test_refined_extrinsics_override_the_cells(tmp_path):
    cell = load_cell()
    moved = cell.cameras[1].base_from_camera.copy()
    moved[:3, 3] += [0.01, -0.02, 0.003]
    path = tmp_path / "extrinsics.yaml"
    save_extrinsics(path, {"cam2": moved})
    np.testing.assert_allclose(load_extrinsics(path)["cam2"], moved, atol=1e-6)
    refined = load_cell("cell.yaml", extrinsics_file=str(path))
    np.testing.assert_allclose(refined.camera("cam2").base_from_camera, moved, atol=1e-6)
    np.testing.assert_array_equal(refined.camera("cam1").base_from_camera,
                                  cell.camera("cam1").base_from_camera)
    with pytest.raises(KeyError, match="cam9"):
        cell.with_extrinsics({"cam9": moved})


@pytest.mark.parametrize("deg", [-90, -80, -45, -30, 0, 30, 45, 60, 89])
def test_hand_orientation_closes_along_the_yaw_and_reads_back(deg):
    yaw = wrap_yaw(math.radians(deg))
    rot = quaternion_to_matrix(hand_quaternion(yaw))
    assert rot[2, 2] == pytest.approx(-1.0)                    # pointing down
    closing = rot[:, 1]                                        # a Franka hand closes along y
    assert wrap_yaw(math.atan2(closing[1], closing[0]) - yaw) == pytest.approx(0.0, abs=1e-9)
    assert yaw_from_hand_quaternion(hand_quaternion(yaw)) == pytest.approx(yaw, abs=1e-9)
    assert -math.pi / 2 <= hand_rotation(yaw) < math.pi / 2     # the wrist's nearer turn
    assert yaw_from_hand_rotation(hand_rotation(yaw)) == pytest.approx(yaw, abs=1e-9)


def test_a_read_back_yaw_near_the_wrap_recommands_the_same_hand():
    """Commanded yaw 1e-4, read back -9e-4 (1 mrad of wrist error): the wrap alone would pick
    the hand half a turn away; the nearest of the two keeps the wrist where it is."""
    at_squeeze = hand_quaternion(1e-4)
    read_back = yaw_from_hand_quaternion(hand_quaternion(-9e-4))
    naive = quaternion_to_matrix(hand_quaternion(read_back))
    current = quaternion_to_matrix(at_squeeze)
    nearest = quaternion_to_matrix(quaternion_of_hand_rotation(
        nearest_hand_rotation(read_back, hand_rotation(1e-4))))

    def turn(a, b):
        return math.degrees(math.acos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1)))
    assert turn(naive, current) > 179.0 and turn(nearest, current) < 0.1
    closing = nearest[:, 1]
    assert wrap_yaw(math.atan2(closing[1], closing[0]) - read_back) == pytest.approx(0, abs=1e-9)
    # Back at the observation pose the wrist unwinds: never more than 135 deg from home.
    assert nearest_hand_rotation(yaw_from_hand_rotation(0.0), math.radians(100)) == 0.0
    assert nearest_hand_rotation(math.radians(-80), math.radians(-1)) == pytest.approx(
        math.radians(10))


@pytest.mark.parametrize("deg", [-80, -60, -30, 0, 30, 60, 89])
def test_rotation_matrix_to_quaternion_and_back_for_half_turns(deg):
    q = hand_quaternion(math.radians(deg))          # w = 0: a half turn, the ambiguous case
    np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(
        quaternion_to_matrix(q))), quaternion_to_matrix(q), atol=1e-9)


def test_home_closes_along_base_y():
    assert yaw_from_hand_quaternion([1.0, 0.0, 0.0, 0.0]) == pytest.approx(-math.pi / 2)
    assert yaw_from_hand_rotation(0.0) == pytest.approx(-math.pi / 2)   # rz 0 -> along y


def test_goals_by_name_or_a_clear_error():
    assert {"x", "line", "cone"} <= set(goal_names())
    assert load_goal(" X ").shape[1] == 3
    with pytest.raises(KeyError, match=r"unknown goal_name 'pyramid' \(known: \["):
        load_goal("pyramid")
    with pytest.raises(KeyError, match="unknown goal_name"):
        load_goal("../goals/x")                    # names, never paths
