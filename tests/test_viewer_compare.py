"""tdu-viewer's compare mode without a browser: the cell filter lists exactly a comparison
cell's samples, the page shows both p's and both rankings, and bad flags are refused."""

import re
import threading

import numpy as np
import pytest
import torch

from core_model import InstructionTokenizer, Scorer
from core_model.cli import main as tdu
from core_model.model.checkpoint import save_checkpoint
from core_model.scoring.compare import A_ONLY, BOTH_RIGHT, PAIR_CELLS, Comparison
from core_model.scoring.predictions import read_predictions
from viewer.browse import COMPARE_CELLS, BrowseError, Browser, compare_browser
from viewer.cli import main as viewer_main
from viewer.compare_mode import ComparePage
from viewer.samples import DataSource
from viewer.scene_index import SceneIndex

from .test_compare import models
from .test_viewer_dataset import DATA_SEED, one_thread, run, server  # noqa: F401  (fixtures)

RANK_ROW = re.compile(r"<tr[^>]*><td>(\d+)\.</td><td>r(\d+)</td><td[^>]*>([\d.]+)</td></tr>")


@pytest.fixture(scope="module")
def pair_run(run, tmp_path_factory):  # noqa: F811
    """Model A is dataset mode's test model; B the same with its decision shifted by one logit,
    so some samples each gets right and the other wrong. Both with `tdu eval` files."""
    data, ckpt_a, preds_a = run
    root = tmp_path_factory.mktemp("compare_mode")
    model = Scorer.from_checkpoint(ckpt_a).model
    with torch.no_grad():
        model.classifier.bias[1] += 1.0
    ckpt_b = save_checkpoint(root / "ckpt_b", model, InstructionTokenizer(),
                             extra={"train_config": {"data_seed": DATA_SEED}})
    preds_b = root / "predictions-b.jsonl"
    assert tdu(["eval", "--checkpoint", str(ckpt_b), "--data", str(data), "--split", "test",
                "--size", "all", "--predictions", str(preds_b)]) == 0
    comparison = Comparison.of(read_predictions(preds_a), read_predictions(preds_b))
    assert all(comparison.overall.counts[c] for c in PAIR_CELLS), comparison.overall
    return data, (ckpt_a, preds_a), (ckpt_b, preds_b), comparison


# --- the cell filter (pure) -----------------------------------------------------------------

def test_the_compare_filter_lists_exactly_the_a_right_b_wrong_samples():
    a, b = models()
    browser = compare_browser(Comparison.of(a, b))
    assert browser.cells == COMPARE_CELLS
    browser.set_cell(A_ONLY)
    assert [browser.predictions[i].id for i in browser.order] == ["s0", "s1", "s2", "s3", "s4"]
    assert browser.count(A_ONLY) == 5 and browser.count("all") == 10
    browser.step(2)
    browser.set_cell(BOTH_RIGHT)              # s2 is not there: the view starts over
    assert browser.current.id == "s8"
    with pytest.raises(BrowseError, match="s0 is 'A right B wrong', which the filter 'both "
                       "right' hides"):
        browser.go_to("s0")
    with pytest.raises(ValueError, match="unknown cells"):
        Browser(a, COMPARE_CELLS)              # comparison cells need a comparison


# --- the page -------------------------------------------------------------------------------

def test_the_page_shows_both_ps_and_both_rankings_of_an_a_right_b_wrong_sample(server,  # noqa: F811
                                                                                 pair_run):
    data, (ckpt_a, preds_a), (ckpt_b, preds_b), comparison = pair_run
    sources = tuple(DataSource.open(Scorer.from_checkpoint(c), c, data, "test", predictions=p,
                                    progress=False) for c, p in ((ckpt_a, preds_a),
                                                                 (ckpt_b, preds_b)))
    page = ComparePage(server.gui, server.scene, sources, comparison, threading.Lock())
    counts = comparison.overall.counts
    assert f"{A_ONLY} {counts[A_ONLY]}" in page.summary.content
    assert f"McNemar p={comparison.overall.p:.3g}" in page.summary.content
    page.cell.value = next(label for label, c in page.labels_of.items() if c == A_ONLY)
    want = [p for p in comparison.pairs if p.cell == A_ONLY]
    for k, pair in enumerate(want):
        status = page.status.content
        assert f"<b>{pair.id}</b> in " in status and f"{k + 1} of {len(want)}" in status
        assert f"A: p=<b>{pair.a.p:.4f}</b>" in status and f"B: p=<b>{pair.b.p:.4f}</b>" in status
        assert "another checkpoint" not in status
        tables = page.rankings.content.split('class="tdu-rank-b"')
        assert len(tables) == 2
        for html, view in zip(tables, page.views, strict=True):
            rows = [(int(r), int(k), float(p)) for r, k, p in RANK_ROW.findall(html)]
            probs = view.session.result.probs
            assert [r for r, _, _ in rows] == list(range(1, len(probs) + 1))
            assert sorted(k for _, k, _ in rows) == list(range(len(probs)))
            assert [p for _, _, p in rows] == sorted((p for _, _, p in rows), reverse=True)
            assert all(abs(p - probs[k]) < 6e-5 for _, k, p in rows)
        page.step(1)


