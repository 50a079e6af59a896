"""The names of the stack's topics, in one place: every node, tool and script of ``src/`` and
``scripts/`` takes them from here (a test fails on a topic name written anywhere else there).
docs/interfaces.md documents them; the tests keep their own literals on purpose, because they
check the contract, which a constant would follow if it changed. Pure: no rclpy.
"""

from __future__ import annotations

#: The stack's own namespace; the link sensors' default ``topic_prefix``.
NAMESPACE = '/fumsnake'
#: gait_node → driver_node and dynamics_node (trajectory_msgs/JointTrajectory).
JOINT_COMMANDS = f'{NAMESPACE}/joint_commands'
#: driver_node's measured joints (sensor_msgs/JointState).
JOINT_STATES = '/joint_states'
PREDICTED_EFFORT = f'{NAMESPACE}/predicted_effort'
EFFORT_RESIDUAL = f'{NAMESPACE}/effort_residual'
#: The dynamics model's own outputs (odometry, markers) live under this.
MODEL_NAMESPACE = f'{NAMESPACE}/model'
MODEL_ODOMETRY = f'{MODEL_NAMESPACE}/odometry'
MODEL_MARKERS = f'{MODEL_NAMESPACE}/markers'
#: The simulated robot's ground truth (the plant node) lives under this.
PLANT_PREFIX = f'{NAMESPACE}/plant'
PLANT_JOINT_STATES = f'{PLANT_PREFIX}/joint_states'
PLANT_ODOMETRY = f'{PLANT_PREFIX}/odometry'
PLANT_LINK_POSES = f'{PLANT_PREFIX}/link_poses'
#: The head camera's namespace and its image (camera_node's default ``image_topic``).
HEAD_CAMERA_NAMESPACE = f'{NAMESPACE}/head_camera'
HEAD_CAMERA_IMAGE = f'{HEAD_CAMERA_NAMESPACE}/image_raw'
DIAGNOSTICS = '/diagnostics'
TF = '/tf'
TF_STATIC = '/tf_static'
PARAMETER_EVENTS = '/parameter_events'


def link_topic(link: str, name: str, prefix: str = NAMESPACE) -> str:
    """A link sensor's topic ``<prefix>/<link>/<name>`` (``name``: contact_wrench,
    cell_forces, ir<k>); the plant's ground truth with ``prefix=PLANT_PREFIX``."""
    return f'{prefix}/{link}/{name}'


def contact_wrench(link: str, prefix: str = NAMESPACE) -> str:
    return link_topic(link, 'contact_wrench', prefix)


def cell_forces(link: str, prefix: str = NAMESPACE) -> str:
    return link_topic(link, 'cell_forces', prefix)


def compressed(image_topic: str) -> str:
    """image_transport's compressed image of ``image_topic``."""
    return f'{image_topic}/compressed'


def camera_info(image_topic: str) -> str:
    """image_transport naming: ``/ns/image_raw`` → ``/ns/camera_info``."""
    ns = image_topic.rsplit('/', 1)[0] if '/' in image_topic else ''
    return f'{ns}/camera_info' if ns or image_topic.startswith('/') else 'camera_info'
