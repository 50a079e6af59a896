"""The servo driver, on the robot's RS-485 adapter or on the mock bus.

    ros2 launch fumsnake_driver driver.launch.py                      # /dev/ttyUSB0
    ros2 launch fumsnake_driver driver.launch.py use_mock:=true       # mock_bus + driver_node

Arguments: ``use_mock`` (default false), ``port`` (default /dev/ttyUSB0; with use_mock the mock's
symlink /tmp/fumsnake_servo_bus), ``robot_config`` (default '' = fumsnake5.yaml).
"""

MOCK_PORT = '/tmp/fumsnake_servo_bus'


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.conditions import IfCondition, UnlessCondition
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    use_mock = LaunchConfiguration('use_mock')
    robot_config = LaunchConfiguration('robot_config')
    port = LaunchConfiguration('port')
    return LaunchDescription([
        DeclareLaunchArgument('use_mock', default_value='false',
                              description='start mock_bus and drive it instead of the robot'),
        DeclareLaunchArgument('port', default_value='/dev/ttyUSB0',
                              description='serial device of the RS-485 adapter'),
        DeclareLaunchArgument('robot_config', default_value='',
                              description="robot file; '' = fumsnake5.yaml"),
        Node(package='fumsnake_driver', executable='mock_bus', name='mock_bus',
             parameters=[{'port': MOCK_PORT, 'robot_config': robot_config}],
             condition=IfCondition(use_mock)),
        Node(package='fumsnake_driver', executable='driver_node', name='driver_node',
             parameters=[{'port': MOCK_PORT, 'robot_config': robot_config}],
             condition=IfCondition(use_mock)),
        Node(package='fumsnake_driver', executable='driver_node', name='driver_node',
             parameters=[{'port': port, 'robot_config': robot_config}],
             condition=UnlessCondition(use_mock)),
    ])
