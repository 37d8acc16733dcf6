"""A node's parameters from one schema: a sculpt_core.schema dataclass (names, defaults,
descriptions, bounds) declared on the node with a ParameterDescriptor each, then read back and
validated by the same builder as the YAML configs, so a bad value stops the node with the
parameter's name (``parameters.max_grasps: must be >= 1, got 0``).

Nested sections are dotted parameter names (``diagnostics.rate_warn_hz``), as ROS flattens
nested YAML mappings. A field with ``dynamic=True`` in its metadata takes any type.
"""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter

from sculpt_core import schema


class ParameterError(schema.ConfigError):
    """A node parameter is out of range or of the wrong kind; the message names it."""


_LIST_TYPES = {"FloatList": Parameter.Type.DOUBLE_ARRAY, "IntList": Parameter.Type.INTEGER_ARRAY,
               "StrList": Parameter.Type.STRING_ARRAY, "Vec2": Parameter.Type.DOUBLE_ARRAY,
               "Vec3": Parameter.Type.DOUBLE_ARRAY, "Range": Parameter.Type.DOUBLE_ARRAY}


def descriptor_of(item: dict) -> ParameterDescriptor:
    """The ParameterDescriptor of a schema field: description (with unit and choices),
    constraints in words, and a range when both bounds are given."""
    text = item.get("description") or ""
    if item.get("unit"):
        text += f" [{item['unit']}]"
    constraints = []
    if item.get("choices"):
        constraints.append("one of " + ", ".join(map(str, item["choices"])))
    if item.get("above") is not None:
        constraints.append(f"> {item['above']:g}")
    if item.get("minimum") is not None:
        constraints.append(f">= {item['minimum']:g}")
    if item.get("maximum") is not None:
        constraints.append(f"<= {item['maximum']:g}")
    d = ParameterDescriptor(description=text, additional_constraints="; ".join(constraints),
                            dynamic_typing=bool(item.get("dynamic")))
    lo, hi = item.get("minimum"), item.get("maximum")
    if lo is not None and hi is not None:
        if item["type"] == "int":
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        elif item["type"] == "float":
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def _ros_default(item: dict):
    default = item["default"]
    if isinstance(default, tuple):
        default = list(default)
    if isinstance(default, list) and not default:
        return _LIST_TYPES.get(item["type"], Parameter.Type.STRING_ARRAY)    # typed, no value
    return default


def declare_parameters(node, schema_cls, prefix: str = ""):
    """Declare every field of ``schema_cls`` on ``node`` and return the validated instance of
    what the node was started with (defaults, YAML, -p overrides)."""
    values: dict = {}
    for item in schema.describe(schema_cls):
        name = prefix + item["name"]
        value = node.declare_parameter(name, _ros_default(item), descriptor_of(item)).value
        if value is None:
            value = item["default"]
        if item.get("dynamic"):           # any type given: read as its string form
            value = str(value)
        if isinstance(value, tuple):
            value = list(value)
        section = values
        *parents, leaf = item["name"].split(".")
        for part in parents:
            section = section.setdefault(part, {})
        section[leaf] = list(value) if hasattr(value, "tolist") or isinstance(value, list) \
            else value
    return schema.build(schema_cls, values, "parameters", ParameterError)


__all__ = ["ParameterError", "declare_parameters", "descriptor_of"]
