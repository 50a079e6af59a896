"""The simulated FUM-Snake 5: ``ros2 launch fumsnake_bringup sim.launch.py``.

``robot.launch.py`` with ``use_mock:=true``: the mock servo bus (Protocol 1.0 on a pty, wire
timing on, loads from the dynamics prediction), mock link boards and mock camera, and the real
robot's nodes unchanged, pointed at them through ``config/sim.params.yaml``.

Arguments: ``robot_config`` (fumsnake5.yaml), ``gait`` (sidewinding).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    config_dir = PathJoinSubstitution([FindPackageShare('fumsnake_description'), 'config'])
    robot = PathJoinSubstitution([FindPackageShare('fumsnake_bringup'), 'launch',
                                  'robot.launch.py'])
    return LaunchDescription([
        DeclareLaunchArgument('robot_config', default_value='fumsnake5.yaml'),
        DeclareLaunchArgument('gait', default_value='sidewinding'),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(robot), launch_arguments={
            'use_mock': 'true',
            'robot_config': LaunchConfiguration('robot_config'),
            'gait': LaunchConfiguration('gait'),
            'port': '/tmp/fumsnake_servo_bus',
            'sensors_port': '/tmp/fumsnake_link_boards',
            'camera_url': 'http://127.0.0.1:8080/stream',
            'params_file': PathJoinSubstitution([config_dir, 'sim.params.yaml']),
        }.items()),
    ])
