"""What a decluttering run tells a person: metrics per method, Evo-NeRF-style tables, bar charts, grasp pictures.

`metrics` sums the records; `tables_markdown` writes Table 1 (successes per object kind, early stop vs full
capture) and Table 2 (objects cleared per scene) of Evo-NeRF's supplement, and Table 3 (coverage: objects with a
top-down label that holds, by kind and resting pose; Table 4 the same for 6-DoF grasps where a 6-DoF method ran;
Table 5 what the captured heightmaps read of each kind and resting pose); `bar_chart` and `grasp_picture` draw them.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

__all__ = [
    "metrics",
    "tables_markdown",
    "coverage_markdown",
    "heightmap_markdown",
    "bar_chart",
    "grasp_picture",
    "CAPTURE_NAMES",
]

CAPTURE_NAMES = {"early": "early_stop", "full": "full_capture", "none": "no_capture"}


def _summary(grasps: list[dict], rounds: list[dict]) -> dict:
    attempts = len(grasps)
    executed = sum(g["grasp"] is not None for g in grasps)
    objects = sum(r["n_objects"] for r in rounds)
    covered = sum(r.get("covered", 0) for r in rounds)
    out = {
        "success_rate": sum(g["success"] for g in grasps) / executed if executed else None,
        "cleared_rate": sum(r["cleared"] for r in rounds) / objects if objects else None,
        "coverage": covered / objects if objects else None,
        "grasps": executed,
        "no_grasp": attempts - executed,
        "successes": sum(g["success"] for g in grasps),
        "rounds": len(rounds),
        "objects": objects,
        "mean_frames_captured": float(np.mean([g["frames_captured"] for g in grasps])) if attempts else None,
        "mean_seconds_per_grasp": (
            float(np.mean([g["capture_s"] + g["compute_s"] for g in grasps])) if attempts else None
        ),
        "mean_capture_seconds_per_grasp": float(np.mean([g["capture_s"] for g in grasps])) if attempts else None,
        "mean_compute_seconds_per_grasp": float(np.mean([g["compute_s"] for g in grasps])) if attempts else None,
        "median_heightmap_error_m": _median_recorded(grasps, "heightmap_error_m"),
        "median_heightmap_floaters": _median_recorded(grasps, "heightmap_floaters"),
    }
    if rounds and all("covered_sixdof" in r for r in rounds):
        out["coverage_sixdof"] = sum(r["covered_sixdof"] for r in rounds) / objects
    return out


def _median_recorded(grasps: list[dict], key: str) -> float | None:
    """Median of a figure the attempts recorded (older records may lack it); None where none did."""
    values = [g[key] for g in grasps if g.get(key) is not None]
    return float(np.median(values)) if values else None


def metrics(grasps: list[dict], rounds: list[dict]) -> dict:
    """`{method: {success_rate, cleared_rate, grasps, ..., early_stop: {...}, full_capture: {...}}}`.

    success_rate = successful grasps / executed grasps (an attempt where the planner found none is counted in
    no_grasp); cleared_rate = objects removed / objects on the tables; coverage = objects with a top-down label
    of quality >= grasps.min_quality / objects (coverage_sixdof: the same for sampled 6-DoF candidates, where a
    6-DoF method ran);
    mean_seconds_per_grasp = simulated capture seconds + measured compute seconds, per attempt.
    """
    out: dict = {}
    for method in dict.fromkeys(r["method"] for r in rounds):
        mg = [g for g in grasps if g["method"] == method]
        mr = [r for r in rounds if r["method"] == method]
        out[method] = _summary(mg, mr)
        for capture in dict.fromkeys(r["capture"] for r in mr):
            out[method][CAPTURE_NAMES[capture]] = _summary(
                [g for g in mg if g["capture"] == capture], [r for r in mr if r["capture"] == capture]
            )
    return out


def _columns(rounds: list[dict]) -> list[tuple[str, str]]:
    return list(dict.fromkeys((r["method"], r["capture"]) for r in rounds))


def _header(columns) -> list[str]:
    names = [f"{m} ({CAPTURE_NAMES[c].replace('_', ' ')})" for m, c in columns]
    return ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]


def tables_markdown(grasps: list[dict], rounds: list[dict], preset: str) -> str:
    """Table 1 (per object kind: successes / attempts) and Table 2 (per scene: objects cleared), Markdown."""
    columns = _columns(rounds)
    per_kind: dict = defaultdict(lambda: [0, 0])
    for g in grasps:
        if g["grasp"] is None:
            continue
        cell = per_kind[(g["object_kind"] or "(no object)", g["method"], g["capture"])]
        cell[0] += g["success"]
        cell[1] += 1
    kinds = sorted({k for k, _, _ in per_kind})
    head = _header(columns)
    lines = [f"Preset `{preset}`. Table 1 — grasp successes / grasps executed per object kind.", ""]
    lines += ["| object " + head[0], "|---" + head[1]]
    for kind in kinds:
        cells = [per_kind.get((kind, m, c), [0, 0]) for m, c in columns]
        lines.append(f"| {kind} | " + " | ".join(f"{s}/{n}" for s, n in cells) + " |")
    total = []
    for m, c in columns:
        ok = [g["success"] for g in grasps if g["method"] == m and g["capture"] == c and g["grasp"] is not None]
        total.append(f"{100 * sum(ok) / len(ok):.0f}%" if ok else "–")
    lines.append("| **average** | " + " | ".join(total) + " |")
    lines += ["", "Table 2 — objects cleared per scene (objects on the table in parentheses).", ""]
    lines += ["| scene " + head[0], "|---" + head[1]]
    scenes = sorted({r["scene"] for r in rounds})
    by_key = {(r["scene"], r["method"], r["capture"]): r for r in rounds}
    for scene in scenes:
        n = next(r["n_objects"] for r in rounds if r["scene"] == scene)
        cells = [by_key.get((scene, m, c)) for m, c in columns]
        lines.append(f"| {scene} ({n}) | " + " | ".join(str(r["cleared"]) if r else "–" for r in cells) + " |")
    lines += [""] + coverage_markdown(rounds)
    if any("covered_sixdof" in o for r in rounds for o in r.get("objects", [])):
        lines += [""] + coverage_markdown(rounds, "covered_sixdof")
    heightmaps = heightmap_markdown(grasps, rounds)
    return "\n".join(lines + ([""] + heightmaps if heightmaps else [])) + "\n"


_COVERAGE_TITLES = {
    "covered": "Table 3 — coverage: objects with a collision-free top-down label that holds / objects.",
    "covered_sixdof": "Table 4 — 6-DoF coverage: objects with a sampled collision-free 6-DoF grasp that holds.",
}


def coverage_markdown(rounds: list[dict], key: str = "covered") -> list[str]:
    """Table 3 (`covered`: a top-down label holds) or 4 (`covered_sixdof`: a 6-DoF candidate holds), by kind and by
    resting pose, each scene's objects once."""
    objects = {(r["scene"], o["object_id"]): o for r in rounds for o in r.get("objects", []) if key in o}
    if not objects:
        return []
    cells: dict = defaultdict(lambda: [0, 0])
    for o in objects.values():
        for cell in ((o["kind"], o["resting"]), (o["kind"], "all"), ("all", o["resting"]), ("all", "all")):
            cells[cell][0] += o[key]
            cells[cell][1] += 1
    restings = ["upright", "side", "upside_down", "all"]
    lines = [_COVERAGE_TITLES[key], ""]
    lines += ["| object | " + " | ".join(r.replace("_", " ") for r in restings) + " |", "|---" * 5 + "|"]
    for kind in sorted({k for k, _ in cells if k != "all"}) + ["all"]:
        row = [f"{cells[(kind, r)][0]}/{cells[(kind, r)][1]}" if (kind, r) in cells else "–" for r in restings]
        lines.append(f"| {'**all**' if kind == 'all' else kind} | " + " | ".join(row) + " |")
    return lines


