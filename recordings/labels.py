"""Error-category labels in SQLite: every change kept, the latest one current, safe on disk.

One row per change in an append-only `label_events` table (triggers refuse UPDATE and DELETE);
the current label of a key is its latest row. Each save is its own committed transaction in WAL
mode with synchronous=FULL, so a label is on disk when `save()` returns and a killed labelling
process loses nothing it reported as saved. Several processes may label at once: writers take
the lock up front (BEGIN IMMEDIATE), wait for each other (busy timeout) and retry.

Schema history (PRAGMA user_version):
  1: one `labels` row per key, updated in place (no history, no suggestion, no client)
  2: `label_events`, append-only history with suggestion and client
"""

from __future__ import annotations

import csv
import io
import json
import sqlite3
import threading
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path

from .suggest import CATEGORIES

SCHEMA_VERSION = 2
BUSY_TIMEOUT_MS = 10_000
RETRIES = 5
FIELDS = ("dataset", "split", "sample_id", "checkpoint", "category", "note", "suggested",
          "client", "time")


class LabelStoreError(RuntimeError):
    """The file is not a label store this code can read, or a label is malformed."""


@dataclass(frozen=True)
class LabelKey:
    dataset: str       # the data folder (see `normalise`)
    split: str
    sample_id: str
    checkpoint: str    # the checkpoint folder whose failure this is

    @classmethod
    def of(cls, dataset: str | Path, split: str, sample_id: str, checkpoint: str | Path
           ) -> LabelKey:
        """A key with the dataset and checkpoint paths made absolute, so `tdu record`, the
        viewer and `tdu labels` name the same folder the same way."""
        return cls(normalise(dataset), split, sample_id, normalise(checkpoint))


@dataclass(frozen=True)
class Label:
    key: LabelKey
    category: str | None   # None: the label was cleared
    note: str
    suggested: str | None  # what suggest() proposed when the person chose
    client: str | None     # who or which page saved it, when known
    time: str              # ISO 8601, UTC
    revision: int          # the event's row id: increases with every change of any label

    def row(self) -> dict:
        return {**asdict(self.key), "category": self.category, "note": self.note,
                "suggested": self.suggested, "client": self.client, "time": self.time}


def normalise(path: str | Path) -> str:
    return str(Path(path).expanduser().resolve())


_CATEGORY_LIST = ", ".join(f"'{c}'" for c in CATEGORIES)
SCHEMA_2 = (
    f"""CREATE TABLE label_events (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        dataset TEXT NOT NULL,
        split TEXT NOT NULL,
        sample_id TEXT NOT NULL,
        checkpoint TEXT NOT NULL,
        category TEXT CHECK (category IS NULL OR category IN ({_CATEGORY_LIST})),
        note TEXT NOT NULL DEFAULT '',
        suggested TEXT,
        client TEXT,
        time TEXT NOT NULL)""",
    "CREATE INDEX label_events_key ON label_events (dataset, split, sample_id, checkpoint, id)",
    """CREATE TRIGGER label_events_no_update BEFORE UPDATE ON label_events
        BEGIN SELECT RAISE(ABORT, 'label history is append-only'); END""",
    """CREATE TRIGGER label_events_no_delete BEFORE DELETE ON label_events
        BEGIN SELECT RAISE(ABORT, 'label history is append-only'); END""",
)  # statements, not a script: executescript() would commit the open transaction first

CURRENT = """
SELECT * FROM label_events WHERE id IN (
    SELECT max(id) FROM label_events GROUP BY dataset, split, sample_id, checkpoint)
"""


def _create(conn: sqlite3.Connection) -> None:
    for statement in SCHEMA_2:
        conn.execute(statement)


def _migrate_1_to_2(conn: sqlite3.Connection) -> None:
    _create(conn)
    conn.execute("INSERT INTO label_events (dataset, split, sample_id, checkpoint, category, "
                 "note, time) SELECT dataset, split, sample_id, checkpoint, category, "
                 "coalesce(note, ''), time FROM labels ORDER BY time")
    conn.execute("DROP TABLE labels")


MIGRATIONS = {1: _migrate_1_to_2}   # version -> the step to version + 1


