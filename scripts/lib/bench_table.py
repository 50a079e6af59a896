"""The result of every benchmark: rows of figure | measured | target | result, one printer, and
the side channel that hands them to scripts/bench.py without parsing any text.

A benchmark builds :class:`Row` values and calls :func:`report`: the table is printed, and when
scripts/bench.py runs it (``$FUMSNAKE_BENCH_ROWS`` names a file) every row is also appended to
that file as one JSON object per line, which bench.py reads back with :func:`read_rows`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
import json
import os
from pathlib import Path

#: What a row's result is: a figure that met its target, one that did not, or information.
RESULTS = ('pass', 'fail', 'info')
#: The environment variable naming the file that collects the rows for scripts/bench.py.
ROWS_FILE_VARIABLE = 'FUMSNAKE_BENCH_ROWS'
#: Targets that mean "no target": such a row is never graded, whatever its result.
NO_TARGET = ('', '-', '(info)')
HEADER = ('figure', 'measured', 'target', 'result')


@dataclass(frozen=True)
class Row:
    """One figure of a benchmark."""

    figure: str
    measured: str
    target: str
    result: str

    def __post_init__(self):
        if self.result not in RESULTS:
            raise ValueError(f'result must be one of {RESULTS}, got {self.result!r}')

    @classmethod
    def check(cls, figure: str, measured: str, target: str, ok: bool | None) -> Row:
        """A row whose result is ``ok`` (None: information)."""
        return cls(figure, measured, target, 'info' if ok is None else 'pass' if ok else 'fail')

    @property
    def graded(self) -> bool:
        """Passed or failed against a target (what scripts/bench.py collects)."""
        return self.result != 'info' and self.target not in NO_TARGET


def format_table(rows: Sequence[Row], *, title: str | None = None) -> str:
    """The table: a header, a rule, one line per row (figure left, measured and target right)."""
    cells = [HEADER, *((r.figure, r.measured, r.target, r.result) for r in rows)]
    widths = [max(len(c[i]) for c in cells) for i in range(3)]
    lines = [] if title is None else [title]
    for k, (figure, measured, target, result) in enumerate(cells):
        lines.append(f'{figure:<{widths[0]}} | {measured:>{widths[1]}} | '
                     f'{target:>{widths[2]}} | {result}')
        if k == 0:
            lines.append('-' * (sum(widths) + 9 + len('result')))
    return '\n'.join(lines)


def report(rows: Iterable[Row], *, title: str | None = None) -> list[Row]:
    """Print the table (after a blank line) and hand the rows to scripts/bench.py if it asked
    (:data:`ROWS_FILE_VARIABLE`). Returns the rows."""
    rows = list(rows)
    print()
    print(format_table(rows, title=title), flush=True)
    path = os.environ.get(ROWS_FILE_VARIABLE)
    if path:
        with open(path, 'a') as f:
            for row in rows:
                f.write(json.dumps(asdict(row)) + '\n')
    return rows


def read_rows(path: Path) -> list[Row]:
    """The rows :func:`report` wrote to ``path`` (none if the file is missing)."""
    if not Path(path).is_file():
        return []
    return [Row(**json.loads(line)) for line in Path(path).read_text().splitlines() if line]


def exit_code(rows: Iterable[Row]) -> int:
    """1 if any row failed, else 0."""
    return 1 if any(r.result == 'fail' for r in rows) else 0
