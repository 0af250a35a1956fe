"""The "What if" folder of the interactive page: hide one word of the instruction (masked or
dropped), drop the selected box, or score a second instruction, and see every candidate's new p
next to the old (viewer/whatif.py computes and draws it; the page runs it under its lock)."""

from __future__ import annotations

from collections.abc import Callable

import viser

from core_model.model.tokenizer import Encoding
from core_model.scoring.probes import WORD_MODES

from .views import NO_WORD, error_html
from .whatif import WhatIf, whatif_html

Ask = Callable[[str, object], None]    # ("word", index) | ("box", None) | ("text", str)


class WhatIfPanel:
    def __init__(self, gui: viser.GuiApi, on_ask: Ask):
        self.on_ask = on_ask
        with gui.add_folder("What if"):
            self.word = gui.add_dropdown("Take out", [NO_WORD])
            self.mode = gui.add_dropdown("Taken out by", WORD_MODES)
            self.drop = gui.add_button("Drop the selected box")
            self.other = gui.add_text("Second instruction", "")
            self.compare = gui.add_button("Score it side by side")
            self.reset = gui.add_button("Reset")
            self.result = gui.add_html("")
        self.quiet = False      # set while the server itself changes the word dropdown
        self.word.on_update(lambda _: self._word_changed())
        self.mode.on_update(lambda _: self._word_changed())
        self.drop.on_click(lambda _: on_ask("box", None))
        self.compare.on_click(lambda _: on_ask("text", self.other.value))
        self.reset.on_click(lambda _: self.clear())

    @property
    def word_index(self) -> int | None:
        return None if self.word.value == NO_WORD else int(self.word.value.split(":")[0])

    def _word_changed(self) -> None:
        if not self.quiet and self.word_index is not None:
            self.on_ask("word", self.word_index)

    def set_words(self, encoding: Encoding | None) -> None:
        """A new instruction: its words to hide, and no result of the old one."""
        self.quiet = True
        try:
            self.word.options = [NO_WORD] + ([] if encoding is None else
                                             [f"{i}: {w.text}" for i, w in
                                              enumerate(encoding.words)])
            self.word.value = NO_WORD
        finally:
            self.quiet = False
        self.result.content = ""

    def clear(self) -> None:
        self.quiet = True
        try:
            self.word.value = NO_WORD
        finally:
            self.quiet = False
        self.result.content = ""

    def show(self, whatif: WhatIf) -> None:
        self.result.content = whatif_html(whatif)

    def say(self, message: str) -> None:
        self.result.content = error_html(message)
