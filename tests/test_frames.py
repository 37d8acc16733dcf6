"""The cell's TF tree: tf2_msgs as Jazzy defines it, the transforms that tie realsense-ros'
camera trees to the base, and the tree the simulated cell publishes (real processes)."""
import json
import time

import numpy as np
import pytest

from sculpt_core import realsense
from sculpt_core.cell_config import load_cell, save_extrinsics
from sculpt_core.frames import (FINGERTIP_FRAME, Transform, cell_transforms, compose,
                                fingertip_transform, realsense_transforms)
from sculpt_core.transforms import make_transform
from sculpt_perception.frames_service import FramesParameters, FramesService

from helpers.cell_graph import launch_node
from helpers.ros_harness import REPO, node_command


@pytest.fixture(scope="module")
def cell():
    return load_cell()


def test_tf2_msgs_has_the_jazzy_type_hashes():
    """Built from the interface files, the types hash as ROS 2 Jazzy's own (rosbags' Jazzy
    store computes them from its copy of the definitions): real tf2 listeners match them."""
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    share = __import__("tf2_msgs").__file__.split("/lib/")[0] + "/share/tf2_msgs"
    for kind, name in (("msg", "TFMessage"), ("msg", "TF2Error")):
        ours = json.loads(open(f"{share}/{kind}/{name}.json").read())["type_hashes"][0]
        assert ours["hash_string"] == store.hash_rihs01(f"tf2_msgs/{kind}/{name}"), name


