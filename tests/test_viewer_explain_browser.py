"""Issue 23's browser check in headless Chromium: pick "relevance" in Explain by, mask a word in
What if, and see the scorer's relevance bars and the new ranking with the edited input's p."""

import numpy as np
import pytest

from core_model.scoring.probes import edited_encoding

from .test_viewer_browser import (  # noqa: F401  (module fixtures)
    FIRST,
    app,
    bar_values,
    bars_show,
    browser,
    choose,
    open_page,
    scorer,
    the_page,
    wait_for,
)

pytestmark = pytest.mark.browser


def whatif_new_p(page) -> np.ndarray:
    return np.array([float(t) for t in page.locator("table.tdu-whatif td.new").all_inner_texts()])


def test_relevance_then_a_masked_word_show_the_scorers_numbers(browser, app, scorer):  # noqa: F811
    before = set(app.pages)
    page = open_page(browser, app)
    tab = the_page(app, before)
    prepared, k = tab.session.loaded.prepared, tab.session.selected
    choose(page, "Explain by", "relevance")
    want = scorer.explain(prepared, FIRST, [k]).pieces(k)
    assert wait_for(lambda: bars_show(page, "tdu-r2w", want)), bar_values(page, "tdu-r2w")
    assert "only the candidate's row" in page.content()

    word = [w.text for w in scorer.encode(FIRST).words].index("red")
    choose(page, "Take out", f"{word}: red")
    old = scorer.score(prepared, FIRST)
    new = scorer.score(prepared, edited_encoding(scorer.encode(FIRST), {word}, "mask",
                                                 scorer.tokenizer.mask_id)).probs
    order = old.ranked()[:15]
    assert wait_for(lambda: len(whatif_new_p(page)) == len(order)), page.content()[-2000:]
    assert np.allclose(whatif_new_p(page), new[order], atol=6e-5), whatif_new_p(page)
    assert "mask \u201cred\u201d" in page.locator("table.tdu-whatif").locator("..").inner_text()
    page.context.close()
