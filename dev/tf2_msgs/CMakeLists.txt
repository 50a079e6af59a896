# DEVELOPMENT MACHINES ONLY: tf2_msgs/TFMessage for the venv of the ros-jazzy-* wheels (built by
# scripts/bootstrap into the venv's prefix, where the wheels' own interface packages live). The
# robot has the real tf2_msgs from apt.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)

# The wheels' exported *__rosidl_generator_py targets name the include folders of the machine
# they were built on (/opt/python/cp311-cp311/include/python3.11 and its numpy): point every one
# of them at the Python and NumPy found here.
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  if(_target MATCHES "__rosidl_generator_py$")
    set_target_properties(${_target} PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
