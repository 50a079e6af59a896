"""What every node of the FUM-Snake 5 stack is built from: the parameter schema engine
(param_schema, errors) and its ROS side (ros_schema), the Jazzy main loop and diagnostics
(ros_node), levels, start-up grading (startup), pacing, the command-source filter
(command_sources and its ROS side ros_command_sources), fixed-layout publishing (ros_cdr),
child processes, OS scheduling and the simulated robot's plant port. Pure except the ros_*
modules."""
