"""tdu-viewer's dataset mode and failure labelling without a browser: navigation, the paper's
green/blue boxes, p and outcome as `tdu eval` wrote them, labels saved only on confirm."""

import json
import re
import socket
import sqlite3
import threading

import numpy as np
import pytest
import torch

from core_model import InstructionTokenizer, Scorer, TargetDependentUniter
from core_model.cli import main as tdu
from core_model.data.dataset import MLUFIDataset
from core_model.model.checkpoint import save_checkpoint
from core_model.scoring.calibration import ECE_BINS, confidence_bins, reliability
from core_model.scoring.evaluate import predict
from core_model.scoring.predictions import Prediction, read_predictions, top1
from drawing.palette import BLUE, GREEN, SUGGESTED, colours
from recordings.labels import LabelKey, LabelStore, LabelStoreError
from recordings.source import SourceError
from recordings.suggest import suggest
from viewer.browse import ANY, FAILURE_CELLS, SORTS, BrowseError, Browser, bin_labels
from viewer.cli import main as viewer_main
from viewer.dataset_mode import DatasetApp, DatasetPage
from viewer.labelling import Labeller
from viewer.samples import DataSource
from viewer.state import candidate_at

from .test_predictions import prediction
from .test_train import micro_config
from .toydata import make_toy_dataset

DATA_SEED = 3   # not the default 0: the viewer must rebuild the split with the checkpoint's seed
STATUS = re.compile(r"<b>(?P<id>[^<]+)</b> in [^:]+: candidate <b>r(?P<cand>\d+)</b>.*?"
                    r"p=<b>(?P<p>[\d.]+)</b> &rarr; <b class=\"tdu-outcome\">(?P<outcome>\w+)</b>")


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A micro model whose head is rescaled so that p spreads over 0.1-0.9 on the toy test
    split (all four confusion cells occur), and its `tdu eval` predictions file."""
    root = tmp_path_factory.mktemp("dataset_mode")
    data = make_toy_dataset(root / "data")
    torch.manual_seed(0)
    model = TargetDependentUniter(micro_config()).eval()
    tokenizer = InstructionTokenizer()
    ds = MLUFIDataset(data, "test", model.config, tokenizer, size=None, seed=DATA_SEED,
                      progress=False)
    p = predict(model, ds)
    margin = np.log(p / (1 - p))
    scale = 2.0 / margin.std()
    with torch.no_grad():
        model.classifier.weight.mul_(scale)
        model.classifier.bias.mul_(scale)
        model.classifier.bias[1] -= float(margin.mean()) * scale
    ckpt = save_checkpoint(root / "ckpt", model, tokenizer,
                           extra={"train_config": {"data_seed": DATA_SEED}})
    preds = root / "predictions-test.jsonl"
    assert tdu(["eval", "--checkpoint", str(ckpt), "--data", str(data), "--split", "test",
                "--size", "all", "--predictions", str(preds)]) == 0
    return data, ckpt, preds


@pytest.fixture(scope="module")
def source(run) -> DataSource:
    data, ckpt, preds = run
    return DataSource.open(Scorer.from_checkpoint(ckpt), ckpt, data, "test", predictions=preds,
                           progress=False)


def start_server():
    import viser
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return viser.ViserServer(host="127.0.0.1", port=port, verbose=False)


@pytest.fixture()
def server():
    srv = start_server()
    yield srv
    srv.stop()


@pytest.fixture()
def second_server():
    """A second tab's own scene (pages on one SceneApi would share its image node)."""
    srv = start_server()
    yield srv
    srv.stop()


def file_records(path) -> dict[str, dict]:
    return {r["id"]: r for r in map(json.loads, path.read_text().splitlines())}


def shown(page) -> dict:
    m = STATUS.search(page.status.content)
    assert m, page.status.content
    return {"id": m["id"], "cand": int(m["cand"]), "p": float(m["p"]), "outcome": m["outcome"]}


def rows(path) -> list[tuple]:
    with sqlite3.connect(path) as conn:
        return conn.execute("SELECT sample_id, category, note, suggested, client FROM "
                            "label_events ORDER BY id").fetchall()


# --- browsing (pure) ------------------------------------------------------------------------

def records(*outcomes_and_p) -> list[Prediction]:
    return [prediction(o, id=f"s{i}", p=p) for i, (o, p) in enumerate(outcomes_and_p)]