def heightmap_markdown(grasps: list[dict], rounds: list[dict]) -> list[str]:
    """Table 5: per object kind and resting pose, the median over attempts of the heightmap's signed error over the
    objects' footprints / crests (`heightmap_objects`), cm, for each method and capture mode that captured frames."""
    columns = [
        (m, c)
        for m, c in _columns(rounds)
        if any(g["frames_captured"] for g in grasps if (g["method"], g["capture"]) == (m, c))
    ]
    errors: dict = defaultdict(list)
    for g in grasps:
        for o in g.get("heightmap_objects", []):
            errors[(f"{o['kind']} {o['resting'].replace('_', ' ')}", g["method"], g["capture"])].append(o)
    rows = sorted({k for k, m, c in errors if (m, c) in columns})
    if not rows:
        return []

    def cell(group: list[dict] | None) -> str:
        if not group:
            return "–"
        footprint, crest = (100 * np.median([o[f] for o in group]) for f in ("median_error_m", "crest_error_m"))
        return f"{footprint:+.1f} / {crest:+.1f} ({len(group)})"

    head = _header(columns)
    lines = ["Table 5 — the captured heightmaps by object: median signed error over the footprints / the crests, cm"]
    lines += ["(negative reads low; attempts in parentheses).", "", "| object " + head[0], "|---" + head[1]]
    for row in rows:
        lines.append(f"| {row} | " + " | ".join(cell(errors.get((row, m, c))) for m, c in columns) + " |")
    return lines


