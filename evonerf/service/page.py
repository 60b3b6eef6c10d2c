"""The page a person watches a session on: its heightmap, Rad-Net's heatmap with the plan, the frames seen.

`page_html` is a small HTML page that reloads itself every two seconds; `view_png` draws the picture it shows.
"""

from __future__ import annotations

import html
import io

import numpy as np

__all__ = ["page_html", "view_png"]

REFRESH_S = 2
"""seconds between two reloads of the page"""

FRAMES_SHOWN = 4
"""latest camera frames shown, two by two"""


def page_html(session, query: str) -> str:
    """The page of `session`; `query` (its key, its token) is passed on to the picture it shows."""
    status = session.status()
    rows = "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(str(v))}</td></tr>" for k, v in status.items())
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><meta http-equiv="refresh" content="{REFRESH_S}">
<title>evonerf session {html.escape(session.id)}</title>
<style>body{{font-family:sans-serif;margin:1em}} td{{padding:0 1em 0 0}} img{{max-width:100%}}</style></head>
<body><h2>evonerf session {html.escape(session.id)}</h2>
<img src="view.png?{html.escape(query)}" alt="heightmap, Rad-Net heatmap and frames">
<table>{rows}</table></body></html>"""


def view_png(session) -> bytes:
    """Heightmap, Rad-Net's heatmap with the plan's grasps, and the latest frames, as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from evonerf.declutter.report import draw_grasp

    with session.lock:
        plan = session.current_plan(fresh=False)
        heatmap = session.heatmap(plan)
        frames = [image.cpu().numpy() for image in session.trainer.images[-FRAMES_SHOWN:]]
    fig = plt.figure(figsize=(12, 4.6))
    grid = fig.add_gridspec(2, 6)
    ax_h, ax_r = fig.add_subplot(grid[:, 0:2]), fig.add_subplot(grid[:, 2:4])
    im = ax_h.imshow(np.nan_to_num(plan.heightmap, nan=0.0), cmap="viridis", vmin=0)
    fig.colorbar(im, ax=ax_h, fraction=0.046, label="height (m)")
    ax_h.set_title(f"heightmap: step {plan.step}, {plan.frames_seen} frames")
    im = ax_r.imshow(heatmap, cmap="magma", vmin=0, vmax=1)
    fig.colorbar(im, ax=ax_r, fraction=0.046, label="Rad-Net confidence")
    best = plan.grasps[0].confidence if plan.grasps else 0.0
    ax_r.set_title(f"Rad-Net: best {best:.2f}" + (", capture may stop" if plan.may_stop else ""))
    for k, grasp in enumerate(plan.grasps):
        draw_grasp(ax_r, grasp, session.spec, "red" if k == 0 else "cyan")
    for k in range(FRAMES_SHOWN):
        ax = fig.add_subplot(grid[k // 2, 4 + k % 2])
        if k < len(frames):
            ax.imshow(frames[k].clip(0, 1))
        ax.axis("off")
    for ax in (ax_h, ax_r):
        ax.axis("off")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=70)
    plt.close(fig)
    return buffer.getvalue()
