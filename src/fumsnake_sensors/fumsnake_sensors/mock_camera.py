"""mock_camera: an MJPEG-over-HTTP camera on 127.0.0.1 whose frames carry their index.

Part of the mock hardware for camera_node (``url: http://127.0.0.1:<port>/stream``). Listens on
the loopback interface only. Stopping this node pulls the plug.
"""

from __future__ import annotations

from rclpy.node import Node

from fumsnake_description.node_support import (
    ERROR,
    OK,
    DiagnosticsPublisher,
    make_status,
    run_node,
)
from fumsnake_sensors.mock.camera_server import STREAM_PATH, MockCameraServer
from fumsnake_sensors.ros_params import ParamSpec, declare, print_help, wants_help

NAME = 'mock_camera'

PARAMS = (
    ParamSpec('port', 8080, 'TCP port on 127.0.0.1 (0 = any free port, logged)', '', 0, 65535),
    ParamSpec('fps', 30.0, 'frame rate', 'Hz', 0.1, 240.0),
    ParamSpec('width', 640, 'image width', 'px', 16, 4096),
    ParamSpec('height', 480, 'image height', 'px', 16, 4096),
    ParamSpec('jpeg_quality', 80, 'JPEG quality of the generated frames', '', 1, 100),
    ParamSpec('drop_every_n', 0, 'withhold every n-th frame (fault injection; 0 = none)', '', 0,
              1000000),
)


class MockCamera(Node):
    def __init__(self):
        super().__init__(NAME)
        self._values = declare(self, PARAMS)
        self.server: MockCameraServer | None = None
        self._bind_error = ''
        self._diag = DiagnosticsPublisher(self)
        self._start_server()
        self.create_timer(1.0, self._tick)

    def _start_server(self):
        v = self._values
        try:
            self.server = MockCameraServer(port=v['port'], fps=v['fps'], width=v['width'],
                                           height=v['height'], quality=v['jpeg_quality'],
                                           drop_every_n=v['drop_every_n'])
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

    def _tick(self):
        if self.server is None:
            self._start_server()
        s = self.server
        if s is None:
            status = make_status(f'{NAME}: server',
                                 hardware_id=f'127.0.0.1:{self._values["port"]}',
                                 level=ERROR, message=f'cannot listen: {self._bind_error}')
        else:
            status = make_status(
                f'{NAME}: server', hardware_id=self.url, level=OK, message='serving',
                values={'clients': s.clients, 'frames_sent': s.frames_sent,
                        'frames_skipped': s.frames_skipped,
                        'frames_dropped_on_purpose': s.frames_dropped,
                        'frame_index': s.frame_index()})
        self._diag.publish([status])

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
