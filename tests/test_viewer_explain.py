"""The interactive page's "Explain by" dropdown and "What if" folder on a real viser server (no
browser): the bars are Scorer.explain's / the probes' numbers for the selected candidate, they
are computed only when asked, and every what-if p equals a fresh Scorer.score of the edited
input."""

import re

import numpy as np
import pytest

from core_model import Scene
from core_model.scoring.probes import edited_encoding, edited_scene, occlude_regions, occlude_words
from viewer.explain_views import METHODS, Explainer
from viewer.state import ViewOptions, attention_views
from viewer.views import TOP_BARS
from viewer.whatif import WhatIf, change_colour, whatif_html

from .test_viewer import checkpoint, make_page, scorer, server, small_scene  # noqa: F401

TEXT = "pick up the red box"


def bars(html: str) -> np.ndarray:
    return np.array([float(v) for v in re.findall(r'class="v"[^>]*>([-\d.]+)<', html)])


def whatif_rows(html: str) -> dict[int, tuple[float, float | None]]:
    """region -> (old p, new p or None when removed) from the what-if table."""
    rows = re.findall(r'class="k">region (\d+)</td><td class="old"[^>]*>([\d.]+)</td>'
                      r'<td class="new"[^>]*>([\d.]+|removed)<', html)
    return {int(k): (float(old), None if new == "removed" else float(new))
            for k, old, new in rows}


def explain_by(page, method: str) -> None:
    page.attention.method.value = method       # fires the dropdown's update: redraw
    assert page.session.options.method == method


def largest(values: np.ndarray) -> np.ndarray:
    return np.sort(values[np.isfinite(values)])[::-1][:TOP_BARS]


@pytest.mark.parametrize("method, core", [("relevance", "relevance"),
                                          ("gradient x input", "grad_input")])
def test_relevance_bars_are_the_scorers_explanation(server, scorer, method, core):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction(TEXT)
    k = page.session.result.ranked()[1]
    page.pick(k)
    explain_by(page, method)
    want = scorer.explain(page.session.loaded.prepared, TEXT, [k])
    assert np.allclose(bars(page.attention.target_words.content), want.pieces(k, core),
                       atol=6e-5)
    assert np.allclose(bars(page.attention.word_regions.content),
                       largest(want.regions(k, core)), atol=6e-5)
    caption = page.attention.caption.content
    assert "only the candidate's row" in caption and "matrix stays attention's" in caption
    assert np.allclose(page.session.tint(), want.regions(k, core).clip(0), atol=1e-6)
    assert page.session.tint_title == {"relevance": "relevance", "grad_input": "grad x in"}[core]


def test_occlusion_bars_are_the_drop_in_p_when_each_word_or_region_goes(server, scorer):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction(TEXT)
    explain_by(page, "occlusion")
    k, prepared = page.session.selected, page.session.loaded.prepared
    words = occlude_words(scorer, prepared, TEXT, selected=k)
    regions = occlude_regions(scorer, prepared, TEXT, selected=k)
    assert np.allclose(bars(page.attention.target_words.content), -words.selected_delta,
                       atol=6e-5)
    assert np.allclose(bars(page.attention.word_regions.content),
                       largest(-regions.selected_delta), atol=6e-5)
    assert f"region {k}</td>" not in page.attention.word_regions.content   # its own is NaN
    tint = page.session.tint()
    assert tint[k] == 0 and np.allclose(np.delete(tint, k), np.delete(
        (-regions.selected_delta).clip(0), k), atol=1e-6)


def test_attention_and_rollout_keep_todays_bars(server, scorer):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction(TEXT)
    result, k = page.session.result, page.session.selected
    for method, layer in (("attention", "mean"), ("rollout", "rollout")):
        explain_by(page, method)
        want = attention_views(result, k, ViewOptions(layer=layer))
        assert np.allclose(bars(page.attention.target_words.content), want.target_words,
                           atol=6e-5)