PREDS = records(("TP", 0.9), ("FN", 0.2), ("TN", 0.1), ("FP", 0.7), ("FN", 0.45),
                ("TP", 0.55), ("FP", 0.95))


def ids(browser: Browser) -> list[str]:
    return [browser.predictions[i].id for i in browser.order]


def test_a_cell_shows_exactly_its_samples_in_file_order():
    b = Browser(PREDS)
    assert ids(b) == [f"s{i}" for i in range(7)]
    b.set_cell("FN")
    assert ids(b) == ["s1", "s4"]
    b.set_cell("failures")
    assert ids(b) == ["s1", "s3", "s4", "s6"]
    assert b.count("TP") == 2 and b.count("all") == 7


def test_sorting_by_confidence_keeps_the_shown_sample():
    b = Browser(PREDS)
    b.step(3)                                # s3, p 0.7
    b.set_sort("p ascending")
    assert ids(b) == ["s2", "s1", "s4", "s5", "s3", "s0", "s6"] and b.current.id == "s3"
    b.set_sort("p descending")
    assert ids(b) == ["s6", "s0", "s3", "s5", "s4", "s1", "s2"] and b.current.id == "s3"
    b.set_sort("confidence ascending (least sure first)")
    assert ids(b)[:2] == ["s4", "s5"] and ids(b)[-1] == "s6"
    b.set_sort("confidence descending (surest first)")
    assert ids(b)[0] == "s6"
    with pytest.raises(BrowseError, match="unknown order"):
        b.set_sort("by colour")
    assert b.current.id == "s3" and b.sort in SORTS


def test_stepping_stops_at_the_ends_of_the_view():
    b = Browser(PREDS)
    b.set_cell("FP")
    assert not b.step(-1) and b.current.id == "s3"
    assert b.step(1) and b.current.id == "s6"
    assert not b.step(1) and b.current.id == "s6"
    b.set_cell("TP")                         # s6 is not a TP: the view starts over
    assert b.current.id == "s0"


def test_go_to_finds_an_id_and_refuses_unknown_or_hidden_ones_without_moving():
    b = Browser(PREDS, FAILURE_CELLS)
    b.go_to(" s4 ")
    assert b.current.id == "s4"
    with pytest.raises(BrowseError, match="no sample 'nope'"):
        b.go_to("nope")
    with pytest.raises(BrowseError, match="s0 is a TP, which the filter 'failures' hides"):
        b.go_to("s0")
    assert b.current.id == "s4"


def test_failures_mode_offers_only_failure_cells_and_refuses_empty_ones():
    b = Browser(records(("TP", 0.9), ("FP", 0.6), ("TN", 0.2)), FAILURE_CELLS)
    assert b.cells == ("failures", "FP")            # no FN: not offered
    with pytest.raises(BrowseError, match="no FN samples"):
        b.set_cell("FN")
    with pytest.raises(BrowseError, match="not offered here"):
        b.set_cell("TP")
    assert b.cell == "failures"
    with pytest.raises(BrowseError, match="no predictions in failures"):
        Browser(records(("TP", 0.9), ("TN", 0.1)), FAILURE_CELLS)


KINDED = [prediction("TP", id="k0", p=0.97, info={"kinds": ["relation"]}),
          prediction("FP", id="k1", p=0.96, info={"kinds": ["location", "attribute"]}),
          prediction("FN", id="k2", p=0.04, info={"kinds": ["relation"], "needs_context": True}),
          prediction("TN", id="k3", p=0.35, info={"kinds": ["attribute"]}),
          prediction("FP", id="k4", p=0.62, info={"kinds": ["relation"]}),
          prediction("TP", id="k5", p=0.99, info={})]


def test_cell_bin_and_kind_filters_combine_and_keep_the_shown_sample():
    b = Browser(KINDED)
    assert b.kinds == ("attribute only", "location", "needs context", "relation")
    top = int(confidence_bins(np.array([0.97]))[0])      # 0.93-1.00: k0, k1, k2, k5
    b.step(1)                                            # k1
    b.set_bin(top)
    assert ids(b) == ["k0", "k1", "k2", "k5"] and b.current.id == "k1"
    b.set_kind("relation")                               # k1 is of location: back to the first
    assert ids(b) == ["k0", "k2"] and b.current.id == "k0"
    b.set_cell("failures")
    assert ids(b) == ["k2"] and b.filters == "failures, confidence 0.93-1.00, kind relation"
    b.set_bin(None)
    assert ids(b) == ["k2", "k4"] and b.current.id == "k2"
    b.set_sort("confidence ascending (least sure first)")
    assert ids(b) == ["k4", "k2"] and b.current.id == "k2"
    b.set_kind(ANY)
    assert ids(b) == ["k4", "k1", "k2"]


