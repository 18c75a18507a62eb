#!/usr/bin/env python3
"""Read a robotctl run directory and a gain-table export from Python (3.8+, standard library;
numpy optional).

    import sys; sys.path.insert(0, "scripts")
    import robotctl_read as rr
    run = rr.read_run("runs/pair-1234-20261224T120000Z")
    run.summary["tracking_error_rms"]          # summary.json, as a dict
    t = run.trace                                # trace.bin (or trace.csv), columns by name
    t["plant_time_s"], t["x1"], t["u2"], t["tick"]
    rr.as_numpy(t)                               # the same columns as numpy arrays, if numpy is there
    table = rr.read_table_export("table.json")   # `controller table export --format json`

The formats are docs/formats.md's: columns are looked up by name (new ones only ever come at the
end), and the reader accepts every trace.bin version up to the one it knows (BIN_VERSION).

From the command line, `python3 scripts/robotctl_read.py RUN_DIR [--json]` prints what the
directory holds; `--check` also reads both trace forms and fails unless they hold the same rows.
"""

from __future__ import annotations

import csv
import json
import os
import struct
import sys

#: The first bytes of trace.bin, and the newest version this reader knows.
BIN_MAGIC = b"RCTLTRCE"
BIN_VERSION = 3
#: trace.bin's phase codes, and the names trace.csv writes.
PHASES = {
    0: "approach",
    1: "run",
    2: "done",
    3: "approach_timed_out",
    4: "disarmed",
    5: "armed",
    6: "hold",
    7: "tripped",
}
#: trace.bin's row_flags bits.
ROW_TRUE_STATE = 1
ROW_CONTACT_FORCE = 2

_KINDS = {ord("u"): ("<Q", 8), ord("w"): ("<I", 4), ord("f"): ("<d", 8)}


class FormatError(ValueError):
    """A file that is not what its name says (the message names the file and the defect)."""


class Trace(dict):
    """Columns by name (lists), with `n_states`, `n_inputs` and `rows`."""

    n_states = 0
    n_inputs = 0

    @property
    def rows(self) -> int:
        return len(self["k"]) if "k" in self else 0


def _num(cell: str):
    return None if cell == "" else float(cell)


def read_trace_csv(path: str) -> Trace:
    """trace.csv: every column by name. Numbers are floats (empty cells None), `k`, `tick`,
    `sample_seq`, `cmd_flags`, `tick_mono_ns` and `sample_stamp_mono_ns` ints, `phase` and
    `table_id` (16 hex digits) strings; `period_ns` and `plant_time_ns` are added beside their
    `_s` columns, as trace.bin has them."""
    ints = {"k", "tick", "sample_seq", "cmd_flags", "tick_mono_ns", "sample_stamp_mono_ns"}
    texts = {"phase", "table_id"}
    with open(path, newline="") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            raise FormatError(f"{path}: empty file") from None
        cols = {h: [] for h in header}
        for line_no, row in enumerate(reader, start=2):
            if len(row) != len(header):
                raise FormatError(f"{path}: line {line_no} has {len(row)} fields, the header {len(header)}")
            for h, cell in zip(header, row):
                try:
                    cols[h].append(cell if h in texts else int(cell) if h in ints else _num(cell))
                except ValueError:
                    raise FormatError(f"{path}: line {line_no}: {cell!r} in column {h} is not a number") from None
    n = len(next(iter(cols.values()), []))
    # Columns of later versions, absent from older files: as the Rust reader reads them.
    for name in ("tick_mono_ns", "sample_stamp_mono_ns", "tick"):
        cols.setdefault(name, [0] * n)
    t = Trace(cols)
    t.n_states = sum(1 for h in header if h[:1] == "x" and h[1:].isdigit())
    t.n_inputs = sum(1 for h in header if h[:1] == "u" and h[1:].isdigit())
    if "period_s" in t:
        t["period_ns"] = [round(p * 1e9) for p in t["period_s"]]
    if "plant_time_s" in t:
        t["plant_time_ns"] = [round(p * 1e9) for p in t["plant_time_s"]]
    return t


