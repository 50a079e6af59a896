"""mjpeg: the multipart parser and the HTTP GET that opens a stream (the URL: test_camera_url;
camera_info: test_camera_info; RTSP: test_rtsp)."""

import socket

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from fumsnake_sensors import mjpeg
from fumsnake_sensors.camera_url import StreamUrl
from fumsnake_sensors.errors import (
    CameraError,
    CameraStreamError,
)

SETTINGS = settings(derandomize=True, max_examples=200, deadline=None)


def _stream(parts, boundary='frame', with_length=True, preamble=b''):
    out = bytearray(preamble)
    for body in parts:
        out += f'--{boundary}\r\nContent-Type: image/jpeg\r\n'.encode()
        if with_length:
            out += f'Content-Length: {len(body)}\r\n'.encode()
        out += b'\r\n' + body + b'\r\n'
    return bytes(out)


jpeg_st = st.binary(min_size=0, max_size=300).map(lambda b: b'\xff\xd8' + b + b'\xff\xd9')


@given(st.lists(jpeg_st, min_size=1, max_size=12), st.lists(st.integers(0, 5000), max_size=15),
       st.booleans())
@SETTINGS
def test_parts_recovered_whatever_the_chunking(parts, cuts, with_length):
    if not with_length:   # without Content-Length a body must not contain the delimiter
        parts = [p.replace(b'--frame', b'--frbme') for p in parts]
    data = _stream(parts, with_length=with_length, preamble=b'junk before the first boundary')
    data += b'--frame\r\n'  # the next boundary ends a length-less last part
    parser = mjpeg.MjpegParser('frame')
    got = []
    pos = 0
    for cut in sorted(c for c in cuts if c <= len(data)):
        got += parser.feed(data[pos:cut])
        pos = cut
    got += parser.feed(data[pos:])
    assert [g.data for g in got] == parts
    if with_length:
        assert all(g.headers['content-length'] == str(len(g.data)) for g in got)


@pytest.mark.parametrize('declared', ['frame', '--frame', '"frame"'])
def test_boundary_declared_with_or_without_dashes(declared):
    parser = mjpeg.MjpegParser(declared)
    assert [p.data for p in parser.feed(_stream([b'\xff\xd8ab\xff\xd9']))] == [
        b'\xff\xd8ab\xff\xd9']


def test_oversized_part_is_a_stream_error():
    parser = mjpeg.MjpegParser('frame', max_part_bytes=100)
    with pytest.raises(CameraStreamError, match='exceeds'):
        parser.feed(b'--frame\r\nContent-Length: 1000\r\n\r\n')


def test_bad_content_length_is_a_stream_error():
    with pytest.raises(CameraStreamError, match='Content-Length'):
        mjpeg.MjpegParser('frame').feed(b'--frame\r\nContent-Length: ten\r\n\r\n')


@pytest.mark.parametrize('ctype, boundary', [
    ('multipart/x-mixed-replace; boundary=frame', 'frame'),
    ('multipart/x-mixed-replace;boundary="--my frame"', '--my frame'),
    ('Multipart/X-Mixed-Replace; BOUNDARY=abc; charset=x', 'abc'),
])
def test_boundary_from_content_type(ctype, boundary):
    assert mjpeg.boundary_from_content_type(ctype) == boundary


@pytest.mark.parametrize('ctype', ['image/jpeg', 'multipart/x-mixed-replace', ''])
def test_not_an_mjpeg_stream(ctype):
    with pytest.raises(CameraStreamError):
        mjpeg.boundary_from_content_type(ctype)


def _serve_once(response: bytes, requests: list | None = None):
    srv = socket.socket()
    srv.bind(('127.0.0.1', 0))
    srv.listen(1)

    import threading

    def run():
        conn, _ = srv.accept()
        request = conn.recv(4096)
        if requests is not None:
            requests.append(request)
        conn.sendall(response)
        conn.close()
        srv.close()

    threading.Thread(target=run, daemon=True).start()
    return srv.getsockname()[1]


def test_open_mjpeg_reads_header_and_first_bytes():
    body = _stream([b'\xff\xd8x\xff\xd9'])
    port = _serve_once(b'HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; '
                       b'boundary=frame\r\n\r\n' + body)
    sock, parser, rest = mjpeg.open_mjpeg(StreamUrl.parse(f'http://127.0.0.1:{port}/s'),
                                           timeout_s=2.0)
    try:
        data = rest
        parts = parser.feed(data)
        while not parts:
            parts = parser.feed(sock.recv(4096))
        assert parts[0].data == b'\xff\xd8x\xff\xd9'
    finally:
        sock.close()


def test_credentials_are_sent_as_basic_auth_and_never_shown():
    requests = []
    port = _serve_once(b'HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; '
                       b'boundary=frame\r\n\r\n', requests)
    url = StreamUrl.parse(f'http://admin:p%40ss@127.0.0.1:{port}/video.cgi?res=vga')
    assert (url.username, url.password, url.path) == ('admin', 'p@ss', '/video.cgi?res=vga')
    assert 'p@ss' not in url.redacted() and 'p%40ss' not in url.redacted()
    assert url.redacted() == f'http://admin:***@127.0.0.1:{port}/video.cgi?res=vga'
    sock, _parser, _rest = mjpeg.open_mjpeg(url, timeout_s=2.0)
    sock.close()
    head = requests[0].decode()
    assert head.startswith('GET /video.cgi?res=vga HTTP/1.0\r\n')
    assert 'Authorization: Basic YWRtaW46cEBzcw==\r\n' in head      # base64('admin:p@ss')


@pytest.mark.parametrize('response, match', [
    (b'HTTP/1.0 404 Not Found\r\n\r\n', '404'),
    (b'HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\nContent-Type: multipart/x-mixed-replace;'
     b' boundary=f\r\n\r\n', 'chunked'),
    (b'HTTP/1.0 200 OK\r\nContent-Type: image/jpeg\r\n\r\n', 'multipart'),
    (b'', 'closed'),
])
def test_open_mjpeg_errors(response, match):
    port = _serve_once(response)
    with pytest.raises(CameraError, match=match):
        mjpeg.open_mjpeg(StreamUrl.parse(f'http://127.0.0.1:{port}/'), timeout_s=2.0)


def test_open_mjpeg_connection_refused():
    s = socket.socket()
    s.bind(('127.0.0.1', 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(CameraError, match='cannot connect'):
        mjpeg.open_mjpeg(StreamUrl.parse(f'http://127.0.0.1:{port}/'), timeout_s=1.0)