def test_base_to_link_composes_with_the_camera_chain_to_the_calibration(cell):
    tree = cell_transforms(cell) + realsense_transforms(cell)
    for cam in cell.cameras:
        np.testing.assert_allclose(compose(tree, cell.base_frame, cam.frame_id),
                                   cam.base_from_camera, atol=1e-9)
    # one parent per frame: nothing the cameras publish gets a second one
    children = [t.child for t in tree]
    assert len(children) == len(set(children))
    assert {t.child for t in cell_transforms(cell)} == {f"{c.name}_link" for c in cell.cameras}
    # realsense-ros' optical rotation: z forward along the link's x, x right (= -y of the link)
    link_opt = compose(realsense_transforms(cell), "cam1_link", "cam1_depth_optical_frame")
    np.testing.assert_allclose(link_opt[:3, :3] @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(link_opt[:3, :3] @ [1, 0, 0], [0, -1, 0], atol=1e-12)


def test_a_colour_stream_needs_the_cameras_own_chain(cell):
    colour = cell.with_extrinsics({})
    cams = tuple(type(c)(**{**c.__dict__, "frame_id": f"{c.name}_color_optical_frame"})
                 for c in colour.cameras)
    colour = type(colour)(**{**colour.__dict__, "cameras": cams})
    with pytest.raises(ValueError, match="device's own calibration"):
        cell_transforms(colour)
    waiting = []
    assert cell_transforms(colour, pending=waiting) == [] and len(waiting) == 4
    # what realsense-ros would publish: the factory depth -> colour offset, then the optical turn
    heard = []
    for c in cams:
        heard += [Transform(f"{c.name}_link", f"{c.name}_color_frame",
                            make_transform([0.0, 0.015, 0.0], [0, 0, 0.0087, 0.99996])),
                  Transform(f"{c.name}_color_frame", c.frame_id,
                            make_transform([0, 0, 0], realsense.BODY_FROM_OPTICAL_XYZW))]
    tree = cell_transforms(colour, heard=heard) + heard
    for c in cams:
        np.testing.assert_allclose(compose(tree, colour.base_frame, c.frame_id),
                                   c.base_from_camera, atol=1e-9)


def test_the_arm_description_root_and_the_fingertip_frame(cell):
    root = [t for t in cell_transforms(cell, arm_id="fr3") if t.child == "fr3_link0"]
    assert len(root) == 1 and np.allclose(root[0].matrix, np.eye(4))
    assert not [t for t in cell_transforms(cell, arm_id="panda") if t.child == "panda_link0"]
    tcp = fingertip_transform(cell, 0.6, 0.01, 0.2, np.pi / 2)
    assert (tcp.parent, tcp.child) == (cell.base_frame, FINGERTIP_FRAME)
    np.testing.assert_allclose(tcp.matrix[:3, 0], [0, 1, 0], atol=1e-12)   # closing axis


def test_the_frames_follow_a_rewritten_extrinsics_file_and_keep_the_last_good_one(tmp_path,
                                                                                  cell):
    path = tmp_path / "extrinsics.yaml"
    frames = FramesService(FramesParameters(extrinsics_file=str(path)))
    assert not frames.changed()                 # not written yet: the cell's own
    moved = cell.camera("cam2").base_from_camera.copy()
    moved[:3, 3] += [0.01, 0.0, -0.005]
    save_extrinsics(path, {"cam2": moved})
    assert frames.changed()
    assert "extrinsics.yaml" in frames.load() and not frames.changed()
    link = {t.child: t for t in frames.transforms()}["cam2_link"]
    tree = [link] + realsense_transforms(cell)
    np.testing.assert_allclose(compose(tree, "panda_link0", "cam2_depth_optical_frame"), moved,
                               atol=1e-6)
    time.sleep(0.01)
    path.write_text("cameras: [{name: cam9}]\n")
    assert frames.changed()
    with pytest.raises(ValueError):
        frames.load()
    assert {t.child: t for t in frames.transforms()}["cam2_link"] is not None
    np.testing.assert_allclose(frames.cell.camera("cam2").base_from_camera, moved, atol=1e-6)


def _tree_listener(ros_client):
    from tf2_msgs.msg import TFMessage
    from sculpt_msgs_py.tf import DYNAMIC_QOS, STATIC_LISTENER_QOS, from_tf_message
    edges = {}

    def heard(msg):
        for t in from_tf_message(msg):
            edges[t.child] = t

    ros_client.node.create_subscription(TFMessage, "/tf_static", heard, STATIC_LISTENER_QOS)
    ros_client.node.create_subscription(TFMessage, "/tf", heard, DYNAMIC_QOS)
    return edges


def test_the_simulated_cell_publishes_a_tree_from_the_base_to_every_cloud_frame(
        launch, ros_client, tmp_path, cell):
    """fake_hardware (the cameras' own chains, as realsense-ros), cell_frames (base ->
    camN_link) and the driver (the fingertips): panda_link0 -> camN_depth_optical_frame is
    cell.yaml's extrinsics; a new extrinsics file moves it without a restart."""
    from std_srvs.srv import Trigger
    extrinsics = tmp_path / "extrinsics.yaml"
    launch_node(launch, "fake_hardware")
    launch(node_command("cell_frames", params=REPO / "config" / "cell_frames.yaml",
                        ros_args=["-p", f"extrinsics_file:={extrinsics}",
                                  "-p", "watch_period:=0.2"]), name="cell_frames")
    launch_node(launch, "gripper_driver")
    edges = _tree_listener(ros_client)

    def base_to(frame):
        return compose(list(edges.values()), cell.base_frame, frame)

    def complete():
        try:
            [base_to(c.frame_id) for c in cell.cameras] and base_to(FINGERTIP_FRAME)
            return True
        except KeyError:
            return False

    ros_client.wait_for(complete, 60.0, f"the tree from the base to the clouds and fingertips "
                        f"(heard {sorted(edges)})")
    for cam in cell.cameras:
        np.testing.assert_allclose(base_to(cam.frame_id), cam.base_from_camera, atol=1e-6)
    np.testing.assert_allclose(base_to(FINGERTIP_FRAME)[:3, 3], cell.observation_pose,
                               atol=0.002)       # the simulated arm starts at the observation pose
    moved = cell.camera("cam3").base_from_camera.copy()
    moved[:3, 3] += [0.0, 0.02, 0.0]
    save_extrinsics(extrinsics, {"cam3": moved})
    ros_client.wait_for(lambda: np.allclose(base_to("cam3_depth_optical_frame"), moved,
                                            atol=1e-6), 10.0, "the recalibrated cam3")
    reload = ros_client.service(Trigger, "/sculpt/reload_frames")
    assert ros_client.call(reload, Trigger.Request()).success
    extrinsics.write_text("not: [extrinsics\n")
    reply = ros_client.call(reload, Trigger.Request())
    assert not reply.success and "kept the previous frames" in reply.message
    np.testing.assert_allclose(base_to("cam3_depth_optical_frame"), moved, atol=1e-6)
