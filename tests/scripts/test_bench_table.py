"""scripts/lib/bench_table.py (one row type, one printer) and scripts/bench.py collecting the
rows of each benchmark through the side channel, not from its printed text."""

from pathlib import Path
import textwrap

import pytest

import bench
import bench_table
from bench_table import Row, exit_code, format_table, read_rows, report

LIB = Path(bench_table.__file__).resolve().parent


def test_a_row_is_pass_fail_or_info():
    assert Row.check('a', '1 ms', '<= 2 ms', True).result == 'pass'
    assert Row.check('a', '3 ms', '<= 2 ms', False).result == 'fail'
    assert Row.check('a', '3 ms', '', None).result == 'info'
    with pytest.raises(ValueError, match='result must be one of'):
        Row('a', '1', '2', 'PASS')


@pytest.mark.parametrize('row, graded', [
    (Row('a', '1', '<= 2', 'pass'), True),
    (Row('a', '3', '<= 2', 'fail'), True),
    (Row('a', '3', '(info)', 'pass'), False),
    (Row('a', '3', '-', 'fail'), False),
    (Row('a', '3', '', 'fail'), False),
    (Row('a', '3', '<= 2', 'info'), False),
])
def test_graded_rows_have_a_target_and_a_verdict(row, graded):
    assert row.graded is graded


def test_the_table_has_four_aligned_columns():
    text = format_table([Row('short', '1.0 ms', '<= 2 ms', 'pass'),
                         Row('a longer figure', '12.25 ms', '-', 'info')], title='bench x')
    lines = text.splitlines()
    assert lines[0] == 'bench x'
    assert [c.strip() for c in lines[1].split('|')] == ['figure', 'measured', 'target', 'result']
    assert set(lines[2]) == {'-'} and len(lines[2]) == len(lines[1])
    assert [c.strip() for c in lines[3].split('|')] == ['short', '1.0 ms', '<= 2 ms', 'pass']
    assert len({line.index('|') for line in lines[1:] if '|' in line}) == 1
    assert len({line.rindex('|') for line in lines[1:] if '|' in line}) == 1


def test_report_prints_and_hands_the_rows_over(tmp_path, monkeypatch, capsys):
    rows = [Row('a', '1', '<= 2', 'pass'), Row('b', '3', '<= 2', 'fail')]
    monkeypatch.delenv(bench_table.ROWS_FILE_VARIABLE, raising=False)
    report(rows)
    assert format_table(rows) in capsys.readouterr().out
    path = tmp_path / 'rows.jsonl'
    monkeypatch.setenv(bench_table.ROWS_FILE_VARIABLE, str(path))
    assert exit_code(report(rows)) == 1
    assert read_rows(path) == rows
    assert read_rows(tmp_path / 'missing') == []


def test_bench_collects_graded_rows_from_each_benchmark(tmp_path, monkeypatch, capsys):
    (tmp_path / 'bench_fake.py').write_text(textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(LIB)!r})
        from bench_table import Row, report
        print('a | b | c | pass')  # printed text is never parsed
        report([Row('fast', '1 ms', '<= 2 ms', 'pass'), Row('note', '7', '(info)', 'info'),
                Row('slow', '3 ms', '<= 2 ms', 'fail')], title='fake')
        sys.exit(1)
    """))
    (tmp_path / 'bench_crash.py').write_text('raise SystemExit(3)\n')
    # a traceback exits 1 as a failed figure does, but reports no figure
    (tmp_path / 'bench_traceback.py').write_text("raise ModuleNotFoundError('no fumsnake')\n")
    monkeypatch.setattr(bench, 'SCRIPTS', tmp_path)
    assert bench.main(['--only', 'bench_fake.py', 'bench_crash.py', 'bench_traceback.py']) == 1
    out = capsys.readouterr().out
    table = out[out.index('===== all benchmarks'):]
    rows = [[c.strip() for c in line.split('|')] for line in table.splitlines() if '|' in line]
    assert rows == [['figure', 'measured', 'target', 'result'],
                    ['fake: fast', '1 ms', '<= 2 ms', 'pass'],
                    ['fake: slow', '3 ms', '<= 2 ms', 'fail'],
                    ['crash: ran', 'exit 3', 'exit 0, or 1 with a failed figure', 'fail'],
                    ['traceback: ran', 'exit 1', 'exit 0, or 1 with a failed figure', 'fail']]
    assert 'ModuleNotFoundError: no fumsnake' in out      # its stderr is shown
    assert '1 passed, 3 failed' in out