def test_an_empty_combination_is_refused_naming_its_filters_and_the_view_stays():
    b = Browser(KINDED)
    b.set_cell("TN")
    with pytest.raises(BrowseError, match="no samples are TN, confidence 0.93-1.00: set another"):
        b.set_bin(ECE_BINS - 1)
    with pytest.raises(BrowseError, match="no samples are TN, kind relation"):
        b.set_kind("relation")
    assert (b.cell, b.bin, b.kind, ids(b)) == ("TN", None, ANY, ["k3"])
    b.set_cell("all")
    b.set_kind("relation")
    with pytest.raises(BrowseError, match="no samples are TN, kind relation"):
        b.set_cell("TN")
    assert b.cell == "all" and ids(b) == ["k0", "k2", "k4"]
    with pytest.raises(BrowseError, match="k1 is a FP of confidence 0.93-1.00 and location, "
                                          "which the filters 'all, kind relation' hide"):
        b.go_to("k1")
    with pytest.raises(BrowseError, match="unknown instruction kind 'colour'"):
        b.set_kind("colour")
    with pytest.raises(BrowseError, match="a confidence bin is 0 to 14"):
        b.set_bin(15)
    with pytest.raises(BrowseError, match="kinds here: none"):
        Browser(PREDS).set_kind("relation")


def test_each_bins_samples_are_those_reliability_counts_in_it_at_its_edges():
    edges = np.linspace(0, 1, ECE_BINS + 1)
    p = np.concatenate([edges, 1 - edges, np.nextafter(edges, 2), np.nextafter(edges, -1),
                        [0.5, 0.97, 0.33]]).clip(0, 1)
    labels = (np.arange(len(p)) % 3 == 0).astype(int)
    outcome = {(1, True): "TP", (1, False): "FN", (0, True): "FP", (0, False): "TN"}
    preds = [prediction(outcome[y, q > 0.5], id=f"e{i}", p=float(q))
             for i, (q, y) in enumerate(zip(p, labels, strict=True))]
    rel = reliability(p, labels)
    b = Browser(preds)
    for k in range(ECE_BINS):
        if rel.counts[k]:
            b.set_bin(k)
            assert len(b.order) == rel.counts[k]
            assert np.mean([b.predictions[i].outcome in ("TP", "TN") for i in b.order]) == \
                pytest.approx(rel.accuracy[k])
        else:
            with pytest.raises(BrowseError, match="no samples"):
                b.set_bin(k)
    assert sum(rel.counts) == len(preds)
    labels_of = bin_labels(rel)
    assert list(labels_of)[0] == ANY and labels_of[ANY] is None
    assert sorted(v for v in labels_of.values() if v is not None) == \
        list(np.flatnonzero(rel.counts))


# --- the split and its predictions ----------------------------------------------------------

def test_the_split_is_rebuilt_with_the_checkpoints_data_seed(run, source):
    data, ckpt, preds = run
    assert [r.id for r in source.predictions] == list(file_records(preds))
    computed = DataSource.open(source.scorer, ckpt, data, "test", size=None, progress=False)
    assert [r.id for r in computed.predictions] == [r.id for r in source.predictions]
    np.testing.assert_allclose([r.p for r in computed.predictions],
                               [r.p for r in source.predictions], atol=1e-5)
    assert {r.outcome for r in source.predictions} == {"TP", "TN", "FP", "FN"}


def test_predictions_of_another_split_or_seed_are_refused(run, source, tmp_path):
    data, ckpt, preds = run
    lines = read_predictions(preds)
    other = tmp_path / "p.jsonl"
    other.write_text("".join(json.dumps({**r.to_json(), "split": "validation"}) + "\n"
                             for r in lines))
    with pytest.raises(SourceError, match="from split 'validation'"):
        DataSource.open(source.scorer, ckpt, data, "test", predictions=other, progress=False)
    with pytest.raises(SourceError, match="another dataset or --data-seed"):
        DataSource.open(source.scorer, ckpt, data, "test", predictions=preds, data_seed=0,
                        progress=False)


