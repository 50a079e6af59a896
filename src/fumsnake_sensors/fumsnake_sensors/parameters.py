"""The parameter schemas of link_sensors_node, camera_node, mock_link_boards and mock_camera
(pure: :mod:`fumsnake_nodekit.param_schema`; every default in one place)."""

from __future__ import annotations

from fumsnake_description import topics
from fumsnake_nodekit.param_schema import Schema, Spec, non_empty, not_above, not_below
from fumsnake_nodekit.startup import STARTUP_TIMEOUT_S
from fumsnake_sensors.camera_url import StreamUrl
from fumsnake_sensors.linkboard import BAUD, FRAME_RATE_HZ
from fumsnake_sensors.rtsp import RTSP_TRANSPORTS

PACKAGE = 'fumsnake_sensors'
DEFAULT_PORT_LINK = '/tmp/fumsnake_link_boards'


def _absolute(value: str) -> None:
    if not value.startswith('/'):
        raise ValueError(f'topic_prefix must be absolute, got {value!r}')


def _url(value: str) -> None:
    StreamUrl.parse(value)   # raises ValueError naming the url


def _topic(value: str) -> None:
    if not value or value.endswith('/'):
        raise ValueError(f'image_topic must name a topic, got {value!r}')


LINK_SENSORS_NODE = Schema('link_sensors_node', (
    Spec('robot_config', 'str', '', "robot file: path or name in the config folders (`''` = "
         'fumsnake5.yaml)'),
    Spec('sensors_config', 'str', '', "link-board calibration: path or name (`''` = "
         'link_sensors.yaml)'),
    Spec('port', 'str', '/dev/ttyUSB1', 'serial device of the RS-485 link-board bus',
         check=non_empty('port')),
    Spec('baud', 'int', BAUD, 'bus baud rate', unit='baud', range='[9600, 4000000]'),
    Spec('rate_hz', 'float', FRAME_RATE_HZ, 'poll rate = frame rate of every board; at most what '
         "the configured boards' reply slots allow (1 / (poll + highest address × 500 µs): "
         '245.1 Hz for eight boards), else a start error', unit='Hz', range='[1, 500]'),
    Spec('ir_rate_hz', 'float', 25.0, 'Range publish rate per IR sensor: every k-th frame, k = '
         'round(rate_hz / ir_rate_hz), at most `rate_hz`; Sharp-class rangers update every '
         '~38 ms, so 100 Hz would repeat each reading four times', unit='Hz',
         range='[0.1, 500]'),
    Spec('topic_prefix', 'str', topics.NAMESPACE, 'topics are `<topic_prefix>/<link>/...`',
         check=_absolute),
    Spec('silent_timeout_s', 'float', 0.5, 'a board with no good frame for this long is ERROR',
         unit='s', range='[0.01, 60]', read_only=False),
    Spec('reconnect_min_s', 'float', 0.5, 'first reopen delay after the port is lost', unit='s',
         range='[0.01, 60]'),
    Spec('reconnect_max_s', 'float', 5.0, 'reopen delay doubles up to this', unit='s',
         range='[0.01, 600]'),
    Spec('diagnostics_rate_hz', 'float', 1.0, '`/diagnostics` publish rate', unit='Hz',
         range='[0.1, 50]'),
    Spec('startup_timeout_s', 'float', STARTUP_TIMEOUT_S, 'at start: the bus port not open, '
         'or a board not heard, this long after the node started is ERROR; before, WARN '
         "'connecting' with for how long (a port or board lost after it answered is ERROR at "
         'once)', unit='s', range='[0.1, 600]'),
    Spec('status_hold_s', 'float', 5.0, 'a board is WARN for this long after a frame with a '
         'status bit set (brown-out, power-up after its first frame, saturated cell, IR fault)',
         unit='s', range='[0.1, 3600]', read_only=False),
), rules=(not_above('ir_rate_hz', 'rate_hz'), not_below('reconnect_max_s', 'reconnect_min_s')),
    summary='Polls the link boards (docs/link_board_protocol.md) on one RS-485 port and '
            'publishes per link WrenchStamped, the cell forces (PointCloud2) and eight Range.',
    package=PACKAGE)

