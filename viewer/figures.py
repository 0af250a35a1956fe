"""Plotly figures of one candidate's attention for the page: the whole matrix with values on
hover, and bertviz's model view (every layer x head as a small map).

No viser here, so the figures' numbers and labels are tested without a browser. The PNG heatmap
(drawing/heatmap.py) stays what recordings draw.
"""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

COLOURS = "Inferno"         # drawing/palette.py ATTENTION_COLORMAP, as the PNG heatmap
BLOCK_LINE = "rgb(0,200,255)"
HIGHLIGHT_LINE = "rgb(80,255,80)"
TICK_FONT = 9
DIGITS = 4                  # values are rounded before they travel to the browser
EMPTY_FIGURE = go.Figure(layout=dict(margin=dict(l=4, r=4, t=4, b=4),
                                     xaxis=dict(visible=False), yaxis=dict(visible=False)))


def _square(matrix: np.ndarray, labels: list[str]) -> np.ndarray:
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] != len(labels):
        raise ValueError(f"a [{len(labels)} x {len(labels)}] matrix for {len(labels)} labels, "
                         f"got shape {m.shape}")
    return m


def positions(labels: list[str]) -> list[str]:
    """Axis categories "i: label", as the Word dropdown names pieces: word pieces repeat, and
    plotly merges equal categories; distinct ones it thins out when crowded and shows all again
    when zoomed."""
    return [f"{i}: {label}" for i, label in enumerate(labels)]


def matrix_figure(matrix: np.ndarray, labels: list[str], *, blocks: tuple[int, ...] = (),
                  highlight: int | None = None) -> go.Figure:
    """[L x L] attention, rows attend to columns, with its colour scale; hover gives the row,
    the column and the value. Lines between the sequence `blocks` and around column
    `highlight`, as the PNG."""
    m = _square(matrix, labels)
    n, names = len(labels), positions(labels)
    axis = dict(type="category", tickfont=dict(size=TICK_FONT), showgrid=False, zeroline=False)
    fig = go.Figure(go.Heatmap(
        z=np.round(m, DIGITS), x=names, y=names, colorscale=COLOURS, zmin=0,
        zmax=max(float(m.max()), 1e-12),
        hovertemplate="%{y} → %{x}<br>%{z:.4f}<extra></extra>",
        colorbar=dict(thickness=10, len=0.8, tickfont=dict(size=TICK_FONT))))
    lines = [dict(type="line", x0=b - 0.5, x1=b - 0.5, y0=-0.5, y1=n - 0.5) for b in blocks]
    lines += [dict(type="line", y0=b - 0.5, y1=b - 0.5, x0=-0.5, x1=n - 0.5) for b in blocks]
    shapes = [dict(line=dict(color=BLOCK_LINE, width=1), **s) for s in lines]
    if highlight is not None:
        shapes.append(dict(type="rect", x0=highlight - 0.5, x1=highlight + 0.5, y0=-0.5,
                           y1=n - 0.5, line=dict(color=HIGHLIGHT_LINE, width=1)))
    fig.update_layout(shapes=shapes, margin=dict(l=4, r=4, t=4, b=4), dragmode="zoom",
                      xaxis=dict(axis, tickangle=-90, side="top"),
                      yaxis=dict(axis, autorange="reversed"))
    return fig


def head_grid_figure(maps: np.ndarray, labels: list[str]) -> go.Figure:
    """bertviz's model view: maps [layers, heads, L, L] as a grid of small matrices, a row per
    layer and a column per head, each scaled to its own max; the hover names the layer, head,
    both positions and the value."""
    maps = np.asarray(maps, dtype=np.float64)
    if maps.ndim != 4:
        raise ValueError(f"maps [layers, heads, L, L], got shape {maps.shape}")
    layers, heads = maps.shape[:2]
    fig = make_subplots(rows=layers, cols=heads, horizontal_spacing=0.02,
                        vertical_spacing=0.04 if layers > 1 else 0.0,
                        column_titles=[f"head {h}" for h in range(heads)],
                        row_titles=[f"layer {i}" for i in range(layers)])
    names = positions(labels)
    for i in range(layers):
        for h in range(heads):
            m = _square(maps[i, h], labels)
            fig.add_trace(go.Heatmap(
                z=np.round(m, DIGITS), x=names, y=names, colorscale=COLOURS, zmin=0,
                zmax=max(float(m.max()), 1e-12), showscale=False,
                hovertemplate=f"layer {i}, head {h}<br>%{{y}} → %{{x}}<br>%{{z:.4f}}"
                              "<extra></extra>"),
                row=i + 1, col=h + 1)
    fig.update_xaxes(showticklabels=False, showgrid=False, zeroline=False)
    fig.update_yaxes(showticklabels=False, showgrid=False, zeroline=False, autorange="reversed")
    fig.update_annotations(font_size=10)
    fig.update_layout(margin=dict(l=4, r=18, t=18, b=4))
    return fig
