"""``cloud2grid evaluate``: a method (or a map) scored against per-point labels, cell by cell."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from cloud2grid.cli.app import app, handle_errors, out, say
from cloud2grid.cli.options import (
    INPUT,
    METHOD_EPILOG,
    METHOD_OPTIONS,
    ConfigOpt,
    FormatOpt,
    LabelMapName,
    MethodOpt,
    PresetOpt,
    ResolutionOpt,
    value,
)


@app.command(
    context_settings=METHOD_OPTIONS,
    epilog=METHOD_EPILOG + " Label maps: semantickitti (raw .label), semantickitti-learning (19 classes), "
    "asprs (LAS classes; default source: the file's classification), mask (0/1).",
)
@handle_errors
def evaluate(
    ctx: typer.Context,
    input: Annotated[Path, typer.Argument(help="Labelled point cloud file.", readable=False)],
    labels: Annotated[
        Path | None,
        typer.Option(
            "-l",
            "--labels",
            help="Per-point labels (.label or .npy); LAS: omit to use its classes.",
            rich_help_panel=INPUT,
            readable=False,
        ),
    ] = None,
    label_map: Annotated[
        LabelMapName | None,
        typer.Option(
            "--label-map",
            help="How label values map to ground (default: asprs for a LAS file's own classes, else "
            "semantickitti).",
            rich_help_panel=INPUT,
        ),
    ] = None,
    method: MethodOpt = None,
    resolution: ResolutionOpt = None,
    config: ConfigOpt = None,
    map_path: Annotated[
        Path | None,
        typer.Option(
            "--map", help="Score this existing map.yaml instead of running a method.", readable=False
        ),
    ] = None,
    preset: PresetOpt = None,
    format: FormatOpt = None,
    band_reference: Annotated[
        str | None,
        typer.Option(
            "--band-reference",
            help="Measure the ground-truth clearance band from: plane (ground_z) or terrain (the labelled "
            "ground surface); default terrain for ground_model: terrain, else plane.",
            rich_help_panel=INPUT,
        ),
    ] = None,
    ground_truth_ground: Annotated[
        Path | None,
        typer.Option(
            "--ground-truth-ground",
            help="Reference ground points (e.g. ISPRS *-ground.pcd) for the terrain RMSE; default the "
            "ground-labelled points.",
            rich_help_panel=INPUT,
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the scores as JSON.")] = False,
) -> None:
    """Score a method (or a map) against per-point ground-truth labels, cell by cell."""
    from cloud2grid.pipelines.evaluate import evaluate_file

    if label_map is None:  # a LAS file's own classification is ASPRS classes, never SemanticKITTI ids
        label_map = LabelMapName.asprs if labels is None else LabelMapName.semantickitti
    res = evaluate_file(
        input, labels, label_map.value, method=value(method), config=config, params={"resolution": resolution},
        option_args=tuple(ctx.args), map_path=map_path, format=format,
        source={"preset": preset} if preset else None, band_reference=band_reference,
        ground_truth_ground=ground_truth_ground,
    )  # fmt: skip
    if as_json:
        print(json.dumps(res, indent=2))
        return
    t = Table(title=f"{res['method']} on {input.name} ({res['label_map']})")
    for col in ("state", "precision", "recall", "F1", "IoU", "TP", "FP", "FN"):
        t.add_column(col, justify="right" if col != "state" else "left")
    cells = res["cells"]
    for state in ("occupied", "free"):
        s = cells[state]
        t.add_row(
            state,
            *(f"{s[k]:.3f}" for k in ("precision", "recall", "f1", "iou")),
            *(str(s[k]) for k in ("tp", "fp", "fn")),
        )
    gs = res["ground_segmentation"]
    if gs is not None:
        t.add_row(
            "ground points",
            *(f"{gs[k]:.3f}" for k in ("precision", "recall", "f1")),
            "",
            *(str(gs[k]) for k in ("tp", "fp", "fn")),
        )
    out.print(t, markup=False)
    say(
        f"false-free rate {cells['false_free_rate']:.4f} (truly occupied cells called free)   "
        f"coverage {cells['coverage']:.3f} (known cells decided)   "
        f"cells: {cells['cells']['gt_occupied']} occupied, {cells['cells']['gt_free']} free in the ground truth"
    )
    ter = res["terrain"]
    if ter is not None:
        say(
            f"terrain RMSE {ter['rmse']:.3f} m (bias {ter['bias']:+.3f} m, 95% within {ter['p95_abs']:.3f} m) "
            f"at {ter['points']} {ter['reference']} ({100 * ter['covered']:.1f}% covered)"
        )
