"""tf2 messages <-> sculpt_core.frames.Transform, and the QoS tf2_ros uses for them.

tf2_msgs/TFMessage of geometry_msgs/TransformStamped on /tf_static (one latched message with
every static transform of a publisher, as tf2_ros' StaticTransformBroadcaster sends it) and /tf.
"""
from __future__ import annotations

from geometry_msgs.msg import TransformStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

from sculpt_core.frames import Transform
from sculpt_core.transforms import make_transform, matrix_to_quaternion

# tf2_ros::StaticBroadcasterQoS and DynamicBroadcasterQoS, and StaticListenerQoS: a listener
# keeps 100, since every static broadcaster's latched message arrives at once on subscription
# (with depth 1 only the last publisher's would be kept)
STATIC_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATIC_LISTENER_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
DYNAMIC_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def to_msg(t: Transform, stamp) -> TransformStamped:
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id, msg.child_frame_id = t.parent, t.child
    x, y, z = (float(v) for v in t.matrix[:3, 3])
    msg.transform.translation.x, msg.transform.translation.y = x, y
    msg.transform.translation.z = z
    qx, qy, qz, qw = (float(v) for v in matrix_to_quaternion(t.matrix[:3, :3]))
    r = msg.transform.rotation
    r.x, r.y, r.z, r.w = qx, qy, qz, qw
    return msg


def tf_message(transforms, stamp) -> TFMessage:
    return TFMessage(transforms=[to_msg(t, stamp) for t in transforms])


def from_msg(msg: TransformStamped) -> Transform:
    p, q = msg.transform.translation, msg.transform.rotation
    return Transform(msg.header.frame_id, msg.child_frame_id,
                     make_transform([p.x, p.y, p.z], [q.x, q.y, q.z, q.w]))


def from_tf_message(msg: TFMessage) -> list[Transform]:
    return [from_msg(t) for t in msg.transforms]