CAMERA_NODE = Schema('camera_node', (
    Spec('url', 'str', 'http://127.0.0.1:8080/stream', 'camera stream: `http://` (MJPEG, passed '
         'through) or `rtsp://` (H.264, decoded with PyAV and re-encoded as JPEG); '
         '`user:password@` in the URL for authentication', check=_url),
    Spec('image_topic', 'str', topics.HEAD_CAMERA_IMAGE, 'image_transport base topic; '
         'images go to `<image_topic>/compressed`, CameraInfo to `<namespace>/camera_info`',
         check=_topic),
    Spec('frame_id', 'str', 'head_camera_optical', 'optical frame of the camera (REP-103: z '
         'forward, x right, y down)', check=non_empty('frame_id')),
    Spec('camera_info', 'str', '', "camera_info YAML: path or name (`''` = head_camera.yaml)"),
    Spec('expected_fps', 'float', 30.0, 'frame rate the camera is set to (diagnostics, drop '
         'estimate)', unit='Hz', range='[0.1, 240]', read_only=False),
    Spec('connect_timeout_s', 'float', 2.0, 'TCP connect and HTTP response timeout; RTSP: the '
         'whole session set-up', unit='s', range='[0.05, 60]'),
    Spec('stale_timeout_s', 'float', 1.0, 'no frame for this long: ERROR and reconnect',
         unit='s', range='[0.05, 60]'),
    Spec('startup_timeout_s', 'float', STARTUP_TIMEOUT_S, 'at start: no frame yet this long '
         "after the node started is ERROR; before, WARN 'connecting' with for how long (a "
         'camera lost after its first frame is ERROR at once)', unit='s',
         range='[0.1, 600]'),
    Spec('rtsp_transport', 'str', 'tcp', 'RTSP only: RTP over `tcp` (interleaved in the RTSP '
         'connection: nothing lost, no reordering wait) or `udp`', choices=RTSP_TRANSPORTS),
    Spec('reconnect_min_s', 'float', 0.5, 'first reconnect delay', unit='s',
         range='[0.01, 60]'),
    Spec('reconnect_max_s', 'float', 5.0, 'reconnect delay doubles up to this', unit='s',
         range='[0.01, 600]'),
    Spec('jpeg_quality', 'int', 90, 'JPEG quality (libjpeg scale) of the re-encoded RTSP frames',
         range='[1, 100]'),
    Spec('diagnostics_rate_hz', 'float', 1.0, '`/diagnostics` publish rate', unit='Hz',
         range='[0.1, 50]'),
), rules=(not_below('reconnect_max_s', 'reconnect_min_s'),),
    summary='Publishes the head camera as sensor_msgs/CompressedImage (MJPEG passed through, '
            'RTSP/H.264 decoded and re-encoded as JPEG) and CameraInfo, reconnecting with '
            'back-off.', package=PACKAGE)

MOCK_LINK_BOARDS = Schema('mock_link_boards', (
    Spec('robot_config', 'str', '', "robot file (`''` = fumsnake5.yaml): one board per link"),
    Spec('sensors_config', 'str', '', "link-board calibration (`''` = link_sensors.yaml)"),
    Spec('scene', 'str', '', "scene YAML (contacts, obstacles, silences; `''` = nothing "
         'happens)'),
    Spec('port_link', 'str', DEFAULT_PORT_LINK, 'symlink created to the pty slave: give it to '
         'link_sensors_node as `port`', check=non_empty('port_link')),
    Spec('plant_port', 'str', '', "port file of the simulated robot's plant (the plant node's "
         "`port`): cells and IR from its physics; `''` = the scene's scripted contacts and "
         'obstacles'),
    Spec('port_present', 'bool', True, 'false unplugs the emulated adapter (pty closed, symlink '
         "removed: the host's next read or write fails); true plugs it back in (a new pty under "
         'the same symlink; the boards kept their power: no power-up bit)', read_only=False),
    Spec('silent_links', 'str[]', [], 'boards (link names of the robot) that do not answer polls',
         read_only=False),
    Spec('corrupt_every_n', 'int', 0, 'every n-th reply of every board gets a flipped bit (its '
         'CRC fails); 0 = off', range='[0, 1000000]', read_only=False),
    Spec('status_events', 'str[]', [], 'one-frame status events `<link>.<bit>`, `<bit>` one of '
         '`cell_saturated, ir_fault, brown_out, power_up` (several for one link go into one '
         "frame): each accepted set, and the value at start, puts them into that board's next "
         'frame, once; the value stays as set (set it again for another event)',
         read_only=False),
), summary='Emulated link boards on a pseudo-terminal (load cells and IR rangers from a scene '
           'or from the plant), with fault switches.', package=PACKAGE)

MOCK_CAMERA = Schema('mock_camera', (
    Spec('port', 'int', 8080, 'TCP port on 127.0.0.1 (0 = any free port, logged)',
         range='[0, 65535]'),
    Spec('fps', 'float', 30.0, 'frame rate', unit='Hz', range='[0.1, 240]'),
    Spec('width', 'int', 640, 'image width', unit='px', range='[16, 4096]'),
    Spec('height', 'int', 480, 'image height', unit='px', range='[16, 4096]'),
    Spec('jpeg_quality', 'int', 80, 'JPEG quality of the generated frames', range='[1, 100]'),
    Spec('drop_every_n', 'int', 0, 'withhold every n-th frame (fault injection; 0 = none)',
         range='[0, 1000000]', read_only=False),
    Spec('stall', 'bool', False, 'true: every stream stays connected (new ones too, HTTP headers '
         'and all) but no frame is sent, as a hung encoder; false: frames flow again (those due '
         'meanwhile are never sent: the index jumps)', read_only=False),
    Spec('camera_present', 'bool', True, 'false switches the camera off (every stream cut, '
         'connections refused); true boots it again on the same port with its frame index '
         'from 0; false then true = a camera restart', read_only=False),
), summary='A mock MJPEG IP camera on 127.0.0.1 whose frames carry their index, with fault '
           'switches.', package=PACKAGE)

#: The mocks' parameters, typed (one field each).
MockLinkBoardsSettings = MOCK_LINK_BOARDS.settings_type('MockLinkBoardsSettings')
MockCameraSettings = MOCK_CAMERA.settings_type('MockCameraSettings')
