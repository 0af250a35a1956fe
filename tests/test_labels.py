"""The label store: round trips, history, Table III, exports, schema versions, crash safety and
two processes labelling at once."""

import os
import random
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading

import pytest

from core_model.cli import main as tdu
from recordings.labels import (
    SCHEMA_VERSION,
    LabelKey,
    LabelStore,
    LabelStoreError,
    read_export,
)


def key(i: int, split: str = "test", checkpoint: str = "/ckpt/best") -> LabelKey:
    return LabelKey("/data/synth", split, f"img-o{i}-i0-r{i}", checkpoint)


@pytest.fixture()
def store(tmp_path):
    with LabelStore(tmp_path / "labels.sqlite") as s:
        yield s


def test_a_label_round_trips_and_its_history_is_kept(store):
    first = store.save(key(1), "ER", "box covers the cup too", suggested="ER", client="page-a")
    assert store.get(key(1)) == first
    second = store.save(key(1), "AE", "", suggested="ER", client="page-b")
    assert store.get(key(1)).category == "AE" and second.revision > first.revision
    assert [lab.category for lab in store.history(key(1))] == ["ER", "AE"]
    assert store.history(key(1))[0].note == "box covers the cup too"
    store.clear(key(1), client="page-b")
    assert store.get(key(1)) is None
    assert [lab.category for lab in store.history(key(1))] == ["ER", "AE", None]
    assert store.get(key(2)) is None and store.history(key(2)) == []


def test_history_is_append_only_in_the_database_itself(store):
    store.save(key(1), "OOV")
    conn = sqlite3.connect(store.path)
    with pytest.raises(sqlite3.DatabaseError, match="append-only"):
        conn.execute("UPDATE label_events SET category = 'ER'")
    with pytest.raises(sqlite3.DatabaseError, match="append-only"):
        conn.execute("DELETE FROM label_events")
    conn.close()
    assert store.get(key(1)).category == "OOV"


def test_bad_labels_are_refused_and_nothing_is_written(store):
    for bad in ("XX", "", None, "er"):
        with pytest.raises(LabelStoreError, match="unknown category"):
            store.save(key(1), bad)
    with pytest.raises(LabelStoreError, match="suggested"):
        store.save(key(1), "ER", suggested="nope")
    with pytest.raises(LabelStoreError, match="four non-empty strings"):
        store.save(LabelKey("", "test", "s", "c"), "ER")
    with pytest.raises(LabelStoreError, match="note"):
        store.save(key(1), "ER", note=3)
    assert store.events() == []


def test_progress_summary_in_table3_order_and_filters(store):
    for i, cat in enumerate(["ER", "ER", "OCE", "IVI", "AE", "OOV"]):
        store.save(key(i), cat)
    store.save(key(0), "OCE")                          # a change, not a new label
    store.save(key(9, checkpoint="/other"), "AE")
    store.clear(key(5))
    assert list(store.summary()) == ["ER", "AE", "OOV", "IVI", "OCE"]
    assert store.summary(checkpoint="/ckpt/best") == {"ER": 1, "AE": 1, "OOV": 0, "IVI": 1,
                                                      "OCE": 2}
    assert store.summary()["AE"] == 2
    assert store.summary(split="validation") == dict.fromkeys(["ER", "AE", "OOV", "IVI", "OCE"],
                                                               0)
    assert store.progress([key(i) for i in range(8)]) == (5, 8)


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_exports_parse_back_to_the_same_rows(store, fmt):
    store.save(key(1), "ER", 'note with "quotes", commas\nand a newline', client="page")
    store.save(key(2), "OOV", suggested="OOV")
    store.save(key(2), "IVI")
    rows = [lab.row() for lab in store.labels()]
    assert read_export(store.export(fmt), fmt) == rows
    assert len(rows) == 2 and rows[1]["category"] == "IVI"
    history = read_export(store.export(fmt, history=True), fmt)
    assert [r["category"] for r in history] == ["ER", "OOV", "IVI"]
    with pytest.raises(LabelStoreError, match="unknown export format"):
        store.export("xml")


