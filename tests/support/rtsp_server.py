#!/usr/bin/python3
"""A test RTSP camera: the GStreamer RTSP server (Debian's gir1.2-gst-rtsp-server-1.0) serving
H.264 of the known frames of ``rtsp_frames.py`` on 127.0.0.1.

Run with the distribution's Python (``/usr/bin/python3``, which has python3-gi), not the venv:

    /usr/bin/python3 tests/support/rtsp_server.py --port 8554 --timeline /tmp/t.txt

Pipeline per session: appsrc (I420 frames pushed by a thread at their due time, stamped with
it: RTP timestamps on the frame grid like a camera's) ! x264enc
(tune=zerolatency: no B-frames, no look-ahead; IDR every ``--gop`` frames) ! rtph264pay, one
shared media for every client, RTP over TCP (interleaved) or UDP as the client asks. Frame n is
due at ``t0 + n / fps`` on one clock for the whole server life, so a client that reconnects
sees the frames it missed as a jump. A late pusher (a loaded machine) still pushes every frame,
stamped with its due time: any frame missing at a client was lost on the way, never skipped.
``--timeline`` gets one line ``<n> <pushed ns> <sent ns>`` per frame (wall clock): when the
raw frame went into the encoder and when its encoded frame left x264enc for the payloader (the
RTP packets are on the socket about 0.5 ms later), from which the tests measure latency.
``--user`` / ``--password`` require authentication (``--auth digest``, the default, or
``basic``). Prints ``READY <port> <wall-clock ns>`` on stdout when it accepts connections and
``CLIENT <wall-clock ns>`` when a client connects; SIGINT or SIGTERM stops it.
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path
import signal
import sys
import threading
import time

import gi

gi.require_version('Gst', '1.0')
gi.require_version('GstRtsp', '1.0')
gi.require_version('GstRtspServer', '1.0')
from gi.repository import GLib, Gst, GstRtsp, GstRtspServer  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rtsp_frames import FrameSource  # noqa: E402


class Pusher:
    """Pushes frame n into the media's appsrc at t0 + n/fps until the media goes away."""

    def __init__(self, media, source: FrameSource, fps: float, t0: float, timeline):
        self.pipeline = pipeline = media.get_element()
        self.appsrc = pipeline.get_child_by_name('src')
        self.source, self.fps, self.t0 = source, fps, t0
        self.timeline = timeline
        self.stop = threading.Event()
        # x264enc (zerolatency: no B-frames, no look-ahead, no frame dropping) outputs one
        # encoded frame per input frame, in order: the k-th buffer leaving it is the k-th pushed
        self._pushed: collections.deque[tuple[int, int]] = collections.deque()
        enc_src = pipeline.get_child_by_name('enc').get_static_pad('src')
        enc_src.add_probe(Gst.PadProbeType.BUFFER, self._on_encoded)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _on_encoded(self, _pad, _info):
        sent_ns = time.time_ns()
        if self._pushed:
            n, pushed_ns = self._pushed.popleft()
            if self.timeline is not None:
                self.timeline.write(f'{n} {pushed_ns} {sent_ns}\n')
                self.timeline.flush()
        return Gst.PadProbeReturn.OK

    def _run(self):
        duration = int(Gst.SECOND / self.fps)
        n = int((time.time() - self.t0) * self.fps) + 1
        while not self.stop.is_set():
            due = self.t0 + n / self.fps
            delay = due - time.time()
            if delay > 0:
                self.stop.wait(delay)
                if self.stop.is_set():
                    return
            clock = self.pipeline.get_clock()
            if self.pipeline.current_state != Gst.State.PLAYING or clock is None:
                n += 1                  # not streaming yet: nothing to stamp against
                continue
            # the frame's due time as running time: a camera's steady capture clock, so the
            # RTP timestamps are on the frame grid whatever the jitter of this thread
            late_ns = int((time.time() - due) * Gst.SECOND)
            running = clock.get_time() - self.pipeline.get_base_time()
            buf = Gst.Buffer.new_wrapped(self.source.frame(n))
            buf.pts = max(0, running - late_ns)
            buf.duration = duration
            self._pushed.append((n, time.time_ns()))
            ret = self.appsrc.emit('push-buffer', buf)
            if ret != Gst.FlowReturn.OK:
                return
            n += 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--port', type=int, required=True)
    parser.add_argument('--path', default='/head')
    parser.add_argument('--fps', type=int, default=30)
    parser.add_argument('--width', type=int, default=640)
    parser.add_argument('--height', type=int, default=480)
    parser.add_argument('--bitrate-kbps', type=int, default=3000)
    parser.add_argument('--gop', type=int, default=30, help='IDR interval in frames')
    parser.add_argument('--user', default='')
    parser.add_argument('--password', default='')
    parser.add_argument('--auth', choices=('digest', 'basic'), default='digest')
    parser.add_argument('--timeline', type=Path, help='write "<n> <push ns>" per frame')
    args = parser.parse_args()

    Gst.init(None)
    source = FrameSource(args.width, args.height)
    timeline = open(args.timeline, 'a') if args.timeline else None
    t0 = time.time()
    pushers: list[Pusher] = []

    server = GstRtspServer.RTSPServer()
    server.set_address('127.0.0.1')
    server.set_service(str(args.port))
    factory = GstRtspServer.RTSPMediaFactory()
    factory.set_launch(
        f'( appsrc name=src is-live=true format=time '
        f'caps=video/x-raw,format=I420,width={args.width},height={args.height},'
        f'framerate={args.fps}/1,colorimetry=bt601 '
        f'! x264enc name=enc tune=zerolatency speed-preset=superfast bitrate={args.bitrate_kbps} '
        f'key-int-max={args.gop} threads=1 sliced-threads=false '
        f'! video/x-h264,profile=high ! rtph264pay name=pay0 pt=96 config-interval=-1 )')
    factory.set_shared(True)
    factory.set_protocols(GstRtsp.RTSPLowerTrans.TCP | GstRtsp.RTSPLowerTrans.UDP)

    def on_configure(_factory, media):
        pusher = Pusher(media, source, float(args.fps), t0, timeline)
        pushers.append(pusher)
        media.connect('unprepared', lambda _m: pusher.stop.set())

    factory.connect('media-configure', on_configure)
    if args.user:
        auth = GstRtspServer.RTSPAuth()
        token = GstRtspServer.RTSPToken()
        token.set_string(GstRtspServer.RTSP_TOKEN_MEDIA_FACTORY_ROLE, 'user')
        if args.auth == 'digest':
            auth.set_supported_methods(GstRtsp.RTSPAuthMethod.DIGEST)
            auth.add_digest(args.user, args.password, token)
        else:
            auth.set_supported_methods(GstRtsp.RTSPAuthMethod.BASIC)
            auth.add_basic(GstRtspServer.RTSPAuth.make_basic(args.user, args.password), token)
        server.set_auth(auth)
        factory.add_role_from_structure(Gst.Structure.new_from_string(
            'user, media.factory.access=(boolean)true, media.factory.construct=(boolean)true'))
    server.get_mount_points().add_factory(args.path, factory)
    server.connect('client-connected',
                   lambda _server, _client: print(f'CLIENT {time.time_ns()}', flush=True))
    if server.attach(None) == 0:
        print(f'cannot listen on 127.0.0.1:{args.port}', file=sys.stderr)
        return 1

    loop = GLib.MainLoop()

    def quit_loop(*_):
        loop.quit()
        return GLib.SOURCE_REMOVE

    for sig in (signal.SIGINT, signal.SIGTERM):
        GLib.unix_signal_add(GLib.PRIORITY_HIGH, sig, quit_loop)
    print(f'READY {args.port} {time.time_ns()}', flush=True)
    loop.run()
    for pusher in pushers:
        pusher.stop.set()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
