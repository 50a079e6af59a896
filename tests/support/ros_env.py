"""The discovery environment every test and script uses: localhost only, a domain of its own."""

import os

# 0-101 and 215-232 are the safe ROS_DOMAIN_ID ranges; tests take one from the lower range
# unless the caller (scripts/test, a benchmark) already chose one.
DEFAULT_TEST_DOMAIN_ID = 1 + os.getpid() % 100


def apply(environ=None) -> dict:
    """Set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID in ``environ``."""
    env = os.environ if environ is None else environ
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(DEFAULT_TEST_DOMAIN_ID))
    env.pop('ROS_STATIC_PEERS', None)
    return env
