"""mock_camera: an MJPEG-over-HTTP camera on 127.0.0.1 whose frames carry their index.

Part of the mock hardware for camera_node (``url: http://127.0.0.1:<port>/stream``). Listens on
the loopback interface only. Stopping this node pulls the plug. The fault switches
(``drop_every_n``, ``stall``, ``camera_present``) may be set at run time
(``ros2 param set /mock_camera stall true``); an invalid value is refused with the reason.
"""

from __future__ import annotations

from rclpy.node import Node

from fumsnake_nodekit.levels import Level
from fumsnake_nodekit.param_schema import print_help_if_asked
from fumsnake_nodekit.ros_node import (
    DiagnosticsPublisher,
    destroyed_if_init_fails,
    make_status,
    run_node,
)
from fumsnake_nodekit.ros_schema import NodeParameters
from fumsnake_sensors.mock.camera_server import STREAM_PATH, MockCameraServer
from fumsnake_sensors.parameters import MOCK_CAMERA, MockCameraSettings

NAME = MOCK_CAMERA.node


class MockCameraNode(Node):
    @destroyed_if_init_fails
    def __init__(self, **node_kwargs):
        super().__init__(NAME, **node_kwargs)
        self._schema_params = NodeParameters(self, MOCK_CAMERA)
        self.settings = MockCameraSettings.from_values(self._schema_params.declare())
        self.server: MockCameraServer | None = None
        self._bind_error = ''
        self._diag = DiagnosticsPublisher(self)
        if self.settings.camera_present:
            self._start_server()
        self._schema_params.guard(apply=self._on_set)
        self.create_timer(1.0, self._tick)

    def _start_server(self):
        v = self.settings
        try:
            if self.server is None:
                self.server = MockCameraServer(port=v.port, fps=v.fps, width=v.width,
                                               height=v.height, quality=v.jpeg_quality,
                                               drop_every_n=v.drop_every_n)
                self.server.stall = v.stall
            else:
                self.server.set_present(True)
        except OSError as exc:   # port taken: stay up, report, retry every tick
            if not self._bind_error:
                self.get_logger().error(f'cannot listen on 127.0.0.1:{v.port}: {exc}; '
                                        'retrying')
            self._bind_error = str(exc)
            return
        self._bind_error = ''
        self.url = f'http://127.0.0.1:{self.server.port}{STREAM_PATH}'
        self.get_logger().info(f'serving {v.width}x{v.height} MJPEG at {v.fps:g} fps '
                               f'on {self.url}')

    def _on_set(self, changes: dict, new: dict) -> None:
        self.settings = v = MockCameraSettings.from_values(new)
        s = self.server
        if s is not None:
            s.set_drop_every_n(v.drop_every_n)
            s.stall = v.stall
        if v.camera_present and (s is None or not s.present):
            self._start_server()   # a taken port is reported and retried by the tick
        elif not v.camera_present and s is not None and s.present:
            s.set_present(False)
            self.get_logger().info('camera switched off (camera_present=false)')

    def _tick(self):
        v = self.settings
        s = self.server
        if v.camera_present and (s is None or not s.present):
            self._start_server()
            s = self.server
        if not v.camera_present:
            status = make_status(f'{NAME}: server', hardware_id=f'127.0.0.1:{v.port}',
                                 level=Level.WARN, message='camera off (camera_present=false)',
                                 values=self._fault_values())
        elif s is None or not s.present:
            status = make_status(f'{NAME}: server',
                                 hardware_id=f'127.0.0.1:{v.port}',
                                 level=Level.ERROR, message=f'cannot listen: {self._bind_error}')
        else:
            status = make_status(
                f'{NAME}: server', hardware_id=self.url,
                level=Level.WARN if v.stall else Level.OK,
                message='stalled (stall=true)' if v.stall else 'serving',
                values={'clients': s.clients, 'frames_sent': s.frames_sent,
                        'frames_skipped': s.frames_skipped,
                        'frames_dropped_on_purpose': s.frames_dropped,
                        'frames_stalled': s.frames_stalled, 'restarts': s.restarts,
                        'frame_index': s.frame_index(), **self._fault_values()})
        self._diag.publish([status])

    def _fault_values(self) -> dict:
        v = self.settings
        return {'drop_every_n': v.drop_every_n, 'stall': v.stall,
                'camera_present': v.camera_present}

    def destroy_node(self):
        if self.server is not None:
            self.server.close()
        super().destroy_node()


def main(args=None):
    if print_help_if_asked(MOCK_CAMERA, args):
        return 0
    return run_node(MockCameraNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
