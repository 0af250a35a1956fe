"""The "Edit boxes" folder of the interactive page: drag on the picture to draw a box or move the
selected one, delete it, restore the proposals, and save or load the regions as the `--regions`
JSON file (viewer/regions.py), so a scene fixed once can be reused.

viser reports a rectangle drag only as its screen corners; ImageView casts their rays onto the
picture. Dragging draws only while "Drag on the picture" asks for it, so by default a drag still
pans and zooms the view. The rules of an edit live in viewer/edits.py; the page applies one
through `on_edit`, which rescans and rescores the scene.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser

from core_model.data.scene import SceneError

from .display import Display
from .edits import CandidateEdits
from .regions import parse_regions, regions_json
from .views import ImageView, error_html, esc, text_html

NAVIGATE, DRAW, MOVE = "pans the view", "draws a new box", "moves the selected box there"
Edit = Callable[[CandidateEdits], "int | None"]


class EditPanel:
    def __init__(self, gui: viser.GuiApi, scene_api: viser.SceneApi, image: ImageView,
                 on_edit: Callable[[Edit, str], None],
                 selected: Callable[[], int | None], display: Callable[[], Display],
                 download: Callable[[str, bytes], None] | None):
        self.scene_api, self.image, self.on_edit = scene_api, image, on_edit
        self.selected, self.display = selected, display
        with gui.add_folder("Edit boxes", expand_by_default=False):
            self.mode = gui.add_dropdown("A drag", (NAVIGATE, DRAW, MOVE),
                                         hint="on the picture: draw a candidate box, or give "
                                              "the selected one a new place")
            self.delete = gui.add_button("Delete selected box")
            self.restore = gui.add_button("Restore the proposals")
            self.save = gui.add_button("Download regions JSON", disabled=download is None)
            self.load = gui.add_upload_button("Load regions JSON", mime_type="application/json",
                                              hint="a --regions file of this image: its boxes "
                                                   "replace the candidates")
            self.status = gui.add_html("")
        self.mode.on_update(lambda _: self._mode_changed())
        self.delete.on_click(lambda _: self._delete())
        self.restore.on_click(lambda _: self.on_edit(lambda e: e.restore(), "restored"))
        self.download = download
        self.save.on_click(lambda _: self.save_regions())
        self.load.on_upload(lambda _: self.load_regions(self.load.value.name,
                                                        self.load.value.content))
        self.edits: CandidateEdits | None = None
        self.examples: list[str] = []

    def reset(self, edits: CandidateEdits, examples: list[str]) -> None:
        """A new scene: its boxes are the ones to restore."""
        self.edits, self.examples = edits, examples
        self.status.content = ""

    def say(self, message: str, error: bool = False) -> None:
        self.status.content = error_html(message) if error else text_html(message)

    def _mode_changed(self) -> None:
        self.scene_api.remove_rect_select_callback()
        if self.mode.value != NAVIGATE:
            self.scene_api.on_rect_select()(self._dragged)

    def _dragged(self, event: viser.SceneRectSelectEvent) -> None:
        box = self.drag_box(event.client.camera, event.screen_min, event.screen_max)
        if box is None:
            self.say("That drag did not land on the picture.", error=True)
        elif self.mode.value == DRAW:
            self.on_edit(lambda e: e.add(box), "a box drawn")
        else:
            k = self.selected()

            def move(e: CandidateEdits) -> int:
                e.move(k, box)
                return k
            self.on_edit(move, f"region {k} moved")

    def drag_box(self, camera: viser.CameraHandle, lo: tuple[float, float],
                 hi: tuple[float, float]) -> np.ndarray | None:
        """A drag's screen corners -> an image box (corners past the picture's edge are held
        at it)."""
        d = self.display()
        corners = [self.image.screen_to_canvas(camera, *c) for c in (lo, hi)]
        if any(c is None for c in corners):
            return None
        (x1, y1), (x2, y2) = ((min(max(x, 0.0), d.width), min(max(y, 0.0), d.height))
                              for x, y in corners)
        return np.array([x1, y1, x2, y2]) / d.scale

    def _delete(self) -> None:
        k = self.selected()
        if k is None:
            self.say("Select a box first (click it or its row).", error=True)
            return
        self.on_edit(lambda e: e.delete(k), f"region {k} deleted")

    def save_regions(self) -> bytes:
        """The current boxes as a regions file, sent to the browser as a download."""
        text = regions_json(self.edits.boxes, self.examples).encode()
        if self.download is not None:
            self.download("regions.json", text)
            self.say(f"Sent regions.json ({len(self.edits.boxes)} boxes).")
        return text

    def load_regions(self, name: str, data: bytes) -> None:
        try:
            regions = parse_regions(data.decode("utf-8", errors="strict"), name,
                                    features_dir=None)
        except (SceneError, UnicodeDecodeError) as exc:
            self.say(f"Not loaded: {exc}", error=True)
            return
        self.on_edit(lambda e: e.replace_all(regions.boxes), f"{esc(name)} loaded")