# --- the page -------------------------------------------------------------------------------

def make_page(server, source, **kwargs) -> DatasetPage:
    return DatasetPage(server.gui, server.scene, source, threading.Lock(), **kwargs)


def test_every_sample_shows_the_files_p_and_outcome_and_the_page_scores_the_same(
        server, source, run):
    want = file_records(run[2])
    page = make_page(server, source)
    seen = []
    while True:
        s = shown(page)
        r = want[s["id"]]
        assert (s["cand"], s["outcome"]) == (r["cand_idx"], r["outcome"])
        assert s["p"] == pytest.approx(r["p"], abs=5e-5)
        assert page.view.p == pytest.approx(r["p"], abs=1e-4) and "another checkpoint" not in \
            page.status.content
        assert f"region {r['cand_idx']}</b> (p=" in page.attention.caption.content
        seen.append(s["id"])
        if not page.browser.step(1):
            break
        page.show()
    assert seen == list(want)


def test_the_target_is_green_the_candidate_blue_and_other_regions_coloured_by_p(server, source):
    page = make_page(server, source)
    page.set_cell("FP")                 # a negative candidate: its box is away from the target
    pred = page.view.prediction
    ld = page.view.session.loaded
    canvas = page.view.canvas()
    target = np.asarray(pred.target_box) * ld.display.scale
    cand = ld.boxes[pred.cand_idx]

    def outline(box) -> tuple[np.ndarray, np.ndarray]:
        x1, y1, x2, y2 = np.round(box).astype(int)
        xs = np.r_[np.arange(x1, x2), np.arange(x1, x2), np.full(y2 - y1, x1), np.full(y2 - y1, x2)]
        ys = np.r_[np.full(x2 - x1, y1), np.full(x2 - x1, y2), np.arange(y1, y2), np.arange(y1, y2)]
        return ys, xs

    def on_outline(box, colour) -> float:
        return float(np.all(canvas[outline(box)] == colour, axis=1).mean())

    assert on_outline(target, GREEN) > 0.6
    assert on_outline(cand, BLUE) > 0.6
    assert on_outline(cand, GREEN) < 0.1 and on_outline(target, BLUE) < 0.1
    # other regions: faint outlines, never green or blue away from the two boxes and their tags
    near = np.zeros(canvas.shape[:2], bool)
    for x1, y1, x2, y2 in np.round([target, cand]).astype(int):
        near[max(y1 - 30, 0):y2 + 30, max(x1 - 30, 0):x2 + 30] = True
    ys, xs = np.concatenate([np.stack(outline(b)) for k, b in enumerate(ld.boxes)
                             if k != pred.cand_idx], axis=1)
    away = ~near[ys, xs]
    assert away.sum() > 100
    pixels = canvas[ys[away], xs[away]].astype(int)
    assert not np.any(np.all(pixels == GREEN, axis=1) | np.all(pixels == BLUE, axis=1))
    # ... but in their p's colour (dimmed below the threshold), as interactive mode draws them
    probs = page.view.session.result.probs
    top = max((k for k in range(len(ld.boxes)) if k != pred.cand_idx), key=lambda k: probs[k])
    if probs[top] >= 0.5:
        assert on_outline(ld.boxes[top], colours([probs[top]])[0]) > 0.5
    drawn = [float(np.any(canvas[outline(b)] != ld.picture[outline(b)], axis=1).mean())
             for k, b in enumerate(ld.boxes) if k != pred.cand_idx]
    assert np.median(drawn) > 0.5


def test_filter_sort_and_go_to_through_the_pages_controls(server, source):
    page = make_page(server, source)
    fn = next(label for label, cell in page.labels_of.items() if cell == "FN")
    page.cell.value = fn                 # as if picked in the dropdown
    page.order.value = "p descending"    # stays on the FN it showed, wherever it now ranks
    page.step(-len(source.predictions))
    p = [shown(page)["p"]]
    while page.browser.step(1):
        page.show()
        assert shown(page)["outcome"] == "FN"
        p.append(shown(page)["p"])
    assert p == sorted(p, reverse=True) and len(p) == page.browser.count("FN")
    tp = next(r for r in source.predictions if r.outcome == "TP")
    assert not page.go_to(tp.id)
    assert "hides" in page.nav.content and shown(page)["outcome"] == "FN"
    page.cell.value = next(label for label, cell in page.labels_of.items() if cell == "all")
    assert page.go_to(tp.id) and shown(page)["id"] == tp.id
    assert not page.go_to("<img src=x onerror=alert(1)>")
    assert "&lt;img" in page.nav.content and "<img" not in page.nav.content


