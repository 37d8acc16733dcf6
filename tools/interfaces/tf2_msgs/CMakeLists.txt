# tf2_msgs as ROS 2 Jazzy defines it (ros2/geometry2, branch jazzy), for a venv that holds ROS
# from PyPI wheels, where tf2_msgs is not on the index. Same package, type names and fields,
# so the type hashes match and real tf2 listeners read what we publish. Not under src/: on a
# full ROS install the system's tf2_msgs is used and colcon never sees this copy.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TF2Error.msg"
  "msg/TFMessage.msg"
  "srv/FrameGraph.srv"
  "action/LookupTransform.action"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