def test_csv_export_quotes_cells_a_spreadsheet_would_run(store):
    notes = ['=HYPERLINK("http://evil.example.com","x")', "+1+2", "-3", "@SUM(A1)", "'=kept"]
    for i, note in enumerate(notes):
        store.save(key(i), "OCE", note)
    text = store.export("csv")
    cells = [row.split(",", 5)[5] for row in text.splitlines()[1:]]
    assert all(c.lstrip('"').startswith("'") for c in cells), cells
    assert [r["note"] for r in read_export(text, "csv")] == notes


def test_a_key_made_from_paths_names_the_folder_absolutely(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    k = LabelKey.of("data", "test", "s1", "run/best")
    assert k.dataset == str(tmp_path / "data") and k.checkpoint == str(tmp_path / "run" / "best")
    with LabelStore(tmp_path / "l.sqlite") as s:
        s.save(k, "ER")
        assert s.summary(dataset="data")["ER"] == 1         # as typed or absolute
        assert s.summary(dataset=str(tmp_path / "data"))["ER"] == 1


def test_threads_share_a_store_with_a_connection_each(store):
    def work(t):
        for i in range(20):
            store.save(key(100 * t + i), "OCE", client=f"thread-{t}")
    threads = [threading.Thread(target=work, args=(t,)) for t in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert store.summary()["OCE"] == 80 and store.integrity() == "ok"


def write_v1(path):
    """The first schema: one row per key, changed in place."""
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE labels (dataset TEXT, split TEXT, sample_id TEXT, checkpoint TEXT,"
                 " category TEXT, note TEXT, time TEXT, PRIMARY KEY (dataset, split, sample_id,"
                 " checkpoint))")
    conn.executemany("INSERT INTO labels VALUES (?, ?, ?, ?, ?, ?, ?)", [
        ("/data/synth", "test", "img-o1-i0-r1", "/ckpt/best", "ER", "old note",
         "2026-01-02T10:00:00+00:00"),
        ("/data/synth", "test", "img-o2-i0-r2", "/ckpt/best", "OOV", None,
         "2026-01-01T09:00:00+00:00")])
    conn.execute("PRAGMA user_version = 1")
    conn.commit()
    conn.close()


def test_a_version_1_store_is_migrated_with_its_labels(tmp_path):
    path = tmp_path / "old.sqlite"
    write_v1(path)
    with LabelStore(path) as s:
        assert s.version == SCHEMA_VERSION
        assert s.get(key(1)).category == "ER" and s.get(key(1)).note == "old note"
        assert s.get(key(2)).category == "OOV" and s.get(key(2)).note == ""
        assert [lab.key for lab in s.events()] == [key(2), key(1)]   # oldest first
        s.save(key(1), "AE")
        assert [lab.category for lab in s.history(key(1))] == ["ER", "AE"]
    with LabelStore(path) as s:          # opening again changes nothing
        assert s.summary() == {"ER": 0, "AE": 1, "OOV": 1, "IVI": 0, "OCE": 0}


def test_a_newer_store_is_refused_and_left_untouched(tmp_path):
    path = tmp_path / "new.sqlite"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE label_events_v9 (x)")
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 7}")
    conn.commit()
    conn.close()
    before = path.read_bytes()
    with pytest.raises(LabelStoreError, match=f"version {SCHEMA_VERSION + 7}.*Upgrade tdu"):
        LabelStore(path)
    assert path.read_bytes() == before


def test_files_that_are_not_label_stores_are_refused(tmp_path):
    other = tmp_path / "other.sqlite"
    conn = sqlite3.connect(other)
    conn.execute("CREATE TABLE users (name TEXT)")
    conn.commit()
    conn.close()
    with pytest.raises(LabelStoreError, match="not a tdu label store.*users"):
        LabelStore(other)
    text = tmp_path / "notes.sqlite"
    text.write_text("these are my notes, not a database\n" * 100)
    with pytest.raises(LabelStoreError, match="cannot open label store.*not a database"):
        LabelStore(text)
    assert text.read_text().startswith("these are my notes")
    with pytest.raises(LabelStoreError, match="no label store"):
        LabelStore(tmp_path / "missing.sqlite", create=False)
    assert not (tmp_path / "missing.sqlite").exists()


WRITER = textwrap.dedent("""
    import sys
    from recordings.labels import LabelKey, LabelStore
    path, name, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
    store = LabelStore(path)
    print("ready", flush=True)
    sys.stdin.readline()                     # start together
    for i in range(count):
        k = LabelKey("/data/synth", "test", f"{name}-{i}" if i % 2 else f"shared-{i}", "/ckpt")
        store.save(k, ("ER", "AE", "OOV", "IVI", "OCE")[i % 5], f"{name} {i}", client=name)
        print(i, flush=True)                 # reported only once save() has returned
""")


def start_writer(path, name, count):
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path), name, str(count)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