def test_explanations_run_only_when_asked_once_per_instruction_and_selection(
        server, scorer, monkeypatch):  # noqa: F811
    calls = []
    real = type(scorer).explain
    monkeypatch.setattr(type(scorer), "explain",
                        lambda self, *a, **kw: calls.append(a[2]) or real(self, *a, **kw))
    page = make_page(server, scorer)
    page.set_instruction(TEXT)
    page.set_instruction("pick up the box")
    assert calls == []                                   # attention: nothing computed
    explain_by(page, "relevance")
    page.redraw()
    page.threshold.value = 0.3                           # a redraw of the boxes
    assert len(calls) == 1
    page.pick(page.session.result.ranked()[-1])
    assert len(calls) == 2 and calls[-1] == [page.session.selected]
    page.set_instruction(TEXT)
    assert len(calls) == 3


def test_an_unknown_method_is_refused(scorer):  # noqa: F811
    prepared = scorer.prepare(small_scene())
    result = scorer.score(prepared, TEXT)
    with pytest.raises(ValueError, match="explain by one of attention, rollout"):
        Explainer(scorer).views(prepared, result, 0, ViewOptions(method="saliency"))
    assert METHODS[0] == "attention"


@pytest.mark.parametrize("mode", ["mask", "drop"])
def test_hiding_a_word_shows_a_fresh_score_of_the_edited_instruction(server, scorer, mode):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction(TEXT)
    page.whatif.mode.value = mode
    page.whatif.word.value = "3: red"                    # fires the dropdown: scored
    encoding = edited_encoding(scorer.encode(TEXT), {3}, mode, scorer.tokenizer.mask_id)
    fresh = scorer.score(page.session.loaded.prepared, encoding)
    old = page.session.result.probs
    shown = whatif_rows(page.whatif.result.content)
    assert shown == {k: (pytest.approx(float(old[k]), abs=6e-5),
                         pytest.approx(float(fresh.probs[k]), abs=6e-5)) for k in range(4)}
    assert f"{mode} \u201cred\u201d" in page.whatif.result.content
    page.whatif.clear()
    assert page.whatif.result.content == "" and page.whatif.word_index is None


def test_dropping_the_selected_box_scores_the_smaller_scene(server, scorer):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction(TEXT)
    page.pick(1)
    page.what_if("box")
    scene = page.session.loaded.scene
    fresh = scorer.score(edited_scene(scene, {1}), TEXT).probs
    shown = whatif_rows(page.whatif.result.content)
    assert shown[1][1] is None
    for new_index, k in enumerate([0, 2, 3]):
        assert shown[k][1] == pytest.approx(float(fresh[new_index]), abs=6e-5)


def test_a_second_instruction_is_scored_side_by_side_and_a_bad_one_says_why(server, scorer):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction(TEXT)
    page.what_if("text", "grab the blue can")
    fresh = scorer.score(page.session.loaded.prepared, "grab the blue can").probs
    shown = whatif_rows(page.whatif.result.content)
    assert {k: new for k, (_, new) in shown.items()} == {
        k: pytest.approx(float(fresh[k]), abs=6e-5) for k in range(4)}
    assert page.what_if("text", "   ") is None
    assert "Not scored" in page.whatif.result.content
    page.set_instruction("pick up the box")              # a new instruction clears the result
    assert page.whatif.result.content == ""
    assert list(page.whatif.word.options[1:]) == ["0: pick", "1: up", "2: the", "3: box"]


def test_the_table_keeps_the_old_ranking_top_15_and_colours_the_change(scorer):  # noqa: F811
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 200, (20, 2))
    boxes = np.concatenate([xy, xy + rng.uniform(20, 100, (20, 2))], 1).clip(0, 239)
    scene = Scene(boxes=boxes, image=small_scene().image)
    old = scorer.score(scene, TEXT)
    new = old.probs.copy()
    new[old.best] -= 0.3
    html = whatif_html(WhatIf("test", old, new))
    shown = whatif_rows(html)
    assert list(shown) == old.ranked()[:15] and "5 more" in html
    assert change_colour(-0.3).startswith("rgba(220") and change_colour(0.3).startswith(
        "rgba(40") and change_colour(0.0).endswith(",0.00)")
