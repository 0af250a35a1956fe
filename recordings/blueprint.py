"""Where a recording logs each thing, and the layout the viewer opens on (saved in the file).

The image with its boxes takes most of the screen; beside it the instruction, the suggested and
labelled error category, why the candidate got its p (failures only), and the attention views; the time panel steps through the samples.
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

from drawing.palette import ATTENTION_COLORMAP

TIMELINE = "sample"
SCENE = "sample/scene"
IMAGE = "sample/scene/image"
REGIONS = "sample/scene/regions"        # every candidate, coloured by its p
TARGET = "sample/scene/target"          # the ground-truth target box (green)
CANDIDATE = "sample/scene/candidate"    # the scored candidate (blue)
INFO = "sample/info"                    # id, outcome, ... as plain values for readers
INSTRUCTION = "sample/instruction"
SUGGESTION = "sample/suggestion"
SCORES = "sample/scores"                # p of every region as a bar chart
ATTENTION = "sample/attention/layer_head"   # [layer, head, word, region] of the candidate
ATTENTION_MEAN = "sample/attention/mean"
ATTENTION_ROLLOUT = "sample/attention/rollout"
EXPLAIN = "sample/explain"              # a failure's relevance and occlusion as plain values
OCCLUSION = "sample/explain/occlusion"  # the table: words and regions by |delta p|
EXPLAIN_WORDS = "sample/explain/words"      # relevance and |delta p| per word (heatmap)
EXPLAIN_REGIONS = "sample/explain/regions"  # relevance and |delta p| per region (heatmap)
SCALARS = "scalars"
P = "scalars/p"
LABEL = "scalars/label"

DIM_NAMES = ["layer", "head", "word", "region"]


def blueprint() -> rrb.Blueprint:
    attention = rrb.Tabs(
        rrb.Spatial2DView(origin=ATTENTION_MEAN, name="word x region, mean of layers and heads"),
        rrb.Spatial2DView(origin=ATTENTION_ROLLOUT, name="word x region, rollout"),
        rrb.TensorView(
            origin=ATTENTION, name="word x region per layer and head",
            slice_selection=rrb.TensorSliceSelection(
                width=rr.TensorDimensionSelection(3), height=rr.TensorDimensionSelection(2),
                indices=[rr.TensorDimensionIndexSelection(0, 0),
                         rr.TensorDimensionIndexSelection(1, 0)],
                slider=[0, 1]),
            scalar_mapping=rrb.TensorScalarMapping(colormap=ATTENTION_COLORMAP)),
        rrb.BarChartView(origin=SCORES, name="p of every region"),
        rrb.TimeSeriesView(origin=SCALARS, name="p and label over samples"),
        name="attention and scores")
    why = rrb.Tabs(
        rrb.TextDocumentView(origin=OCCLUSION, name="occlusion: what moved p"),
        rrb.Spatial2DView(origin=EXPLAIN_WORDS, name="words: relevance and |dp|"),
        rrb.Spatial2DView(origin=EXPLAIN_REGIONS, name="regions: relevance and |dp|"),
        name="why this box")
    side = rrb.Vertical(
        rrb.TextDocumentView(origin=INSTRUCTION, name="instruction"),
        rrb.TextDocumentView(origin=SUGGESTION, name="error category"),
        why, attention, row_shares=[2, 1.4, 2, 2.6])
    scene = rrb.Spatial2DView(origin=SCENE, name="regions by p (viridis); target green, "
                                                 "candidate blue")
    return rrb.Blueprint(
        rrb.Horizontal(scene, side, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE, play_state="paused", state="collapsed"),
    )
