"""``ros2 run fumsnake_dynamics reindex BAG`` (or ``ros2 run fumsnake_runs reindex BAG``):
make a bag whose recorder died a standard one.

What ``ros2 bag reindex`` does for metadata.yaml, for MCAP bags that are not closed or are
damaged as well: every storage file is read record by record (every chunk checked); a file
that is complete keeps its bytes; a file that was not closed (no summary, no footer: its
recorder was killed or lost power) or holds damage is rewritten with every readable message
into a complete MCAP file under its own name, the original kept beside it as
``<file>.orig``; metadata.yaml is rebuilt from what the files hold. Afterwards ``ros2 bag``,
rosbags, Foxglove and the ``mcap`` library read the bag. Prints what was read and what was
lost.

Exit status: 0 the bag was complete (metadata.yaml rewritten); 3 the bag was partial and is
now rewritten (the lost part is named on stderr); 2 nothing could be read or written (nothing
is changed).
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from fumsnake_runs.analyze import EXIT_PARTIAL, EXIT_UNREADABLE
from fumsnake_runs.errors import BagError
from fumsnake_runs.rewrite import rewrite_bag


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='reindex', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('bag', type=Path, help='rosbag2 folder (MCAP storage)')
    args = parser.parse_args(argv)
    try:
        recovery = rewrite_bag(args.bag)
    except BagError as exc:
        print(f'reindex: {exc}', file=sys.stderr)
        return EXIT_UNREADABLE
    print('\n'.join(recovery.lines(advice=False)))
    if recovery.complete:
        print(f'reindex: {args.bag}: complete; wrote {args.bag / "metadata.yaml"}')
        return 0
    print(f'reindex: {recovery.error_line()}', file=sys.stderr)
    print(f'reindex: {args.bag}: rewritten with everything readable (originals kept as '
          '<file>.orig); wrote metadata.yaml')
    return EXIT_PARTIAL


if __name__ == '__main__':
    sys.exit(main())
