"""The shipped views (RViz2 config, Foxglove layout) show what the cell publishes: every topic
one of its nodes publishes, with a QoS that matches the publisher's, in the cell's frames."""
import json
import re

import pytest
import yaml

from helpers.ros_harness import REPO
from sculpt_bringup.launch_xml import read_launch
from sculpt_core.cell_config import load_cell

VIEWS = REPO / "config" / "views"
SOURCES = "".join(p.read_text() for p in (REPO / "src").rglob("*.py"))
# publishers whose QoS is latched (transient local): a latched subscription needs one
LATCHED = {"/sculpt/clay_cloud", "/sculpt/goal_cloud", "/sculpt/executed_grasps",
           "/robot_description"}


@pytest.fixture(scope="module")
def cell():
    return load_cell()


def published_topics(cell):
    """Topics the cell's nodes publish (cameras from the cell config; the rest by name in the
    sources), and robot_state_publisher's on a full install."""
    topics = {c.topic for c in cell.cameras} | {"/robot_description"}
    topics |= set(re.findall(r'"(/sculpt/[a-z_]+)"', SOURCES))
    return topics


def test_the_rviz_config_shows_the_cell_in_its_base_frame(cell):
    doc = yaml.safe_load((VIEWS / "sculpt_cell.rviz").read_text())
    manager = doc["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == cell.base_frame
    displays = {d["Name"]: d for d in manager["Displays"]}
    shown = {d["Topic"]["Value"]: d for d in displays.values() if "Topic" in d}
    published = published_topics(cell)
    assert set(shown) <= published, set(shown) - published
    for topic in [c.topic for c in cell.cameras] + ["/sculpt/clay_cloud", "/sculpt/goal_cloud",
                                                     "/sculpt/planned_grasps",
                                                     "/sculpt/executed_grasps"]:
        assert topic in shown, topic
    for topic, d in shown.items():
        latched = d["Topic"]["Durability Policy"] == "Transient Local"
        assert not latched or topic in LATCHED, f"{topic}: a volatile publisher"
        if topic in {c.topic for c in cell.cameras}:     # realsense-ros: sensor-data QoS
            assert d["Topic"]["Reliability Policy"] == "Best Effort"
    classes = {d["Class"] for d in displays.values()}
    assert {"rviz_default_plugins/TF", "rviz_default_plugins/RobotModel"} <= classes
    axes = [d for d in displays.values() if d["Class"] == "rviz_default_plugins/Axes"]
    assert [a["Reference Frame"] for a in axes] == ["sculpt_fingertips"]


def test_the_foxglove_layout_shows_the_same(cell):
    layout = json.loads((VIEWS / "sculpt_cell.foxglove.json").read_text())
    scene = layout["configById"]["3D!cell"]
    assert scene["followTf"] == cell.base_frame
    published = published_topics(cell)
    assert set(scene["topics"]) <= published
    assert {c.topic for c in cell.cameras} <= set(scene["topics"])
    plot = layout["configById"]["Plot!cd"]["paths"][0]["value"]
    assert plot.startswith("/sculpt/sculpt/_action/feedback.feedback.chamfer")


@pytest.mark.parametrize("name", ["sim_cell", "franky_sim_cell", "real_cell"])
def test_rviz_and_the_live_view_start_when_asked(name):
    arguments = {"rviz": "true"}
    if name == "real_cell":
        arguments["cameras"] = "false"
    env = {"HOME": "/home/lab", "PATH": "/usr/bin"}
    plan = read_launch(REPO / "launch" / f"{name}.launch.xml", arguments, env)
    [rviz] = [n for n in plan.nodes if n.package == "rviz2"]
    assert rviz.arguments == ("-d", str(REPO / "config" / "views" / "sculpt_cell.rviz"))
    assert plan.nodes[-1] is rviz                    # stopped first
    plain = read_launch(REPO / "launch" / f"{name}.launch.xml",
                        {k: v for k, v in arguments.items() if k != "rviz"}, env)
    assert not [n for n in plain.nodes if n.package == "rviz2" or n.name == "live_view"]
    served = read_launch(REPO / "launch" / f"{name}.launch.xml",
                         {**arguments, "live_view": "true"}, env)
    [live] = [n for n in served.nodes if n.name == "live_view"]
    assert live.respawn and live.parameters == (str(REPO / "config" / "live_view.yaml"),)
