"""The results of a study in its folder DIR, written as cells finish.

  DIR/cells.jsonl    one JSON line per finished cell (every run_metrics figure), appended
                     and flushed as it comes
                     (the record a resumed or interrupted study keeps; the last line of
                     a key wins, so a cell run again with --retry-failed replaces its row)
  DIR/results.csv    one row per cell of the spec (its index, key, status, error, the
                     swept values, the spec's metrics and analyses), rewritten from
                     cells.jsonl as rows come:
                     pandas.read_csv(DIR/results.csv) reads it as it is
  DIR/study.yaml     the spec as it was run; DIR/study.json its name, source and version
  DIR/bags/<key>/    the bag of a cell when the spec keeps them
"""

import csv
import json
import math
import os
import re
import time

from .spec import RUN_FIGURES

_PASS = re.compile(r'^pass\d+\.')

ROW_HEAD = ('cell', 'key', 'status', 'error')
ROW_TAIL = ('wall_time_s', 'worker')


class StoreError(ValueError):
    pass


class ResultStore:
    """DIR of one study: its finished rows by key, appended to as cells finish."""

    def __init__(self, out, spec, cells, version):
        self.out = os.path.abspath(out)
        self.spec = spec
        self.cells = cells
        self.rows = {}
        self._last_table = 0.0
        self._table_interval = 2.0
        self._check_folder(version)
        self._load()
        self._stream = open(os.path.join(self.out, 'cells.jsonl'), 'a', encoding='utf-8')

    def _check_folder(self, version):
        manifest = os.path.join(self.out, 'study.json')
        if os.path.exists(manifest):
            with open(manifest, encoding='utf-8') as stream:
                old = json.load(stream)
            if old.get('study') != self.spec.name:
                raise StoreError('%s holds the study %r, not %r: give another --out'
                                 % (self.out, old.get('study'), self.spec.name))
        elif os.path.isdir(self.out) and os.listdir(self.out):
            raise StoreError('%s exists, is not empty and holds no study (no study.json): '
                             'give another --out' % self.out)
        os.makedirs(self.out, exist_ok=True)
        with open(os.path.join(self.out, 'study.yaml'), 'w', encoding='utf-8') as stream:
            stream.write(self.spec.text)
        _write_json(manifest, {'study': self.spec.name, 'spec': self.spec.source,
                               'mode': self.spec.mode, 'version': version,
                               'cells': len(self.cells), 'swept': self.spec.swept(),
                               'axes': [{'kind': a.kind, 'columns': a.columns()}
                                        for a in self.spec.axes],
                               'metrics': list(self.spec.metrics)})

    def _load(self):
        path = os.path.join(self.out, 'cells.jsonl')
        if not os.path.exists(path):
            return
        with open(path, encoding='utf-8') as stream:
            for line in stream:
                try:
                    row = json.loads(line)
                except ValueError:
                    continue                  # a line cut by a hard kill: that cell runs again
                if isinstance(row, dict) and 'key' in row:
                    self.rows[row['key']] = row

    def done(self, retry_failed=False):
        """Keys that need not run again: finished ones (failed ones too unless
        retry_failed)."""
        return {k for k, r in self.rows.items()
                if r.get('status') == 'ok' or (r.get('status') == 'failed' and not retry_failed)}

    def add(self, row):
        """Record one finished cell (appended and flushed at once)."""
        self.rows[row['key']] = row
        self._stream.write(json.dumps(row, default=_json_default) + '\n')
        self._stream.flush()
        if time.monotonic() - self._last_table > self._table_interval:
            self.write_table()

    def close(self):
        if not self._stream.closed:
            self._stream.flush()
            os.fsync(self._stream.fileno())
            self._stream.close()
        self.write_table()

    def table_rows(self):
        """The spec's cells with their rows (cells not yet run are left out)."""
        out = []
        for cell in self.cells:
            row = self.rows.get(cell.key)
            if row is None:
                continue
            entry = {'cell': cell.index, 'key': cell.key, 'status': row.get('status'),
                     'error': row.get('error', '')}
            for address, value in cell.values.items():
                entry[address] = value
            for address in ('path', 'strategy'):
                entry.setdefault(address, cell.parameters.get(address))
            for key, value in row.items():
                if key not in entry and key not in ROW_TAIL and self._kept(key):
                    entry[key] = value
            for key in ROW_TAIL:
                entry[key] = row.get(key)
            out.append(entry)
        return out

    def _kept(self, column):
        """Whether a row's column goes into the table: the spec's metrics (per pass too
        with per_pass), the analyses, pass_count, bag."""
        figure = column.split('.', 1)[1] if _PASS.match(column) else column
        if _PASS.match(column) and not self.spec.per_pass:
            return False
        return figure in self.spec.metrics or figure not in RUN_FIGURES

    def write_table(self):
        """DIR/results.csv from the rows so far (written whole, then renamed into place)."""
        started = time.monotonic()
        write_csv(os.path.join(self.out, 'results.csv'), self.table_rows(),
                  first=ROW_HEAD + tuple(self.spec.swept()) + ('path', 'strategy'))
        self._last_table = time.monotonic()
        # a large table is rewritten less often: at most ~5 % of the client's time
        self._table_interval = max(2.0, 20.0 * (self._last_table - started))


def write_csv(path, rows, first=()):
    """rows as CSV: the `first` columns, then every other column in order of appearance;
    lists as JSON text, None and NaN as empty cells."""
    columns = []
    for c in first:
        if c not in columns and (not rows or any(c in r for r in rows)):
            columns.append(c)
    for row in rows:
        columns += [c for c in row if c not in columns]
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(c)) for c in columns])
    os.replace(tmp, path)


def _cell(value):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ''
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    if isinstance(value, float):
        return repr(value)
    return value


def read_csv(path):
    """The rows of a results.csv: numbers as floats, true/false as bools, the rest text."""
    with open(path, encoding='utf-8', newline='') as stream:
        return [{k: _parse(v) for k, v in row.items()} for row in csv.DictReader(stream)]


def _parse(text):
    if text == '':
        return None
    if text in ('True', 'False'):
        return text == 'True'
    try:
        return float(text) if any(c in text for c in '.eEn') else int(text)
    except ValueError:
        return text


def _json_default(value):
    if hasattr(value, 'item'):
        return value.item()
    return str(value)


def _write_json(path, data):
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as stream:
        json.dump(data, stream, indent=1)
    os.replace(tmp, path)
