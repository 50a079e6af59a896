"""The whole FUM-Snake 5: ``ros2 launch fumsnake_bringup robot.launch.py``.

On the robot's ARM board this starts the driver (RX-64 bus), the link-board and camera nodes,
the gait and the dynamics (torque prediction, over-current risk). ``use_mock:=true`` replaces
the hardware by the mock bus, mock link boards and mock camera (that is ``sim.launch.py``).

Arguments: ``use_mock`` (false), ``robot_config`` (fumsnake5.yaml), ``gait`` (sidewinding),
``port`` (servo bus, /dev/ttyUSB0), ``sensors_port`` (link-board bus, /dev/ttyUSB1),
``camera_url``, ``use_dynamics`` (true; false to run dynamics_node on a base station),
``params_file`` (default: the installed config/robot.params.yaml), ``dds_profile`` (the Fast DDS
profile every node loads: ``$FASTRTPS_DEFAULT_PROFILES_FILE`` when set, else the installed
config/fastdds.xml, which makes reliable streams repair a lost sample within 0.1 s).

The robot's own nodes restart themselves RESPAWN_DELAY_S after they exit (a crash; on Ctrl-C
launch stops them for good): a restarted driver_node starts its goals from the measured
positions and ramps to the command (docs/driver.md), a restarted gait_node ramps its wave in.
The mocks are not restarted (a test or the simulation should see one fail).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import EnvironmentVariable, LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

#: Seconds between a robot node's exit and its restart: time for a dead driver's bus loop to
#: torque off and close the port (it does on its pipe's end, in milliseconds).
RESPAWN_DELAY_S = 2.0


def generate_launch_description():
    config_dir = PathJoinSubstitution([FindPackageShare('fumsnake_description'), 'config'])
    params_file = LaunchConfiguration('params_file')
    robot_config = {'robot_config': LaunchConfiguration('robot_config')}
    use_mock = IfCondition(LaunchConfiguration('use_mock'))

    def node(package, executable, extra=None, condition=None, respawn=False):
        return Node(package=package, executable=executable, name=executable, output='screen',
                    parameters=[params_file, robot_config, extra or {}], condition=condition,
                    respawn=respawn, respawn_delay=RESPAWN_DELAY_S if respawn else None)

    return LaunchDescription([
        DeclareLaunchArgument('use_mock', default_value='false',
                              description='mock hardware instead of the robot'),
        DeclareLaunchArgument('robot_config', default_value='fumsnake5.yaml'),
        DeclareLaunchArgument('gait', default_value='sidewinding'),
        DeclareLaunchArgument('port', default_value='/dev/ttyUSB0',
                              description='RS-485 adapter of the servo bus'),
        DeclareLaunchArgument('sensors_port', default_value='/dev/ttyUSB1',
                              description='RS-485 adapter of the link boards'),
        DeclareLaunchArgument('camera_url', default_value='http://127.0.0.1:8080/stream',
                              description='head camera stream (MJPEG over HTTP or RTSP): '
                                          'set it to the IP camera of the head'),
        DeclareLaunchArgument('use_dynamics', default_value='true',
                              description='run dynamics_node here (false: on a base station)'),
        DeclareLaunchArgument('params_file', default_value=PathJoinSubstitution(
            [config_dir, 'robot.params.yaml'])),
        DeclareLaunchArgument('dds_profile', default_value=EnvironmentVariable(
            'FASTRTPS_DEFAULT_PROFILES_FILE',
            default_value=PathJoinSubstitution([config_dir, 'fastdds.xml']))),
        SetEnvironmentVariable('FASTRTPS_DEFAULT_PROFILES_FILE',
                               LaunchConfiguration('dds_profile')),
        # the simulated robot: its physics (one MuJoCo world) and the mock hardware in front
        node('fumsnake_sim', 'plant', None, use_mock),
        node('fumsnake_driver', 'mock_bus', {'port': LaunchConfiguration('port')}, use_mock),
        node('fumsnake_sensors', 'mock_link_boards',
             {'port_link': LaunchConfiguration('sensors_port')}, use_mock),
        node('fumsnake_sensors', 'mock_camera', None, use_mock),
        # the robot side: the same nodes on the robot and in the simulation, restarted
        node('fumsnake_driver', 'driver_node', {'port': LaunchConfiguration('port')},
             respawn=True),
        node('fumsnake_sensors', 'link_sensors_node',
             {'port': LaunchConfiguration('sensors_port')}, respawn=True),
        node('fumsnake_sensors', 'camera_node', {'url': LaunchConfiguration('camera_url')},
             respawn=True),
        node('fumsnake_gait', 'gait_node', {'gait': LaunchConfiguration('gait')},
             respawn=True),
        node('fumsnake_dynamics', 'dynamics_node', None,
             IfCondition(LaunchConfiguration('use_dynamics')), respawn=True),
    ])
