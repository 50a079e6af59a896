"""mock_camera: an MJPEG-over-HTTP camera on 127.0.0.1 whose frames carry their index.

Part of the mock hardware for camera_node (``url: http://127.0.0.1:<port>/stream``). Listens on
the loopback interface only. Stopping this node pulls the plug. The fault switches
(``drop_every_n``, ``stall``, ``camera_present``) may be set at run time
(``ros2 param set /mock_camera stall true``); an invalid value is refused with the reason.
"""

from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from fumsnake_description.node_support import (
    ERROR,
    OK,
    WARN,
    DiagnosticsPublisher,
    make_status,
    run_node,
)
from fumsnake_sensors.mock.camera_server import STREAM_PATH, MockCameraServer
from fumsnake_sensors.ros_params import ParamSpec, declare, print_help, wants_help

NAME = 'mock_camera'

FAULT_PARAMS = (
    ParamSpec('drop_every_n', 0, 'withhold every n-th frame (fault injection; 0 = none)', '', 0,
              1000000, read_only=False),
    ParamSpec('stall', False, 'true: every stream stays connected (new ones too) but no frame '
              'is sent, as a hung encoder; false: frames flow again (those due meanwhile are '
              'never sent)', read_only=False),
    ParamSpec('camera_present', True, 'false switches the camera off (streams cut, connections '
              'refused); true boots it again on the same port, frame index from 0 (false then '
              'true = a camera restart)', read_only=False),
)
PARAMS = (
    ParamSpec('port', 8080, 'TCP port on 127.0.0.1 (0 = any free port, logged)', '', 0, 65535),
    ParamSpec('fps', 30.0, 'frame rate', 'Hz', 0.1, 240.0),
    ParamSpec('width', 640, 'image width', 'px', 16, 4096),
    ParamSpec('height', 480, 'image height', 'px', 16, 4096),
    ParamSpec('jpeg_quality', 80, 'JPEG quality of the generated frames', '', 1, 100),
) + FAULT_PARAMS
_FAULT_NAMES = {spec.name for spec in FAULT_PARAMS}


class MockCamera(Node):
    def __init__(self):
        super().__init__(NAME)
        self._values = declare(self, PARAMS)
        self.server: MockCameraServer | None = None
        self._bind_error = ''
        self._diag = DiagnosticsPublisher(self)
        if self._values['camera_present']:
            self._start_server()
        self.add_on_set_parameters_callback(self._on_set)
        self.create_timer(1.0, self._tick)

    def _start_server(self):
        v = self._values
        try:
            if self.server is None:
                self.server = MockCameraServer(port=v['port'], fps=v['fps'], width=v['width'],
                                               height=v['height'], quality=v['jpeg_quality'],
                                               drop_every_n=v['drop_every_n'])
                self.server.stall = v['stall']
            else:
                self.server.set_present(True)
        except OSError as exc:   # port taken: stay up, report, retry every tick
            if not self._bind_error:
                self.get_logger().error(f'cannot listen on 127.0.0.1:{v["port"]}: {exc}; '
                                        'retrying')
            self._bind_error = str(exc)
            return
        self._bind_error = ''
        self.url = f'http://127.0.0.1:{self.server.port}{STREAM_PATH}'
        self.get_logger().info(f'serving {v["width"]}x{v["height"]} MJPEG at {v["fps"]:g} fps '
                               f'on {self.url}')

    def _on_set(self, params) -> SetParametersResult:
        new = dict(self._values)
        for param in params:
            if param.name not in _FAULT_NAMES:
                return SetParametersResult(successful=False,
                                           reason=f'{param.name} is read-only: restart the node')
            new[param.name] = param.value
        for name in ('stall', 'camera_present'):
            if not isinstance(new[name], bool):
                return SetParametersResult(successful=False,
                                           reason=f'{name} must be a bool, got {new[name]!r}')
        n = new['drop_every_n']
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= 1000000:
            return SetParametersResult(
                successful=False, reason=f'drop_every_n must be an integer 0..1000000, got {n!r}')
        self._values = new
        s = self.server
        if s is not None:
            s.set_drop_every_n(n)
            s.stall = new['stall']
        if new['camera_present'] and (s is None or not s.present):
            self._start_server()   # a taken port is reported and retried by the tick
        elif not new['camera_present'] and s is not None and s.present:
            s.set_present(False)
            self.get_logger().info('camera switched off (camera_present=false)')
        return SetParametersResult(successful=True)

    def _tick(self):
        v = self._values
        s = self.server
        if v['camera_present'] and (s is None or not s.present):
            self._start_server()
            s = self.server
        if not v['camera_present']:
            status = make_status(f'{NAME}: server', hardware_id=f'127.0.0.1:{v["port"]}',
                                 level=WARN, message='camera off (camera_present=false)',
                                 values=self._fault_values())
        elif s is None or not s.present:
            status = make_status(f'{NAME}: server',
                                 hardware_id=f'127.0.0.1:{v["port"]}',
                                 level=ERROR, message=f'cannot listen: {self._bind_error}')
        else:
            status = make_status(
                f'{NAME}: server', hardware_id=self.url,
                level=WARN if v['stall'] else OK,
                message='stalled (stall=true)' if v['stall'] else 'serving',
                values={'clients': s.clients, 'frames_sent': s.frames_sent,
                        'frames_skipped': s.frames_skipped,
                        'frames_dropped_on_purpose': s.frames_dropped,
                        'frames_stalled': s.frames_stalled, 'restarts': s.restarts,
                        'frame_index': s.frame_index(), **self._fault_values()})
        self._diag.publish([status])

    def _fault_values(self) -> dict:
        v = self._values
        return {name: v[name] for name in ('drop_every_n', 'stall', 'camera_present')}

    def destroy_node(self):
        if self.server is not None:
            self.server.close()
        super().destroy_node()


def main(args=None):
    if wants_help(args):
        print_help(NAME, __doc__.strip().splitlines()[0], PARAMS)
        return 0
    return run_node(MockCamera, args)


if __name__ == '__main__':
    raise SystemExit(main())
