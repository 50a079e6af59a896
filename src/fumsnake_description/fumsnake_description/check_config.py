"""``ros2 run fumsnake_description check_config [FILE ...]``: validate robot files, summarise."""

import argparse
import sys

from fumsnake_description.errors import ConfigError
from fumsnake_description.robot_config import DEFAULT_ROBOT_CONFIG, load_robot_config


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('files', nargs='*', default=[DEFAULT_ROBOT_CONFIG],
                        help='robot config files or installed names (default: %(default)s)')
    args = parser.parse_args(argv)
    status = 0
    for name in args.files:
        try:
            config = load_robot_config(name)
        except ConfigError as exc:
            print(f'INVALID {exc}', file=sys.stderr)
            status = 1
            continue
        print(f'OK {config.source}: {config.name}, {config.links.count} links, '
              f'{config.n_joints} joints {list(config.joint_names)}, servo IDs '
              f'{list(config.servo_ids)}, limit ±{config.joint_limit_rad:.4f} rad')
    return status


if __name__ == '__main__':
    sys.exit(main())
