"""Launch the gait node alone: ``ros2 launch fumsnake_gait gait.launch.py gait:=sidewinding``.

Arguments: ``robot_config`` (file or installed name), ``gait`` (preset), ``autostart``,
``rate_hz``, ``params_file`` (a ROS parameter file; default: the installed gait_node.yaml).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    default_params = PathJoinSubstitution(
        [FindPackageShare('fumsnake_description'), 'config', 'gait_node.yaml'])
    return LaunchDescription([
        DeclareLaunchArgument('robot_config', default_value='fumsnake5.yaml'),
        DeclareLaunchArgument('gait', default_value='sidewinding'),
        DeclareLaunchArgument('autostart', default_value='true'),
        DeclareLaunchArgument('rate_hz', default_value='100.0'),
        DeclareLaunchArgument('params_file', default_value=default_params),
        Node(
            package='fumsnake_gait', executable='gait_node', name='gait_node', output='screen',
            parameters=[
                LaunchConfiguration('params_file'),
                {'robot_config': LaunchConfiguration('robot_config'),
                 'gait': LaunchConfiguration('gait'),
                 'autostart': ParameterValue(LaunchConfiguration('autostart'), value_type=bool),
                 'rate_hz': ParameterValue(LaunchConfiguration('rate_hz'), value_type=float)},
            ],
        ),
    ])