def test_choosing_a_bin_lists_exactly_that_bins_samples(server, source):
    page = make_page(server, source)
    p = np.array([r.p for r in source.predictions])
    rel = reliability(p, np.array([r.label for r in source.predictions]))
    assert page.diagram.image.shape[2] == 3 and list(page.bins_of)[0] == ANY
    label, k = max(((lab, k) for lab, k in page.bins_of.items() if k is not None),
                   key=lambda item: rel.counts[item[1]])
    assert label.endswith(f": {rel.counts[k]} samples, accuracy {rel.accuracy[k]:.2f}")
    page.bin.value = label                      # as if picked in the dropdown
    chosen = {source.predictions[i].id for i in page.browser.order}
    bins = confidence_bins(p)
    assert chosen == {r.id for r, j in zip(source.predictions, bins, strict=True) if j == k}
    assert shown(page)["id"] in chosen and "confidence" in page.status.content
    page.step(len(source.predictions))
    assert shown(page)["id"] in chosen
    page.bin.value = ANY
    assert len(page.browser.order) == len(source.predictions)
    page.cell.value = next(label for label, cell in page.labels_of.items() if cell == "FN")
    no_fn = next(lab for lab, k in page.bins_of.items() if k is not None and not any(
        r.outcome == "FN" and j == k for r, j in zip(source.predictions, bins, strict=True)))
    page.bin.value = no_fn                      # refused: the list and the dropdown stay
    assert "no samples are FN, confidence" in page.nav.content
    assert page.bin.value == ANY and shown(page)["outcome"] == "FN"


def test_predictions_from_another_model_are_flagged(server, run, source, tmp_path):
    data, ckpt, preds = run
    lines = [r.to_json() for r in read_predictions(preds)]
    lines[0]["p"] = 1 - lines[0]["p"]
    other = tmp_path / "p.jsonl"
    other.write_text("".join(json.dumps(r) + "\n" for r in lines))
    page = make_page(server, DataSource.open(source.scorer, ckpt, data, "test",
                                             predictions=other, progress=False))
    assert "were the predictions made by another checkpoint?" in page.status.content


def test_a_click_on_another_box_moves_the_attention_panel_not_the_blue_box(server, source):
    page = make_page(server, source)
    ld, cand = page.view.session.loaded, page.view.candidate
    centres = (ld.scene.boxes[:, :2] + ld.scene.boxes[:, 2:]) / 2
    hit = next(h for h in (candidate_at(ld.scene.boxes, *c) for c in centres) if h != cand)
    page._clicked(*(centres[hit] * ld.display.scale))
    assert page.view.session.selected == hit and page.view.candidate == cand
    assert f"region {hit}</b> (p=" in page.attention.caption.content
    assert "(ringed)" in page.status.content
    page.step(1)
    assert page.view.session.selected == page.view.candidate


ROW = re.compile(r"^(?P<rank>\d+)\. region (?P<k>\d+) · p=(?P<p>[\d.]+)(?: · (?P<mark>.+))?$")


def ranked_rows(page) -> list[dict]:
    out = []
    for row in page.table.rows:
        m = ROW.match(row.label)
        assert m, row.label
        out.append({"rank": int(m["rank"]), "k": int(m["k"]), "p": float(m["p"]),
                    "mark": m["mark"], "colour": row.color})
    return out


def click(row) -> None:
    """What viser does when the button is pressed in the browser: run its click callbacks."""
    for callback in row._impl.update_cb:
        callback(None)


def test_the_ranked_table_lists_every_candidate_by_p_and_a_row_selects_its_box(server,
                                                                               source):
    page = make_page(server, source)
    page.set_cell("FP")
    s, cand = page.view.session, page.view.candidate
    shown_rows = ranked_rows(page)
    probs = s.result.probs
    assert sorted(r["k"] for r in shown_rows) == list(range(len(s.loaded.scene)))
    assert [r["rank"] for r in shown_rows] == list(range(1, len(shown_rows) + 1))
    assert [r["p"] for r in shown_rows] == sorted((r["p"] for r in shown_rows), reverse=True)
    assert all(r["p"] == pytest.approx(float(probs[r["k"]]), abs=6e-5) for r in shown_rows)
    assert [r["k"] for r in shown_rows if r["colour"] == "pink"] == [cand]
    i, other = next((i, r["k"]) for i, r in enumerate(shown_rows) if r["k"] != cand)
    click(page.table.rows[i])
    assert s.selected == other and page.view.candidate == cand     # as a click on its box
    assert f"Candidate <b>region {other}</b> (p=" in page.attention.caption.content
    assert f"attention of <b>region {other}</b> (ringed)" in page.status.content
    assert [r["k"] for r in ranked_rows(page) if r["colour"] == "pink"] == [other]
    page.step(1)
    assert s.selected == page.view.candidate