class LabelStore:
    """Labels of one SQLite file. Safe to share between threads (one connection per thread)
    and between processes (WAL, busy timeout, retries)."""

    def __init__(self, path: str | Path, *, create: bool = True):
        self.path = Path(path)
        if not create and not self.path.is_file():
            raise LabelStoreError(f"no label store at {self.path}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self._connections: list[sqlite3.Connection] = []
        self._lock = threading.Lock()
        self._write(self._upgrade)

    # connections and transactions

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            # autocommit mode: transactions are ours (BEGIN IMMEDIATE ... COMMIT); close() may
            # run on another thread, but each connection is used by its own thread only.
            conn = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_MS / 1000,
                                   isolation_level=None, check_same_thread=False)
            conn.row_factory = sqlite3.Row
            try:
                self._refuse_unknown(conn)   # before WAL mode, which rewrites the header
                self._retry(lambda: conn.execute("PRAGMA journal_mode = WAL").fetchone())
                conn.execute("PRAGMA synchronous = FULL")
            except LabelStoreError:
                conn.close()
                raise
            except sqlite3.DatabaseError as exc:   # e.g. "file is not a database"
                conn.close()
                raise LabelStoreError(f"cannot open label store {self.path}: {exc}") from exc
            self._local.conn = conn
            with self._lock:
                self._connections.append(conn)
        return conn

    def _retry(self, fn):
        for attempt in range(RETRIES):
            try:
                return fn()
            except sqlite3.OperationalError as exc:
                if "locked" not in str(exc) and "busy" not in str(exc) or attempt == RETRIES - 1:
                    raise
                time.sleep(0.05 * 2 ** attempt)

    def _write(self, fn):
        """Run fn(conn) in one IMMEDIATE transaction, committed before returning."""
        conn = self._conn()

        def attempt():
            conn.execute("BEGIN IMMEDIATE")
            try:
                result = fn(conn)
                conn.execute("COMMIT")
                return result
            except BaseException:
                conn.execute("ROLLBACK")
                raise
        return self._retry(attempt)

    def close(self) -> None:
        with self._lock:
            for conn in self._connections:
                conn.close()
            self._connections.clear()
        self._local = threading.local()

    def __enter__(self) -> LabelStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # schema

    def _refuse_unknown(self, conn: sqlite3.Connection) -> int:
        """The schema version, or LabelStoreError for a newer store or someone else's file."""
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise LabelStoreError(
                f"{self.path} has label schema version {version}; this tdu reads versions up to "
                f"{SCHEMA_VERSION}. Upgrade tdu to open it (the file was left untouched)")
        tables = [r[0] for r in conn.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'")]
        if version == 0 and tables:
            raise LabelStoreError(f"{self.path} is an SQLite file but not a tdu label store "
                                  f"(tables: {', '.join(sorted(tables))})")
        return version

    def _upgrade(self, conn: sqlite3.Connection) -> None:
        version = self._refuse_unknown(conn)   # again: another process may have migrated
        if version == 0:
            _create(conn)
        while 0 < version < SCHEMA_VERSION:
            MIGRATIONS[version](conn)
            version += 1
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    @property
    def version(self) -> int:
        return self._conn().execute("PRAGMA user_version").fetchone()[0]

    # labels

    def save(self, key: LabelKey, category: str, note: str = "", *,
             suggested: str | None = None, client: str | None = None) -> Label:
        """Append a change; returns once it is committed to disk."""
        if category not in CATEGORIES:
            raise LabelStoreError(f"unknown category {category!r}: use one of "
                                  f"{', '.join(CATEGORIES)}")
        return self._append(key, category, note, suggested, client)

    def clear(self, key: LabelKey, *, client: str | None = None) -> Label:
        """Withdraw a key's label (kept in its history)."""
        return self._append(key, None, "", None, client)

    def _append(self, key: LabelKey, category: str | None, note: str, suggested: str | None,
                client: str | None) -> Label:
        if not isinstance(key, LabelKey) or not all(isinstance(v, str) and v
                                                    for v in asdict(key).values()):
            raise LabelStoreError(f"a label key needs four non-empty strings; got {key!r}")
        if suggested is not None and suggested not in CATEGORIES:
            raise LabelStoreError(f"unknown suggested category {suggested!r}")
        if not isinstance(note, str):
            raise LabelStoreError(f"a note must be text, not {type(note).__name__}")
        stamp = datetime.now(timezone.utc).isoformat(timespec="microseconds")
        row = (*asdict(key).values(), category, note, suggested, client, stamp)
        revision = self._write(lambda conn: conn.execute(
            f"INSERT INTO label_events ({', '.join(FIELDS)}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            row).lastrowid)
        return Label(key, category, note, suggested, client, stamp, revision)

    def get(self, key: LabelKey) -> Label | None:
        """The current label, or None when there is none (or it was cleared)."""
        history = self.history(key, last=True)
        return history[0] if history and history[0].category is not None else None

    def history(self, key: LabelKey, *, last: bool = False) -> list[Label]:
        """Every change of a key, oldest first (only the latest with last=True)."""
        order = "DESC LIMIT 1" if last else "ASC"
        rows = self._conn().execute(
            f"SELECT * FROM label_events WHERE dataset = ? AND split = ? AND sample_id = ? AND "
            f"checkpoint = ? ORDER BY id {order}", tuple(asdict(key).values())).fetchall()
        return [_label(r) for r in rows]

    def labels(self, *, dataset: str | None = None, checkpoint: str | None = None,
               split: str | None = None) -> list[Label]:
        """Current labels (cleared ones left out), optionally of one dataset/checkpoint/split."""
        where, args = ["category IS NOT NULL"], []
        for name, value in (("dataset", dataset), ("checkpoint", checkpoint), ("split", split)):
            if value is not None:   # a path as typed or made absolute
                where.append(f"{name} IN (?, ?)")
                args += [value, normalise(value) if name != "split" else value]
        rows = self._conn().execute(f"SELECT * FROM ({CURRENT}) WHERE {' AND '.join(where)} "
                                    f"ORDER BY dataset, split, checkpoint, sample_id",
                                    args).fetchall()
        return [_label(r) for r in rows]

    def events(self) -> list[Label]:
        """The whole history, oldest first."""
        return [_label(r) for r in
                self._conn().execute("SELECT * FROM label_events ORDER BY id").fetchall()]

    def progress(self, keys: Iterable[LabelKey]) -> tuple[int, int]:
        """(labelled, total) over the given keys."""
        keys = list(keys)
        labelled = {lab.key for lab in self.labels()}
        return sum(k in labelled for k in keys), len(keys)

    def summary(self, *, dataset: str | None = None, checkpoint: str | None = None,
                split: str | None = None) -> dict[str, int]:
        """Count per category in Table III's order (ER, AE, OOV, IVI, OCE)."""
        counts = dict.fromkeys(CATEGORIES, 0)
        for lab in self.labels(dataset=dataset, checkpoint=checkpoint, split=split):
            counts[lab.category] += 1
        return counts

    def export(self, fmt: str, *, history: bool = False, **filters) -> str:
        """Current labels (or every change, history=True) as CSV or JSON text."""
        if history and filters:
            raise LabelStoreError("the full history is exported unfiltered")
        rows = [lab.row() for lab in (self.events() if history else self.labels(**filters))]
        if fmt == "json":
            return json.dumps(rows, indent=2) + "\n"
        if fmt == "csv":
            out = io.StringIO()
            writer = csv.DictWriter(out, fieldnames=FIELDS, lineterminator="\n")
            writer.writeheader()
            writer.writerows({k: _csv_cell(v) for k, v in row.items()} for row in rows)
            return out.getvalue()
        raise LabelStoreError(f"unknown export format {fmt!r}: use csv or json")

    def integrity(self) -> str:
        """SQLite's own check: 'ok' when the file is sound."""
        return self._conn().execute("PRAGMA integrity_check").fetchone()[0]


def _label(row: sqlite3.Row) -> Label:
    key = LabelKey(row["dataset"], row["split"], row["sample_id"], row["checkpoint"])
    return Label(key, row["category"], row["note"], row["suggested"], row["client"],
                 row["time"], row["id"])


# A spreadsheet runs a cell that starts with one of these as a formula ("=HYPERLINK(...)" in a
# labeller's note): the export quotes it with a leading apostrophe, which spreadsheets hide. A
# cell that starts with an apostrophe gets one more, so reading the export back is exact.
QUOTED_STARTS = ("=", "+", "-", "@", "\t", "\r", "'")


def _csv_cell(value):
    return f"'{value}" if isinstance(value, str) and value.startswith(QUOTED_STARTS) else value


def _csv_value(cell: str) -> str:
    return cell[1:] if cell.startswith("'") and cell[1:].startswith(QUOTED_STARTS) else cell


def read_export(text: str, fmt: str) -> list[dict]:
    """Rows of an export, as `Label.row()` dicts (CSV's empty cells read back as None)."""
    if fmt == "json":
        return json.loads(text)
    if fmt == "csv":
        rows = list(csv.DictReader(io.StringIO(text)))
        return [{k: (_csv_value(v) if v != "" or k == "note" else None) for k, v in r.items()}
                for r in rows]
    raise LabelStoreError(f"unknown export format {fmt!r}: use csv or json")
