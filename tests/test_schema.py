"""The one config mechanism (sculpt_core.schema) behind the cell config, the calibration
target, the policies' and training's configs and every node's parameters, and the node side
of it (sculpt_msgs_py.parameters) on a real rclpy node."""
from __future__ import annotations      # annotations as names: what the schema parses by

from dataclasses import dataclass

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from helpers.ros_harness import next_domain_id
from sculpt_core import schema
from sculpt_core.schema import FloatList, StrList, Text, Vec3, setting
from sculpt_msgs_py.parameters import ParameterError, declare_parameters


class ThingError(schema.ConfigError):
    pass


@dataclass(frozen=True)
class Part:
    size: Vec3 = setting(description="extent", unit="m")
    yaw: float = setting(0.0, minimum=-3.2, maximum=3.2, unit="rad", description="about z")


@dataclass(frozen=True)
class Limits:
    rate: float = setting(1.0, above=0.0, unit="Hz", description="how often")


@dataclass(frozen=True)
class Thing:
    parts: tuple[Part, ...] = setting(description="the parts")
    mode: str = setting("fast", choices=("fast", "slow"), description="the mode")
    count: int = setting(2, minimum=1, description="how many")
    weights: FloatList = setting(default_factory=lambda: [1.0, 2.0], description="weights")
    note: Text = setting("", description="anything, '' too")
    limits: Limits = setting(default_factory=Limits, description="nested")

    def check(self, key):
        if len(self.weights) > 3:
            raise ThingError(f"{key}.weights: at most 3")


def test_build_parses_nested_sections_and_names_every_bad_key():
    thing = schema.build(Thing, {"parts": [{"size": [1, 2, 3]}], "limits": {"rate": 5}},
                         "thing.yaml", ThingError)
    assert thing.parts == (Part((1.0, 2.0, 3.0), 0.0),) and thing.limits.rate == 5.0
    assert thing.mode == "fast" and thing.weights == [1.0, 2.0]
    assert schema.to_dict(thing)["parts"] == [{"size": [1.0, 2.0, 3.0], "yaw": 0.0}]
    bad = {"thing.yaml.colour: unknown key": {"parts": [], "colour": 1},
           "thing.yaml.parts: missing": {},
           r"thing.yaml.parts\[0\].size: expected a list of 3 numbers": {"parts": [{"size": 1}]},
           r"thing.yaml.parts\[0\].yaw: must be <= 3.2": {"parts": [{"size": [1, 1, 1],
                                                                     "yaw": 4.0}]},
           "thing.yaml.mode: must be one of fast, slow, got 'medium'": {"parts": [],
                                                                       "mode": "medium"},
           "thing.yaml.count: must be >= 1, got 0": {"parts": [], "count": 0},
           "thing.yaml.count: expected an integer, got True": {"parts": [], "count": True},
           "thing.yaml.limits.rate: must be > 0, got 0.0": {"parts": [], "limits": {"rate": 0}},
           "thing.yaml.weights: at most 3": {"parts": [], "weights": [1, 2, 3, 4]},
           "thing.yaml.note: expected a string": {"parts": [], "note": 3}}
    for message, data in bad.items():
        with pytest.raises(ThingError, match=message):
            schema.build(Thing, data, "thing.yaml", ThingError)
    with pytest.raises(ThingError, match="^parts: missing"):        # the top level: no prefix
        schema.build(Thing, {}, "", ThingError)


def test_describe_documents_every_field_flat():
    fields = {f["name"]: f for f in schema.describe(Thing)}
    assert set(fields) == {"parts", "mode", "count", "weights", "note", "limits.rate"}
    assert fields["limits.rate"]["above"] == 0.0 and fields["limits.rate"]["unit"] == "Hz"
    assert fields["mode"]["choices"] == ("fast", "slow") and fields["count"]["default"] == 2


