"""Plotly figures of one candidate's attention for the page: the whole matrix with values on
hover, and bertviz's model view (every layer x head as a small map).

No viser here, so the figures' numbers and labels are tested without a browser. The PNG heatmap
(drawing/heatmap.py) stays what recordings draw.
"""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go

COLOURS = "Inferno"         # drawing/palette.py ATTENTION_COLORMAP, as the PNG heatmap
BLOCK_LINE = "rgb(0,200,255)"
HIGHLIGHT_LINE = "rgb(80,255,80)"
TICK_FONT = 9
GAP = 0.02                  # between the grid's maps, in fractions of the figure
# z travels as float32 (plotly sends arrays base64-encoded): half the bytes, ample for colours
# plotly's modebar offers "Share chart...", an upload to Plotly Cloud: never from this page,
# which serves local scenes only (viewer/app.py also turns viser's share tunnel off)
PLOTLY_CONFIG = {"displaylogo": False, "showSendToCloud": False,
                 "modeBarButtonsToRemove": ["sendChartToCloud"]}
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
        z=m.astype(np.float32), x=names, y=names, colorscale=COLOURS, zmin=0,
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
                      xaxis=dict(axis, tickangle=-90, side="top", range=[-0.5, n - 0.5]),
                      # row 0 on top; autorange="reversed" sometimes did not hold in viser
                      yaxis=dict(axis, range=[n - 0.5, -0.5]))
    return fig


def head_grid_figure(maps: np.ndarray, labels: list[str]) -> go.Figure:
    """bertviz's model view: maps [layers, heads, L, L] as a grid of small matrices, a row per
    layer and a column per head, each scaled to its own max; the hover names the layer, head,
    both positions and the value. Axes are laid out here: make_subplots took ~4x as long."""
    maps = np.asarray(maps, dtype=np.float64)
    if maps.ndim != 4:
        raise ValueError(f"maps [layers, heads, L, L], got shape {maps.shape}")
    layers, heads = maps.shape[:2]
    n, names = len(labels), positions(labels)
    width, height = (1 - GAP * (heads - 1)) / heads, (1 - GAP * (layers - 1)) / layers
    traces, layout = [], {}
    for i in range(layers):
        for h in range(heads):
            m, k = _square(maps[i, h], labels), i * heads + h + 1
            traces.append(go.Heatmap(
                z=m.astype(np.float32), x=names, y=names, colorscale=COLOURS, zmin=0,
                zmax=max(float(m.max()), 1e-12), showscale=False, xaxis=f"x{k}", yaxis=f"y{k}",
                hovertemplate=f"layer {i}, head {h}<br>%{{y}} → %{{x}}<br>%{{z:.4f}}"
                              "<extra></extra>"))
            left, top = h * (width + GAP), 1 - i * (height + GAP)
            hidden = dict(showticklabels=False, showgrid=False, zeroline=False)
            layout[f"xaxis{k}"] = dict(hidden, domain=[left, left + width], anchor=f"y{k}",
                                       range=[-0.5, n - 0.5])
            layout[f"yaxis{k}"] = dict(hidden, domain=[top - height, top], anchor=f"x{k}",
                                       range=[n - 0.5, -0.5])   # row 0 on top
    titles = [dict(text=f"head {h}", x=h * (width + GAP) + width / 2, y=1, yanchor="bottom")
              for h in range(heads)]
    titles += [dict(text=f"layer {i}", x=1, xanchor="left", textangle=90,
                    y=1 - i * (height + GAP) - height / 2) for i in range(layers)]
    for t in titles:
        t.update(xref="paper", yref="paper", showarrow=False, font=dict(size=10))
    return go.Figure(traces, dict(layout, annotations=titles, margin=dict(l=4, r=18, t=18, b=4)))