def test_the_status_says_the_scenes_top1_outcome_beside_the_pairs(server, source):
    page = make_page(server, source)
    seen = set()
    while True:
        v = page.view
        want = top1(v.session.result.probs, v.session.loaded.scene.boxes,
                    v.prediction.target_box)
        word = "right" if want.correct else "wrong"
        assert (f'<b class="tdu-outcome">{v.prediction.outcome}</b>; top-1: '
                f'<b class="tdu-top1">{word}</b> (') in page.status.content
        assert f"r{want.best[0]}" in page.status.content.split("top-1:")[1]
        seen.add(word)
        if not page.browser.step(1):
            break
        page.show()
    assert seen == {"right", "wrong"}     # the toy split has both


def test_a_failures_suggested_regions_are_listed_drawn_and_marked_in_the_ranking(
        server, second_server, source):
    page = make_page(server, source, failures=True)
    while not any(sug.regions for sug in page.view.suggestions):
        assert page.browser.step(1), "no failure of the toy split names a region"
        page.show()
    sug = next(sug for sug in page.view.suggestions if sug.regions)
    for k in sug.regions:
        assert any(r["k"] == k and sug.category in r["mark"] for r in ranked_rows(page))
        assert f"r{k} (rank " in page.named.content
    assert sug.category in page.named.content
    ld = page.view.session.loaded
    x1, y1, x2, y2 = np.round(ld.boxes[sug.regions[-1]]).astype(int)
    canvas = page.view.canvas()
    frame = canvas[max(y1 - 12, 0):y2 + 12, max(x1 - 12, 0):x2 + 12]
    assert np.all(frame == SUGGESTED, axis=-1).sum() > 20
    unmarked = make_page(second_server, source)
    unmarked.set_cell("TP")
    assert "no failure" in unmarked.named.content
    assert all(r["mark"] is None for r in ranked_rows(unmarked))


# --- labelling ------------------------------------------------------------------------------

def labelling_page(server, source, store, client="tab 1") -> DatasetPage:
    return make_page(server, source, failures=True,
                     labeller=Labeller(store, source.key, client))


def test_the_suggestion_is_preselected_but_saved_only_on_confirm(server, source, tmp_path):
    path = tmp_path / "labels.sqlite"
    store = LabelStore(path)
    page = labelling_page(server, source, store)
    pred = page.view.prediction
    assert pred.outcome in ("FP", "FN")
    result = page.view.session.result
    want = suggest(pred, page.view.session.loaded.scene.boxes, result.probs, result.encoding,
                   source.gt_boxes(pred))[0]
    assert page.labeller.choice.category == want.category
    assert page.category_buttons[want.category].color == "indigo"
    assert want.reason in page.suggested.content or \
        want.reason.replace('"', "&quot;") in page.suggested.content
    assert "not saved" in page.label_status.content and rows(path) == []
    other = "IVI" if want.category != "IVI" else "ER"
    page.choose(other)
    page.note.value = "the cup's handle is hidden"       # as if typed
    assert rows(path) == [] and "Saved" not in page.label_status.content
    n_failures = sum(r.outcome in ("FP", "FN") for r in source.predictions)
    assert f"0 of {n_failures}</span>" in page.progress_text.content

    assert page.save()
    assert rows(path) == [(pred.id, other, "the cup's handle is hidden", want.category,
                           "tab 1")]
    assert f"Saved <b>{other}</b>" in page.label_status.content
    assert f"1 of {n_failures}</span>" in page.progress_text.content
    assert page.progress_bar.value == pytest.approx(100 / n_failures)
    assert page.save() and len(rows(path)) == 1 and "Already saved" in page.label_status.content
    key = LabelKey.of(source.data, "test", pred.id, source.checkpoint)
    assert LabelStore(path).get(key).category == other


