"""`study table DIR`: one figure per cell as the markdown tables the docs hold
(docs/robustness.md, docs/ilc.md, docs/assumptions.md), from a results.csv written here
by hand: lines and columns in the cells' order, the scale, several figures joined, a
failed cell, yes / no, --where, and the errors for a bad key and for two cells on one entry."""

import csv
import json

from ompr_experiments.cli.study import main

ROWS = [
    {'cell': 0, 'status': 'ok', 'case': 'nominal', 'path': 'line', 'q': 40.0,
     'e': 0.0012345, 'pass1.e': 0.002, 'pass4.e': 0.0001, 'stable': True},
    {'cell': 1, 'status': 'ok', 'case': 'nominal', 'path': 'arc', 'q': 40.0,
     'e': 0.0021, 'pass1.e': 0.003, 'pass4.e': 0.00002, 'stable': False},
    {'cell': 3, 'status': 'failed', 'case': 'mass +20%', 'path': 'arc', 'q': 40.0,
     'e': '', 'pass1.e': '', 'pass4.e': '', 'stable': ''},
    {'cell': 2, 'status': 'ok', 'case': 'mass +20%', 'path': 'line', 'q': 15.0,
     'e': 0.5, 'pass1.e': 0.6, 'pass4.e': 0.4, 'stable': True},
]


def folder(tmp_path):
    (tmp_path / 'study.json').write_text(json.dumps({'study': 'x', 'metrics': ['e']}))
    with open(tmp_path / 'results.csv', 'w', newline='') as stream:
        writer = csv.DictWriter(stream, fieldnames=list(ROWS[0]))
        writer.writeheader()
        writer.writerows(ROWS)
    return str(tmp_path)


def test_a_pivot_of_one_figure_per_cell(tmp_path, capsys):
    assert main(['table', folder(tmp_path), '--rows', 'case', '--columns', 'path',
                 '--value', 'e', '--scale', '1000', '--digits', '2']) == 0
    assert capsys.readouterr().out.splitlines() == [
        '| case | line | arc |', '|---|---|---|',
        '| nominal | 1.23 | 2.10 |',             # 1.2345 um at 2 decimals
        '| mass +20% | 500.00 | failed |']


def test_several_figures_joined_and_a_where(tmp_path, capsys):
    assert main(['table', folder(tmp_path), '--rows', 'case', '--columns', 'path',
                 '--value', 'pass1.e,pass4.e', '--scale', '1e3', '--where', 'q=40']) == 0
    assert capsys.readouterr().out.splitlines()[2:] == [
        '| nominal | 2.000 -> 0.100 | 3.000 -> 0.020 |', '| mass +20% | - | failed |']
    assert main(['table', folder(tmp_path), '--rows', 'case', '--columns', 'path',
                 '--value', 'e', '--where', 'path=line|nowhere', '--where', 'q=15|40']) == 0
    assert capsys.readouterr().out.splitlines()[2:] == [
        '| nominal | 0.001 |', '| mass +20% | 0.500 |']
    assert main(['table', folder(tmp_path), '--rows', 'path', '--columns', 'case',
                 '--value', 'e,pass1.e', '--join', ' / ', '--where', 'status=ok']) == 0
    assert capsys.readouterr().out.splitlines()[2:] == [
        '| line | 0.001 / 0.002 | 0.500 / 0.600 |', '| arc | 0.002 / 0.003 | - |']
    assert main(['table', folder(tmp_path), '--rows', 'case', '--columns', 'path',
                 '--value', 'stable']) == 0
    assert capsys.readouterr().out.splitlines()[2:] == [
        '| nominal | yes | no |', '| mass +20% | yes | failed |']


def test_a_bad_key_and_two_cells_on_one_entry_are_refused(tmp_path, capsys):
    out = folder(tmp_path)
    assert main(['table', out, '--rows', 'cas', '--columns', 'path', '--value', 'e']) == 2
    assert 'cas: not a column' in capsys.readouterr().err
    assert main(['table', out, '--rows', 'path', '--columns', 'q', '--value', 'e']) == 2
    assert 'two cells at arc / 40' in capsys.readouterr().err
    assert main(['table', out, '--rows', 'case', '--columns', 'path', '--value', 'e',
                 '--where', 'q']) == 2
    assert '--where q: give KEY=VALUE' in capsys.readouterr().err
