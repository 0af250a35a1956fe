"""The "What if" folder's numbers: every candidate's p after one edit of the input (a word
masked or dropped, the selected box removed, or a second instruction), next to the p before.

A hidden word is `Scorer.score` of the edited encoding (core_model/scoring/probes.py makes it),
a removed box is scored as probes.score_edits removes a region, equal to a fresh score of the
smaller scene; a removed box has no new p.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

import numpy as np

from core_model import PreparedScene, Scorer, ScoreResult
from core_model.scoring.probes import Edit, edited_encoding, score_edits

TOP_ROWS = 15


@dataclass
class WhatIf:
    what: str              # the edit, in words (HTML-escaped when shown)
    old: ScoreResult
    new: np.ndarray        # [N] p after the edit, NaN for a removed box


def hide_word(scorer: Scorer, prepared: PreparedScene, result: ScoreResult, word: int,
              mode: str = "mask") -> WhatIf:
    """Word `word` (an index into the encoding's words) masked or dropped."""
    words = result.encoding.words
    if not 0 <= word < len(words):
        raise IndexError(f"word {word} asked for; the instruction has {len(words)}")
    edited = edited_encoding(result.encoding, {word}, mode, scorer.tokenizer.mask_id)
    return WhatIf(f"{mode} \u201c{words[word].text}\u201d", result,
                  scorer.score(prepared, edited).probs)


def drop_box(scorer: Scorer, prepared: PreparedScene, result: ScoreResult, k: int) -> WhatIf:
    """Region `k` removed from the scene (from the candidates and every context)."""
    new = score_edits(scorer, prepared, result.encoding, [Edit(regions=frozenset({k}))])[0]
    return WhatIf(f"drop region {k}", result, new)


def other_instruction(scorer: Scorer, prepared: PreparedScene, result: ScoreResult,
                      text: str) -> WhatIf:
    """The same scene under a second instruction (TokenizerError when it cannot be read): the
    second half of probes.compare_instructions, the first being the page's own scores."""
    other = scorer.score(prepared, text)
    return WhatIf(f"\u201c{other.instruction}\u201d instead", result, other.probs)


def change_colour(delta: float) -> str:
    """A diverging background: red where p went down, blue where it went up, white unchanged
    (full colour at a change of 0.5)."""
    if not np.isfinite(delta):
        return "#eee"
    a = min(1.0, abs(delta) / 0.5)
    r, g, b = (220, 60, 50) if delta < 0 else (40, 100, 220)
    return f"rgba({r},{g},{b},{a:.2f})"


def whatif_html(w: WhatIf, top: int = TOP_ROWS) -> str:
    """Rows by the old ranking: rank, region, old p, new p (and its new rank), change."""
    order = w.old.ranked()
    new = np.nan_to_num(w.new, nan=-np.inf)
    new_rank = {int(k): r + 1 for r, k in enumerate(np.argsort(-new, kind="stable"))}
    rows = []
    for rank, k in enumerate(order[:top]):
        old, p = float(w.old.probs[k]), float(w.new[k])
        gone = not np.isfinite(p)
        rows.append(
            f'<tr><td>{rank + 1}.</td><td class="k">region {k}</td>'
            f'<td class="old" style="font-family:monospace">{old:.4f}</td>'
            f'<td class="new" style="font-family:monospace">{"removed" if gone else f"{p:.4f}"}'
            f'</td><td style="color:#666">{"" if gone else f"#{new_rank[k]}"}</td>'
            f'<td class="d" style="font-family:monospace;background:{change_colour(p - old)}">'
            f'{"" if gone else f"{p - old:+.4f}"}</td></tr>')
    more = (f'<div class="tdu-whatif-more" style="color:#666">&hellip; {len(order) - top} more'
            f'</div>' if len(order) > top else "")
    best = int(np.argmax(new))
    return (f'<div style="font-size:0.8em"><div style="margin:2px 0">What if: '
            f'<b>{html.escape(w.what)}</b>; now best <b>region {best}</b> '
            f'(was region {w.old.best})</div>'
            f'<table class="tdu-whatif" style="width:100%;border-collapse:collapse">'
            f'<tr style="color:#666"><th>#</th><th>box</th><th>p before</th><th>after</th>'
            f'<th>rank</th><th>change</th></tr>{"".join(rows)}</table>{more}</div>')