def test_a_pending_choice_stays_with_its_sample_and_a_saved_label_comes_back(
        server, source, tmp_path):
    path = tmp_path / "labels.sqlite"
    page = labelling_page(server, source, LabelStore(path))
    first = page.view.prediction.id
    page.choose("OOV")
    page.step(1)
    second = page.view.prediction.id
    assert second != first and page.labeller.choice.category == page.labeller.suggestion.category
    page.choose("AE")
    assert page.save()
    page.step(-1)
    assert page.labeller.choice.category == "OOV" and "not saved" in page.label_status.content
    page.step(1)
    assert page.labeller.choice.category == "AE" and "Labelled <b>AE</b>" in \
        page.label_status.content
    assert rows(path) == [(second, "AE", "", page.labeller.suggestion.category, "tab 1")]


def test_two_tabs_label_at_once_and_both_labels_are_saved(server, second_server, source,
                                                          tmp_path):
    path = tmp_path / "labels.sqlite"
    store = LabelStore(path)
    a = labelling_page(server, source, store, "tab 1")
    b = labelling_page(second_server, source, store, "tab 2")
    b.step(1)
    assert a.view.prediction.id != b.view.prediction.id   # their own positions
    a.choose("ER")
    b.choose("IVI")
    assert a.labeller.choice.category == "ER"                       # their own choices
    go = threading.Barrier(2)
    done = []
    threads = [threading.Thread(target=lambda p=p: (go.wait(), done.append(p.save())))
               for p in (a, b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert done == [True, True]
    assert sorted(rows(path)) == sorted([
        (a.view.prediction.id, "ER", "", a.labeller.suggestion.category, "tab 1"),
        (b.view.prediction.id, "IVI", "", b.labeller.suggestion.category, "tab 2")])
    a.show()
    assert "2 of" in a.progress_text.content


def test_a_failed_save_says_so_and_keeps_the_choice(server, source, tmp_path, monkeypatch):
    store = LabelStore(tmp_path / "labels.sqlite")
    page = labelling_page(server, source, store)
    page.choose("AE")

    def broken(*args, **kwargs):
        raise LabelStoreError("disk full")
    monkeypatch.setattr(store, "save", broken)
    assert not page.save()
    assert "Not saved: disk full" in page.label_status.content
    assert "Saved" not in page.label_status.content
    assert page.labeller.choice.category == "AE" and page.labeller.unsaved


def test_the_app_serves_only_what_it_can_show(run, source, tmp_path):
    with pytest.raises(ValueError, match="labelling is of failures"):
        DatasetApp(source, labels=LabelStore(tmp_path / "l.sqlite"))
    no_failures = DataSource(source.data, "test", source.checkpoint, source.scorer,
                             source.dataset, [r for r in source.predictions
                                              if r.outcome in ("TP", "TN")])
    with pytest.raises(BrowseError, match="no predictions in failures"):
        DatasetApp(no_failures, failures=True)


# --- command line ---------------------------------------------------------------------------

@pytest.mark.parametrize("extra, message", [
    (["--predictions", "p.jsonl"], "--predictions belong to dataset mode"),
    (["--data", "D", "--labels", "l.sqlite"], "pass --failures with it"),
    (["--data", "D", "--image", "a.png"], "--image/--regions belong to interactive mode"),
    (["--data", "D", "--size", "lots"], "--size is paper, all or a count"),
])
def test_cli_refuses_mixed_up_modes(extra, message, capsys):
    assert viewer_main(extra) == 2
    assert message in capsys.readouterr().err


def test_cli_refuses_bad_files_with_one_line(run, tmp_path, capsys):
    data, ckpt, preds = run
    base = ["--data", str(data), "--checkpoint", str(ckpt), "--port", "1"]
    junk = tmp_path / "labels.sqlite"
    junk.write_text("these are not labels")
    assert viewer_main(base + ["--failures", "--labels", str(junk)]) == 2
    err = capsys.readouterr().err
    assert "tdu-viewer: cannot open label store" in err and "Traceback" not in err
    assert junk.read_text() == "these are not labels"
    assert viewer_main(base + ["--predictions", str(tmp_path / "none.jsonl")]) == 2
    assert "cannot read predictions" in capsys.readouterr().err
    assert viewer_main(base + ["--split", "validation", "--predictions", str(preds)]) == 2
    assert "is from split 'test', not 'validation'" in capsys.readouterr().err
