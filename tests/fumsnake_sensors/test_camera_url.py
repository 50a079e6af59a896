"""camera_url: a camera's stream URL parsed, its credentials kept out of what is shown (the
Basic auth header they make is checked in test_mjpeg)."""

import pytest

from fumsnake_sensors.camera_url import StreamUrl


@pytest.mark.parametrize('url', ['ftp://x/', 'http:///nohost', 'http://h:99999/', 'nonsense'])
def test_bad_urls(url):
    with pytest.raises(ValueError):
        StreamUrl.parse(url)


@pytest.mark.parametrize('url, parts', [
    ('http://127.0.0.1:8080/stream', ('http', '127.0.0.1', 8080, '/stream', '', '')),
    ('http://cam', ('http', 'cam', 80, '/', '', '')),
    ('rtsp://u:p%3Aw@cam/head?x=1', ('rtsp', 'cam', 554, '/head?x=1', 'u', 'p:w')),
])
def test_urls_are_taken_apart_with_the_default_ports(url, parts):
    parsed = StreamUrl.parse(url)
    assert (parsed.scheme, parsed.host, parsed.port, parsed.path, parsed.username,
            parsed.password) == parts
    assert 'p:w' not in parsed.redacted() and parsed.authorization().startswith(
        'Authorization: Basic ') == bool(parsed.username)