def test_a_ranked_row_selects_the_region_in_both_models_and_shows_both_attentions(
        server, pair_run):  # noqa: F811
    """The clicked region's attention is each model's own, at the panel's layer and head."""
    data, (ckpt_a, preds_a), (ckpt_b, preds_b), comparison = pair_run
    sources = tuple(DataSource.open(Scorer.from_checkpoint(c), c, data, "test", predictions=p,
                                    progress=False) for c, p in ((ckpt_a, preds_a),
                                                                 (ckpt_b, preds_b)))
    torch.manual_seed(1)
    with torch.no_grad():       # B's attention differs from A's, so a mix-up would show
        for param in sources[1].scorer.model.parameters():
            param.add_(0.05 * torch.randn_like(param))
    page = ComparePage(server.gui, server.scene, sources, comparison, threading.Lock())
    a, b = (view.session.result for view in page.views)
    rank_b = {k: i + 1 for i, k in enumerate(b.ranked())}
    first = page.table.order[0]
    assert page.table.rows[0].label == (f"1. region {first} · p={a.probs[first]:.4f} · "
                                        f"B {b.probs[first]:.4f} (#{rank_b[first]})")
    other = next(k for k in page.table.order if k != page.view.candidate)
    page.table.on_pick(other)                   # what a click on its row does
    assert [view.session.selected for view in page.views] == [other, other]
    assert f"Candidate <b>region {other}</b>" in page.attention.caption.content
    page.view.session.options.layer, page.view.session.options.head = 0, 1
    page._attention_changed()                   # what the Layer and Head dropdowns do
    html = page.both_words.content
    assert "layer <b>0</b>, head <b>1</b>" in html
    for model, result in (("a", a), ("b", b)):
        table = html.split(f'class="tdu-r2w-{model}"')[1].split("</table>")[0]
        shown = [float(v) for v in re.findall(r'class="v"[^>]*>([\d.]+)<', table)]
        want = result.attention_of(other)[0, 1][result.layout.target, result.layout.text]
        assert np.allclose(shown, want, atol=6e-5)
    assert not np.allclose(a.attention_of(other)[0, 1], b.attention_of(other)[0, 1], atol=1e-3)


def test_compare_mode_filters_combine_a_cell_with_top1_and_confidence(server, pair_run):  # noqa: F811
    """Dataset mode's filters work on compare mode's cells, model A's index giving top-1."""
    data, (ckpt_a, preds_a), (ckpt_b, preds_b), comparison = pair_run
    sources = tuple(DataSource.open(Scorer.from_checkpoint(c), c, data, "test", predictions=p,
                                    progress=False) for c, p in ((ckpt_a, preds_a),
                                                                 (ckpt_b, preds_b)))
    lock = threading.Lock()
    index = SceneIndex(sources[0], lock)
    index.run()
    page = ComparePage(server.gui, server.scene, sources, comparison, lock, index=index)
    records, b = page.browser.predictions, page.browser
    in_cell = [i for i, r in enumerate(records) if page.pairs[r.id].cell == A_ONLY]
    top1 = "right" if index.facts[in_cell[0]].right else "wrong"
    k = int(b.bin_of[in_cell[0]])
    want = [i for i in in_cell
            if index.facts[i].right == (top1 == "right") and b.bin_of[i] == k]
    page.set_cell(A_ONLY)
    page.set_top1(top1)
    page.set_bin(k)
    assert b.order == want
    assert f"{A_ONLY}, confidence " in page.status.content
    assert page.pairs[page.view.prediction.id].cell == A_ONLY
    assert f"top-1 for {index.total} of {index.total} scenes" in page.index_line.content


def test_compare_flags_are_refused_where_they_make_no_sense(run, capsys):  # noqa: F811
    data, ckpt, preds = run
    base = ["--data", str(data), "--checkpoint", str(ckpt)]
    assert viewer_main(["--compare", str(ckpt)]) == 2
    assert "belong to dataset mode" in capsys.readouterr().err
    assert viewer_main(base + ["--compare-predictions", str(preds)]) == 2
    assert "pass --compare" in capsys.readouterr().err
    assert viewer_main(base + ["--compare", str(ckpt), "--failures"]) == 2
    assert "drop --failures and --labels" in capsys.readouterr().err


def test_predictions_of_other_samples_are_refused_naming_them(run, capsys, tmp_path):  # noqa: F811
    data, ckpt, preds = run
    lines = preds.read_text().splitlines()
    fewer = tmp_path / "fewer.jsonl"
    fewer.write_text("\n".join(lines[1:]) + "\n")
    first = read_predictions(preds)[0].id
    assert viewer_main(["--data", str(data), "--checkpoint", str(ckpt), "--predictions",
                        str(preds), "--compare", str(ckpt), "--compare-predictions",
                        str(fewer), "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "cannot be compared" in err and f"only in the first: {first}" in err
