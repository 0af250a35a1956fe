"""One tab's failure labelling: the choice being made, saved to the label store only on confirm.

The suggested category is preselected, never saved by itself. A choice not yet saved stays with
its sample while the tab steps elsewhere and back; a saved label is read from the store each
time its sample is shown, so a label another tab saved meanwhile is what this tab sees.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from core_model.scoring.predictions import Prediction
from recordings.labels import Label, LabelKey, LabelStore
from recordings.suggest import CATEGORIES, Suggestion


@dataclass
class Choice:
    category: str
    note: str = ""


class Labeller:
    """Pending choices by sample id and the sample being labelled; `save` confirms."""

    def __init__(self, store: LabelStore, key: Callable[[Prediction], LabelKey], client: str):
        self.store, self.key, self.client = store, key, client
        self.pending: dict[str, Choice] = {}
        self.prediction: Prediction | None = None
        self.suggestion: Suggestion | None = None
        self.saved: Label | None = None       # the store's current label of the sample

    def open(self, prediction: Prediction, suggestion: Suggestion) -> None:
        self.prediction, self.suggestion = prediction, suggestion
        self.saved = self.store.get(self.key(prediction))

    @property
    def choice(self) -> Choice:
        """What Save would write: the pending choice, else the saved label, else the
        suggestion (preselected, not saved)."""
        sid = self.prediction.id
        if sid in self.pending:
            return self.pending[sid]
        if self.saved is not None:
            return Choice(self.saved.category, self.saved.note)
        return Choice(self.suggestion.category)

    @property
    def unsaved(self) -> bool:
        c = self.choice
        return self.saved is None or (c.category, c.note) != (self.saved.category,
                                                             self.saved.note)

    def choose(self, category: str) -> None:
        if category not in CATEGORIES:
            raise ValueError(f"unknown category {category!r}: use one of {', '.join(CATEGORIES)}")
        self.pending[self.prediction.id] = Choice(category, self.choice.note)

    def set_note(self, note: str) -> None:
        if note != self.choice.note:
            self.pending[self.prediction.id] = Choice(self.choice.category, note)

    def save(self) -> Label | None:
        """Write the choice (LabelStoreError and sqlite errors propagate, the choice kept);
        None when it equals the stored label, so a second Enter adds no history row."""
        if not self.unsaved:
            return None
        c = self.choice
        self.saved = self.store.save(self.key(self.prediction), c.category, c.note,
                                     suggested=self.suggestion.category, client=self.client)
        self.pending.pop(self.prediction.id, None)
        return self.saved
