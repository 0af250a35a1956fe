"""The page's plotly figures without a browser: the matrix and the layer x head grid show the
numbers attention_views gives, under the sequence's labels."""

import numpy as np
import pytest

from viewer.figures import head_grid_figure, matrix_figure, positions
from viewer.state import Session, ViewOptions, attention_views

from .test_viewer import checkpoint, scorer, small_scene  # noqa: F401  (module fixtures)

TEXT = "pick up the blue can next to the box"


@pytest.fixture(scope="module")
def result(scorer):  # noqa: F811
    session = Session(scorer)
    session.load(small_scene(), "s")
    return session.rescore(TEXT)


@pytest.mark.parametrize("layer, head", [(1, 2), ("mean", "mean"), ("rollout", 0)])
def test_matrix_figure_shows_attention_views_under_the_sequence_labels(result, layer, head):
    k = 2
    views = attention_views(result, k, ViewOptions(layer=layer, head=head))
    layout = result.layout
    fig = matrix_figure(views.matrix, result.labels,
                        blocks=(layout.target, layout.context.start),
                        highlight=layout.region(k))
    (trace,) = fig.data
    np.testing.assert_allclose(np.array(trace.z), views.matrix, atol=1e-6)
    names = positions(result.labels)
    assert names == [f"{i}: {label}" for i, label in enumerate(result.labels)]
    assert list(trace.x) == list(trace.y) == names
    assert result.labels.count("the") == 2 and len(set(names)) == len(names)   # none merged
    assert fig.layout.xaxis.type == fig.layout.yaxis.type == "category"
    assert trace.hovertemplate == "%{y} → %{x}<br>%{z:.4f}<extra></extra>"
    j = layout.region(k)
    assert trace.zmax == pytest.approx(views.matrix.max())
    assert list(fig.layout.yaxis.range) == [len(names) - 0.5, -0.5]   # row 0 on top
    highlight = [s for s in fig.layout.shapes if s.type == "rect"]
    assert [(s.x0, s.x1) for s in highlight] == [(j - 0.5, j + 0.5)]


def test_head_grid_has_a_map_per_layer_and_head_in_reading_order(result, scorer):  # noqa: F811
    k = 1
    maps = result.attention_of(k)
    layers, heads = scorer.config.num_layers, scorer.config.num_heads
    fig = head_grid_figure(maps, result.labels)
    assert len(fig.data) == layers * heads
    for n, trace in enumerate(fig.data):
        i, h = divmod(n, heads)
        want = attention_views(result, k, ViewOptions(layer=i, head=h)).matrix
        np.testing.assert_allclose(np.array(trace.z), want, atol=1e-6)
        assert trace.hovertemplate.startswith(f"layer {i}, head {h}<br>%{{y}} → %{{x}}")
        assert list(trace.x) == list(trace.y) == positions(result.labels)
        x, y = fig.layout[trace.xaxis.replace("x", "xaxis")], \
            fig.layout[trace.yaxis.replace("y", "yaxis")]
        assert x.domain[0] == pytest.approx(h / heads, abs=0.03)         # heads left to right
        assert y.domain[1] == pytest.approx(1 - i / layers, abs=0.03)    # layers top down
        assert list(y.range) == [len(result.labels) - 0.5, -0.5]
        assert trace.zmax == pytest.approx(want.max())    # each map scaled to its own max


def test_figures_refuse_a_matrix_that_does_not_fit_the_labels(result):
    with pytest.raises(ValueError, match="matrix for 3 labels"):
        matrix_figure(np.zeros((4, 4)), ["a", "b", "c"])
    with pytest.raises(ValueError, match=r"maps \[layers, heads, L, L\]"):
        head_grid_figure(np.zeros((2, 4, 4)), ["a"] * 4)
