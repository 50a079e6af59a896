"""topics: the one module of the stack's topic names. No topic name is written as a literal in
src/ or scripts/ outside it (string constants, f-strings that begin with one, and topic names
quoted inside the child programs that scripts hold in strings)."""

import ast
import re

import pytest

from fumsnake_description import topics
from support.workspace import REPO, SRC

TOPICS_MODULE = SRC / 'fumsnake_description' / 'fumsnake_description' / 'topics.py'
#: Not yet: the soak's tables of streams are module constants of modules that soak.py imports
#: before the install is on its path (docs/house.md step 8 rebuilds them from the node table).
#: identification/bag_input.py: a parallel branch rewrites identification/ (it takes them after).
NOT_YET = {REPO / 'scripts' / 'lib' / 'soak_schedule.py',
           REPO / 'scripts' / 'lib' / 'soak_eval.py',
           SRC / 'fumsnake_dynamics' / 'fumsnake_dynamics' / 'identification' / 'bag_input.py'}
#: Topic names outside the stack's namespace that the stack publishes or subscribes.
ROOT_TOPICS = ('/joint_states', '/diagnostics', '/tf', '/tf_static', '/parameter_events')
QUOTED = re.compile(r"""(['"])(/fumsnake(/[^'"\s]*)?|""" + '|'.join(ROOT_TOPICS) + r')\1')


def is_topic(text: str) -> bool:
    return text in ROOT_TOPICS or text == topics.NAMESPACE or \
        text.startswith(topics.NAMESPACE + '/')


def topic_literals(source: str):
    """(line, text) of every topic name written as a literal in ``source``."""
    tree = ast.parse(source)
    parts = {id(value) for node in ast.walk(tree) if isinstance(node, ast.JoinedStr)
             for value in node.values}
    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr):
            head = node.values[0] if node.values else None
            if isinstance(head, ast.Constant) and is_topic(head.value):
                yield node.lineno, head.value
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and \
                id(node) not in parts:
            text = node.value
            if is_topic(text):
                yield node.lineno, text
            elif '\n' in text:   # a child program held in a string
                for match in QUOTED.finditer(text):
                    yield node.lineno, match.group(2)


def test_the_names_are_the_documented_ones():
    assert topics.JOINT_COMMANDS == '/fumsnake/joint_commands'
    assert topics.PLANT_JOINT_STATES == '/fumsnake/plant/joint_states'
    assert topics.contact_wrench('link3') == '/fumsnake/link3/contact_wrench'
    assert topics.contact_wrench('link3', topics.PLANT_PREFIX) == \
        '/fumsnake/plant/link3/contact_wrench'
    assert topics.compressed(topics.HEAD_CAMERA_IMAGE) == \
        '/fumsnake/head_camera/image_raw/compressed'


def test_the_scan_finds_each_kind_of_literal():
    found = [text for _, text in topic_literals(
        "a = '/fumsnake/joint_commands'\nb = f'/fumsnake/{link}/ir0'\nc = '/diagnostics'\n"
        "PROGRAM = '''\npub = node.create_publisher(T, '/joint_states', 10)\n'''\n"
        "d = '/tmp/fumsnake_servo_bus'\ne = 'the /fumsnake/joint_commands topic'\n")]
    assert found == ['/fumsnake/joint_commands', '/fumsnake/', '/diagnostics', '/joint_states']


def test_no_topic_name_is_written_outside_the_topics_module():
    found = []
    for root in (SRC, REPO / 'scripts'):
        for path in sorted(root.rglob('*.py')):
            if path == TOPICS_MODULE or path in NOT_YET:
                continue
            found += [f'{path.relative_to(REPO)}:{line}: {text}'
                      for line, text in topic_literals(path.read_text())]
    assert not found, '\n'.join(found)


@pytest.mark.parametrize('image, info', [
    ('/fumsnake/head_camera/image_raw', '/fumsnake/head_camera/camera_info'),
    ('image_raw', 'camera_info'),
    ('/image', '/camera_info'),
    ('cam/image', 'cam/camera_info'),
])
def test_camera_info_is_image_transports_name(image, info):
    assert topics.camera_info(image) == info
