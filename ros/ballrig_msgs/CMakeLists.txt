cmake_minimum_required(VERSION 3.8)
project(ballrig_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/BallDetection.msg"
  "msg/PoseKeypoints.msg"
  "msg/ShotEvent.msg"
  "msg/BallState.msg"
  "msg/BallBounce.msg"
  "msg/SpinLabel.msg"
  "msg/LandingPrediction.msg"
  "msg/LandingError.msg"
  "msg/LandingAnswer.msg"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