def test_a_labelling_process_killed_mid_session_loses_no_saved_label(tmp_path):
    path = tmp_path / "labels.sqlite"
    proc = start_writer(path, "killed", 100_000)
    proc.stdin.write("go\n")
    proc.stdin.flush()
    stop_after = random.randint(30, 300)
    reported = [int(proc.stdout.readline()) for _ in range(stop_after)]
    os.kill(proc.pid, signal.SIGKILL)          # mid-session, most likely inside a save
    reported += [int(line) for line in proc.stdout.read().split()]
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    with LabelStore(path) as s:
        assert s.integrity() == "ok"
        saved = {lab.note for lab in s.events()}
        assert {f"killed {i}" for i in reported} <= saved
        assert len(saved) in (len(reported), len(reported) + 1)   # at most one unreported


def test_two_processes_labelling_at_once_neither_corrupt_nor_lose(tmp_path):
    path = tmp_path / "labels.sqlite"
    LabelStore(path).close()
    procs = [start_writer(path, name, 150) for name in ("a", "b")]
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    outs = [p.communicate(timeout=120)[0].split() for p in procs]
    assert [p.returncode for p in procs] == [0, 0]
    assert [len(o) for o in outs] == [150, 150]
    with LabelStore(path) as s:
        assert s.integrity() == "ok"
        events = s.events()
        assert len(events) == 300
        assert {e.client for e in s.history(LabelKey("/data/synth", "test", "shared-0",
                                                     "/ckpt"))} == {"a", "b"}
        assert len(s.labels()) == 75 + 75 + 75   # shared keys once, own keys per writer


def test_tdu_labels_summary_prints_table3_and_export_writes_files(tmp_path, capsys):
    path = tmp_path / "labels.sqlite"
    with LabelStore(path) as s:
        for i, cat in enumerate(["ER"] * 8 + ["AE"] * 4 + ["OOV"] * 4 + ["IVI"] * 3 + ["OCE"] * 8):
            s.save(key(i), cat)
        rows = [lab.row() for lab in s.labels()]
    assert tdu(["labels", "summary", "--labels", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in lines] == ["Error", "ER", "AE", "OOV", "IVI", "OCE", "Total"]
    assert [ln.split()[-1] for ln in lines[1:]] == ["8", "4", "4", "3", "8", "27"]
    assert "Excessive region" in lines[1]
    for fmt in ("csv", "json"):
        out = tmp_path / f"labels.{fmt}"
        assert tdu(["labels", "export", "--labels", str(path), "--format", fmt, "-o",
                    str(out)]) == 0
        assert read_export(out.read_text(), fmt) == rows
    assert tdu(["labels", "summary", "--labels", str(path), "--dataset",
                str(tmp_path / "no-such-folder")]) == 2
    err = capsys.readouterr().err
    assert "no labels match" in err and "no such folder" in err and "/data" in err
    assert tdu(["labels", "summary", "--labels", str(tmp_path / "none.sqlite")]) == 2
    assert "no label store" in capsys.readouterr().err
    assert not (tmp_path / "none.sqlite").exists()


def test_tdu_labels_checkpoint_filter_takes_a_run_folder(tmp_path, capsys):
    best = tmp_path / "run" / "best"
    best.mkdir(parents=True)
    (best / "config.json").write_text("{}")
    path = tmp_path / "labels.sqlite"
    with LabelStore(path) as s:
        s.save(LabelKey.of(tmp_path / "data", "test", "s1", best), "ER")
    assert tdu(["labels", "summary", "--labels", str(path), "--checkpoint",
                str(tmp_path / "run")]) == 0
    assert capsys.readouterr().out.splitlines()[1].split()[-1] == "1"