def read_trace_bin(path: str) -> Trace:
    """trace.bin: its header's columns by name, plus `phase` as trace.csv names it, `table_id`
    as 16 hex digits, `period_s` and `plant_time_s`, and the optional values as None where the
    row's flags say they are absent (as trace.csv leaves them empty). A record cut short at the
    end (a run killed mid-write) is left out."""
    with open(path, "rb") as f:
        b = f.read()
    if len(b) < 32 or b[:8] != BIN_MAGIC:
        raise FormatError(f"{path}: not a robotctl binary trace (no RCTLTRCE magic)")
    version, header_len, record_len, nx, nu, ncols = struct.unpack_from("<6I", b, 8)
    if not 1 <= version <= BIN_VERSION:
        raise FormatError(f"{path}: binary trace version {version}, this reader reads 1 to {BIN_VERSION}")
    if record_len == 0 or nx > 8 or nu > 4 or header_len > len(b):
        raise FormatError(f"{path}: inconsistent header: {nx} states, {nu} inputs, records of {record_len} bytes, header of {header_len}")
    at, offset, layout = 32, 0, []
    for _ in range(ncols):
        if at + 2 > len(b):
            raise FormatError(f"{path}: the file ends inside the column list")
        code, n = b[at], b[at + 1]
        if code not in _KINDS:
            raise FormatError(f"{path}: unknown column type {code:#04x} at byte {at}")
        try:
            name = b[at + 2 : at + 2 + n].decode("utf-8")
        except UnicodeDecodeError:
            raise FormatError(f"{path}: a column name at byte {at} is not UTF-8") from None
        fmt, size = _KINDS[code]
        layout.append((name, fmt, offset))
        offset += size
        at += 2 + n
    if at != header_len or offset != record_len:
        raise FormatError(f"{path}: the column list ({at} bytes, records of {offset}) disagrees with the header ({header_len}, {record_len})")
    body = b[header_len:]
    n_rows = len(body) // record_len
    cols = {name: [] for name, _, _ in layout}
    for r in range(n_rows):
        base = r * record_len
        for name, fmt, off in layout:
            cols[name].append(struct.unpack_from(fmt, body, base + off)[0])
    for name in ("tick_mono_ns", "sample_stamp_mono_ns", "tick"):
        cols.setdefault(name, [0] * n_rows)  # versions before the column: 0
    flags = cols.get("row_flags", [0] * n_rows)
    for i in range(1, nx + 1):
        c = f"true{i}"
        if c in cols:
            cols[c] = [v if fl & ROW_TRUE_STATE else None for v, fl in zip(cols[c], flags)]
    if "contact_force_n" in cols:
        cols["contact_force_n"] = [v if fl & ROW_CONTACT_FORCE else None for v, fl in zip(cols["contact_force_n"], flags)]
    try:
        cols["phase"] = [PHASES[c] for c in cols["phase"]]
    except KeyError as e:
        raise FormatError(f"{path}: unknown phase code {e}") from None
    cols["table_id"] = [f"{v:016x}" for v in cols["table_id"]]
    cols["period_s"] = [v * 1e-9 for v in cols["period_ns"]]
    cols["plant_time_s"] = [v * 1e-9 for v in cols["plant_time_ns"]]
    t = Trace(cols)
    t.n_states, t.n_inputs = nx, nu
    t.version = version
    t.trailing_bytes = len(body) % record_len
    return t


def read_json(path: str):
    with open(path) as f:
        return json.load(f)


class Run:
    """A run directory: `summary` (summary.json), `trace` (trace.bin, else trace.csv; None where
    neither was recorded), `histograms` (histograms.json: figure -> [(value_ns, count)]) and
    `truth` (truth.csv's columns, where the plant published its true state between the
    samples)."""

    def __init__(self, path: str):
        self.path = path
        join = lambda name: os.path.join(path, name)
        self.summary = read_json(join("summary.json"))
        if os.path.exists(join("trace.bin")):
            self.trace = read_trace_bin(join("trace.bin"))
        elif os.path.exists(join("trace.csv")):
            self.trace = read_trace_csv(join("trace.csv"))
        else:
            self.trace = None
        self.histograms = (
            {k: [tuple(b) for b in v] for k, v in read_json(join("histograms.json"))["figures"].items()}
            if os.path.exists(join("histograms.json"))
            else {}
        )
        self.truth = _read_csv_columns(join("truth.csv")) if os.path.exists(join("truth.csv")) else None

    def percentile_us(self, figure: str, p: float):
        """A figure's percentile from histograms.json, µs (None where it is empty)."""
        buckets = self.histograms.get(figure) or []
        total = sum(n for _, n in buckets)
        if total == 0:
            return None
        want, seen = p / 100.0 * total, 0
        for value_ns, n in buckets:
            seen += n
            if seen >= want:
                return value_ns * 1e-3
        return buckets[-1][0] * 1e-3