@dataclass(frozen=True)
class NodeParameters:
    cell_config: str = setting("cell.yaml", description="the cell config")
    rate: float = setting(2.0, above=0.0, unit="Hz", description="how often")
    factor: float = setting(0.2, minimum=0.0, maximum=1.0, description="a share")
    topics: StrList = setting(default_factory=list, description="[] = the cell's")
    limits: Limits = setting(default_factory=Limits, description="nested")
    depth: Text = setting("zero", dynamic=True, description="zero or nan")


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=next_domain_id())
    yield ctx
    rclpy.shutdown(context=ctx)


def make_node(context, **overrides):
    return Node("schema_node", context=context, parameter_overrides=[
        Parameter(name, value=value) for name, value in overrides.items()])


def test_a_node_declares_its_schema_with_descriptions_and_reads_it_back(context):
    node = make_node(context, rate=5.0, **{"limits.rate": 3.0}, topics=["/a", "/b"],
                     depth=float("nan"))
    params = declare_parameters(node, NodeParameters)
    assert params == NodeParameters("cell.yaml", 5.0, 0.2, ["/a", "/b"], Limits(3.0), "nan")
    rate, factor, nested = node.describe_parameters(["rate", "factor", "limits.rate"])
    assert rate.description == "how often [Hz]" and rate.additional_constraints == "> 0"
    assert factor.floating_point_range[0].to_value == 1.0           # a range where it has one
    assert nested.description == "how often [Hz]"
    defaults = declare_parameters(make_node(context), NodeParameters)
    assert defaults == NodeParameters()                             # [] default, typed
    node.destroy_node()


def test_a_bad_parameter_is_an_error_naming_it(context):
    with pytest.raises(ParameterError, match="parameters.rate: must be > 0, got -1.0"):
        declare_parameters(make_node(context, rate=-1.0), NodeParameters)
    with pytest.raises(ParameterError, match=r"parameters.limits.rate: must be > 0"):
        declare_parameters(make_node(context, **{"limits.rate": 0.0}), NodeParameters)


NODE_SCHEMAS = {
    "cell_frames": "sculpt_perception.frames_service:FramesParameters",
    "cloud_fusion": "sculpt_perception.fusion_service:FusionParameters",
    "policy_server": "sculpt_policy.service:ServerParameters",
    "gripper_driver": "sculpt_robot.arm_parameters:DriverParameters",
    "sculpt_loop": "sculpt_robot.loop_parameters:LoopParameters",
    "teach": "sculpt_robot.arm_parameters:TeachParameters",
    "fake_hardware": "sculpt_sim.fake_cell:FakeHardwareParameters",
    "franky_sim": "sculpt_sim.franky_arm_node:FrankySimParameters",
    "live_view": "sculpt_bringup.live_view_node:LiveViewParameters",
}


@pytest.mark.parametrize("node", sorted(NODE_SCHEMAS))
def test_every_node_parameter_is_described_and_its_yaml_documents_the_schema(node):
    """What `ros2 param describe` shows: a description for every parameter, and the node's
    config/ YAML names only parameters of the schema and mentions every one of them."""
    import importlib
    import re

    import yaml
    from helpers.ros_harness import REPO
    module, name = NODE_SCHEMAS[node].split(":")
    fields = schema.describe(getattr(importlib.import_module(module), name))
    assert all(f["description"] for f in fields), [f["name"] for f in fields
                                                   if not f["description"]]
    source = (REPO / "config" / f"{node}.yaml").read_text()
    params = yaml.safe_load(source)[node]["ros__parameters"]

    def flat(d, prefix=""):
        for k, v in d.items():
            yield from flat(v, f"{prefix}{k}.") if isinstance(v, dict) else [prefix + k]
    names = {f["name"] for f in fields}
    assert set(flat(params)) <= names, set(flat(params)) - names
    for f in fields:
        assert re.search(rf"\b{re.escape(f['name'].split('.')[-1])}\b", source), f["name"]
    ranged = [f for f in fields if f.get("minimum") is not None or f.get("above") is not None]
    assert ranged or node in {"cell_frames"} or len(fields) < 3
