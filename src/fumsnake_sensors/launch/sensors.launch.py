"""The FUM-Snake 5 sensors: link boards and head camera, on the robot or against the mocks.

    ros2 launch fumsnake_sensors sensors.launch.py                      # real boards and camera
    ros2 launch fumsnake_sensors sensors.launch.py use_mock:=true scene:=/path/scene.yaml

Arguments: use_mock (false), robot_config (''), port (/dev/ttyUSB1), camera_url
(http://127.0.0.1:8080/stream), scene ('' = quiet), mock_port_link (/tmp/fumsnake_link_boards).
The launch imports are inside generate_launch_description() so the file can be inspected where
launch is not installed.
"""

PACKAGE = 'fumsnake_sensors'


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.conditions import IfCondition, UnlessCondition
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    use_mock = LaunchConfiguration('use_mock')
    robot_config = LaunchConfiguration('robot_config')
    port = LaunchConfiguration('port')
    link = LaunchConfiguration('mock_port_link')
    url = LaunchConfiguration('camera_url')
    return LaunchDescription([
        DeclareLaunchArgument('use_mock', default_value='false',
                              description='start mock_link_boards and mock_camera instead of '
                                          'talking to the hardware'),
        DeclareLaunchArgument('robot_config', default_value='',
                              description="robot file ('' = fumsnake5.yaml)"),
        DeclareLaunchArgument('port', default_value='/dev/ttyUSB1',
                              description='RS-485 port of the link boards'),
        DeclareLaunchArgument('camera_url', default_value='http://127.0.0.1:8080/stream',
                              description='head camera stream'),
        DeclareLaunchArgument('scene', default_value='',
                              description='scene YAML for the mock boards'),
        DeclareLaunchArgument('mock_port_link', default_value='/tmp/fumsnake_link_boards',
                              description='pty symlink of the mock boards'),
        Node(package=PACKAGE, executable='mock_link_boards', name='mock_link_boards',
             condition=IfCondition(use_mock),
             parameters=[{'robot_config': robot_config, 'port_link': link,
                          'scene': LaunchConfiguration('scene')}]),
        Node(package=PACKAGE, executable='mock_camera', name='mock_camera',
             condition=IfCondition(use_mock), parameters=[{'port': 8080}]),
        Node(package=PACKAGE, executable='link_sensors_node', name='link_sensors_node',
             condition=UnlessCondition(use_mock),
             parameters=[{'robot_config': robot_config, 'port': port}]),
        Node(package=PACKAGE, executable='link_sensors_node', name='link_sensors_node',
             condition=IfCondition(use_mock),
             parameters=[{'robot_config': robot_config, 'port': link}]),
        Node(package=PACKAGE, executable='camera_node', name='camera_node',
             parameters=[{'url': url}]),
    ])