def bar_chart(summary: dict, path: Path) -> None:
    """Success and cleared rates per method, one bar per capture mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(summary)
    captures = [c for c in CAPTURE_NAMES.values() if any(c in summary[m] for m in methods)]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    width = 0.8 / max(len(captures), 1)
    for ax, key in zip(axes, ("success_rate", "cleared_rate"), strict=True):
        for j, capture in enumerate(captures):
            values = [(summary[m].get(capture) or {}).get(key) for m in methods]
            xs = np.arange(len(methods)) + (j - (len(captures) - 1) / 2) * width
            bars = ax.bar(xs, [v or 0.0 for v in values], width, label=capture.replace("_", " "))
            # a zero bar is invisible: every bar says its rate, and "–" where the method did not run
            ax.bar_label(bars, ["–" if v is None else f"{100 * v:.0f}%" for v in values], fontsize=8)
        ax.set_xticks(np.arange(len(methods)), methods)
        ax.set_ylim(0, 1)
        ax.set_title(key.replace("_", " "))
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def draw_grasp(ax, grasp, spec, color: str = "red") -> None:
    """Draw a grasp's jaws on an axes that shows a heightmap of `spec`."""
    u, v = spec.world_to_pixel(grasp.x, grasp.y)
    half = grasp.width / 2 / spec.metres_per_px
    du, dv = half * math.cos(grasp.theta), -half * math.sin(grasp.theta)
    ax.plot([u - du, u + du], [v - dv, v + dv], "-", color=color, lw=2)
    ax.plot([u - du, u + du], [v - dv, v + dv], "s", color=color, ms=5)


def grasp_picture(path: Path, heightmap_m: np.ndarray, heatmap: np.ndarray, spec, grasp, record: dict) -> None:
    """Heightmap, Rad-Net's location heatmap and the chosen grasp, titled with the outcome."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(8, 4))
    im = axes[0].imshow(heightmap_m, cmap="viridis", vmin=0)
    fig.colorbar(im, ax=axes[0], fraction=0.046, label="height (m)")
    axes[0].set_title(f"heightmap, {record['frames_captured']} frames")
    im = axes[1].imshow(heatmap, cmap="magma", vmin=0, vmax=1)
    fig.colorbar(im, ax=axes[1], fraction=0.046, label="Rad-Net confidence")
    axes[1].set_title("Rad-Net heatmap")
    for ax in axes:
        if grasp is not None:
            draw_grasp(ax, grasp, spec)
        ax.axis("off")
    outcome = "success" if record["success"] else f"failed ({record['reason']})"
    kind = record.get("object_kind") or "no object"
    fig.suptitle(
        f"{record['method']} ({record['capture']}), scene {record['scene']}, grasp {record['attempt']}: "
        f"{kind}, confidence {record['confidence']:.2f}, {outcome}",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