def _read_csv_columns(path: str) -> dict:
    with open(path, newline="") as f:
        lines = [l for l in f if not l.startswith("#")]
    reader = csv.reader(lines)
    header = next(reader)
    cols = {h: [] for h in header}
    for row in reader:
        for h, cell in zip(header, row):
            try:
                cols[h].append(float(cell) if cell != "" else None)
            except ValueError:
                cols[h].append(cell)
    return cols


def read_run(path: str) -> Run:
    return Run(path)


def read_table_export(path: str) -> dict:
    """`controller table export --format json` (schema robotctl.table-export.v1): the dict as
    written, and per period `K` (N matrices m x n), `u_ff` (N vectors), `x_ref` (N + 1 vectors),
    `t_s` (the N + 1 instants) as nested lists (numpy arrays with `as_numpy`)."""
    t = read_json(path)
    if t.get("schema") != "robotctl.table-export.v1":
        raise FormatError(f"{path}: schema {t.get('schema')!r}, not robotctl.table-export.v1")
    return t


def as_numpy(columns: dict) -> dict:
    """The columns as numpy arrays (None as NaN; the text columns stay lists). Needs numpy."""
    import numpy as np

    out = {}
    for k, v in columns.items():
        if v and isinstance(v[0], str):
            out[k] = v
        else:
            out[k] = np.array([np.nan if x is None else x for x in v], dtype=float)
    return out


def _same_rows(a: Trace, b: Trace) -> list:
    """Where two traces of one run differ (the columns both have)."""
    diffs = []
    if a.rows != b.rows:
        return [f"{a.rows} rows against {b.rows}"]
    for name in sorted(set(a) & set(b)):
        for i, (x, y) in enumerate(zip(a[name], b[name])):
            same = x == y or (isinstance(x, float) and isinstance(y, float) and x != x and y != y)
            if isinstance(x, float) and isinstance(y, float) and name.endswith("_s"):
                same = abs(x - y) <= 1e-9  # both are ns in the binary form
            if not same:
                diffs.append(f"column {name}, row {i}: {x!r} against {y!r}")
                break
    return diffs


def main(argv: list) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="What a robotctl run directory holds.")
    ap.add_argument("run_dir")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--check", action="store_true", help="read trace.csv and trace.bin both; fail unless they hold the same rows")
    a = ap.parse_args(argv)
    try:
        run = read_run(a.run_dir)
    except (OSError, FormatError, json.JSONDecodeError) as e:
        print(f"robotctl_read: {e}", file=sys.stderr)
        return 1
    t = run.trace
    s = run.summary
    out = {
        "run_dir": a.run_dir,
        "schema": s.get("schema"),
        "outcome": s.get("outcome"),
        "model": s.get("model"),
        "ticks": s.get("ticks"),
        "trace_rows": t.rows if t else 0,
        "n_states": t.n_states if t else None,
        "n_inputs": t.n_inputs if t else None,
        "columns": sorted(t) if t else [],
        "phases": sorted(set(t["phase"])) if t else [],
        "last_tick": t["tick"][-1] if t and "tick" in t and t.rows else None,
        "wakeup_latency_p99_us": run.percentile_us("wakeup_latency", 99.0),
        "truth_points": len(next(iter(run.truth.values()))) if run.truth else 0,
    }
    if a.check:
        csv_path, bin_path = (os.path.join(a.run_dir, n) for n in ("trace.csv", "trace.bin"))
        try:
            diffs = _same_rows(read_trace_csv(csv_path), read_trace_bin(bin_path))
        except (OSError, FormatError) as e:
            print(f"robotctl_read: --check: {e}", file=sys.stderr)
            return 1
        out["csv_equals_bin"] = not diffs
        if diffs:
            out["differences"] = diffs[:10]
    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:24} {v}")
    return 0 if out.get("csv_equals_bin", True) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
