"""Camera core: multipart parser, HTTP opening, back-off, camera_info (RTSP: test_camera_rtsp)."""

import copy
import socket

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest
import yaml

from fumsnake_sensors import camera
from fumsnake_sensors.errors import (
    CameraError,
    CameraStreamError,
    SensorsConfigError,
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
    parser = camera.MjpegParser('frame')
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
    parser = camera.MjpegParser(declared)
    assert [p.data for p in parser.feed(_stream([b'\xff\xd8ab\xff\xd9']))] == [
        b'\xff\xd8ab\xff\xd9']


def test_oversized_part_is_a_stream_error():
    parser = camera.MjpegParser('frame', max_part_bytes=100)
    with pytest.raises(CameraStreamError, match='exceeds'):
        parser.feed(b'--frame\r\nContent-Length: 1000\r\n\r\n')


def test_bad_content_length_is_a_stream_error():
    with pytest.raises(CameraStreamError, match='Content-Length'):
        camera.MjpegParser('frame').feed(b'--frame\r\nContent-Length: ten\r\n\r\n')


@pytest.mark.parametrize('ctype, boundary', [
    ('multipart/x-mixed-replace; boundary=frame', 'frame'),
    ('multipart/x-mixed-replace;boundary="--my frame"', '--my frame'),
    ('Multipart/X-Mixed-Replace; BOUNDARY=abc; charset=x', 'abc'),
])
def test_boundary_from_content_type(ctype, boundary):
    assert camera.boundary_from_content_type(ctype) == boundary


@pytest.mark.parametrize('ctype', ['image/jpeg', 'multipart/x-mixed-replace', ''])
def test_not_an_mjpeg_stream(ctype):
    with pytest.raises(CameraStreamError):
        camera.boundary_from_content_type(ctype)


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
    sock, parser, rest = camera.open_mjpeg(camera.StreamUrl.parse(f'http://127.0.0.1:{port}/s'),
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
    url = camera.StreamUrl.parse(f'http://admin:p%40ss@127.0.0.1:{port}/video.cgi?res=vga')
    assert (url.username, url.password, url.path) == ('admin', 'p@ss', '/video.cgi?res=vga')
    assert 'p@ss' not in url.redacted() and 'p%40ss' not in url.redacted()
    assert url.redacted() == f'http://admin:***@127.0.0.1:{port}/video.cgi?res=vga'
    sock, _parser, _rest = camera.open_mjpeg(url, timeout_s=2.0)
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
        camera.open_mjpeg(camera.StreamUrl.parse(f'http://127.0.0.1:{port}/'), timeout_s=2.0)


def test_open_mjpeg_connection_refused():
    s = socket.socket()
    s.bind(('127.0.0.1', 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(CameraError, match='cannot connect'):
        camera.open_mjpeg(camera.StreamUrl.parse(f'http://127.0.0.1:{port}/'), timeout_s=1.0)


@pytest.mark.parametrize('url', ['ftp://x/', 'http:///nohost', 'http://h:99999/', 'nonsense'])
def test_bad_urls(url):
    with pytest.raises(ValueError):
        camera.StreamUrl.parse(url)


def test_jpeg_comment_roundtrip():
    jpeg = b'\xff\xd8\xff\xdbrest\xff\xd9'
    tagged = camera.add_jpeg_comment(jpeg, 'hello 12')
    assert camera.jpeg_comment(tagged) == 'hello 12'
    assert tagged.endswith(jpeg[2:]) and tagged.startswith(b'\xff\xd8\xff\xfe')
    assert camera.jpeg_comment(jpeg) is None
    with pytest.raises(ValueError):
        camera.add_jpeg_comment(b'notjpeg', 'x')


def test_camera_info_default_file():
    info = camera.load_camera_info('')
    assert (info.image_width, info.image_height) == (640, 480)
    assert info.camera_name == 'head_camera'
    assert len(info.camera_matrix) == 9 and len(info.projection_matrix) == 12
    assert info.distortion_model == 'plumb_bob' and len(info.distortion_coefficients) == 5
    fx, cx = info.camera_matrix[0], info.camera_matrix[2]
    assert cx == info.image_width / 2
    assert fx == pytest.approx(320.0 / 0.57735, rel=1e-4)    # 60 deg horizontal field of view


@pytest.mark.parametrize('key, value, match', [
    ('image_width', 0, 'image_width'),
    ('camera_matrix', {'rows': 3, 'cols': 3, 'data': [1.0] * 8}, 'camera_matrix.data'),
    ('projection_matrix', {'rows': 3, 'cols': 3, 'data': [1.0] * 9}, 'projection_matrix'),
    ('distortion_model', '', 'distortion_model'),
    ('rectification_matrix', {'rows': 3, 'cols': 3, 'data': [float('nan')] * 9}, 'finite'),
])
def test_camera_info_errors(repo_root, key, value, match):
    data = yaml.safe_load((repo_root / 'config' / 'head_camera.yaml').read_text())
    data = copy.deepcopy(data)
    data[key] = value
    with pytest.raises(SensorsConfigError, match=match):
        camera.parse_camera_info(data)


@pytest.mark.parametrize('path, key', [
    (('camera_matrix', 'type'), 'camera_matrix'),
    (('distortion_coefficients', 'model'), 'distortion_coefficients'),
    (('distortion_coefficents',), ''),                 # a typo of distortion_coefficients
])
def test_camera_info_unknown_key_is_rejected_naming_its_path(repo_root, path, key):
    data = yaml.safe_load((repo_root / 'config' / 'head_camera.yaml').read_text())
    node = data
    for name in path[:-1]:
        node = node[name]
    node[path[-1]] = 1
    with pytest.raises(SensorsConfigError) as info:
        camera.parse_camera_info(data, source='cam.yaml')
    assert info.value.key == key
    where = f'cam.yaml: {key}' if key else 'cam.yaml'
    assert str(info.value) == f"{where}: unknown key(s) ['{path[-1]}'] (a typo?)"


def test_camera_info_distortion_of_any_length(repo_root):
    data = yaml.safe_load((repo_root / 'config' / 'head_camera.yaml').read_text())
    data['distortion_model'] = 'rational_polynomial'
    data['distortion_coefficients'] = {'rows': 1, 'cols': 8, 'data': [0.5] * 8}
    assert camera.parse_camera_info(data).distortion_coefficients == (0.5,) * 8
    data['distortion_coefficients']['cols'] = 5
    with pytest.raises(SensorsConfigError, match=r'distortion_coefficients\.data: expected a '
                                                 'list of 5 numbers'):
        camera.parse_camera_info(data)
