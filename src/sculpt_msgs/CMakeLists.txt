cmake_minimum_required(VERSION 3.16)
project(sculpt_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(sensor_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Grasp.msg"
  "srv/PredictGrasps.srv"
  "srv/CaptureCloud.srv"
  "srv/HardwareCommand.srv"
  "action/ExecuteGrasp.action"
  "action/Sculpt.action"
  DEPENDENCIES builtin_interfaces sensor_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
