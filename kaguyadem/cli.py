"""The kaguyadem command line (``kaguyadem --help`` prints the same, as plain text).

    kaguyadem --version                        # the package version
    kaguyadem label PATH                       # a product's label fields as JSON
    kaguyadem synth --out DIR --pairs N --size H W --seed S
    kaguyadem compress IN.lbl --table NAME --out OUT.lbl
    kaguyadem match TC1.lbl TC2.lbl --out DIR  # disparity + quality GeoTIFFs, preview
    kaguyadem shift-test IMAGE... --shift 97 --scales 1 0.5 0.1 --table SF008S_A --out t2.csv
    kaguyadem train --method unet --index results/tiles/index.csv --out DIR [--config F]
    kaguyadem apply TC1.lbl TC2.lbl --model results/models/unet_tablecond --out DIR
    kaguyadem apply TC1.lbl TC2.lbl --method dequant --out DIR   # no model needed
    kaguyadem apply TC1.lbl TC2.lbl --method dequant --reference SLDEM.tif --out DIR
    kaguyadem dequantize TC1.lbl [TC2.lbl] --out DIR [--float]    # products for ISIS / ASP
    kaguyadem estimate-table PRODUCT.lbl [PRODUCT2.lbl ...] [--out tables.yaml] [--name NAME]

Every error is one line naming the file and the problem, with exit status 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .errors import KaguyaDemError
from .scene import catalog


def _cmd_label(args: argparse.Namespace) -> None:
    from .io.pds import read_label

    print(json.dumps(read_label(args.path).to_dict(), indent=2, default=str))


def _cmd_synth(args: argparse.Namespace) -> None:

    paths = catalog.make_catalog(args.out, n_pairs=args.pairs, shape=tuple(args.size), seed=args.seed)
    for p in paths:
        print(p)


def _cmd_compress(args: argparse.Namespace) -> None:
    from .compression.jpeg import set_registry_file
    from .stages.compress import compress_product

    set_registry_file(args.table_file)
    compress_product(args.input, args.table, args.out, dn_per_count=args.dn_per_count)
    print(args.out)


def _cmd_match(args: argparse.Namespace) -> None:
    from .stages.disparity import disparity_stage

    out = Path(args.out)
    meta = disparity_stage(
        args.tc1,
        args.tc2,
        disparity=str(out / "disparity.tif"),
        quality=str(out / "quality.tif"),
        sigma=str(out / "sigma.tif"),
        info=str(out / "info.json"),
        preview=str(out / "preview.png"),
        stereo=_load_yaml(args.params) if args.params else {},
    )
    print(json.dumps(meta, indent=2, default=str))


def _cmd_shift_test(args: argparse.Namespace) -> None:
    from .compression.jpeg import set_registry_file
    from .evaluate.shift import run_shift_test

    set_registry_file(args.table_file)
    frame = run_shift_test(
        args.images,
        shift=args.shift,
        scales=args.scales,
        table=args.table,
        fractional=args.fractional,
        out_csv=args.out,
        plot_png=str(Path(args.out).with_suffix(".png")) if args.plot else None,
        dn_per_count=args.dn_per_count,
    )
    print(frame.to_string(index=False, float_format=lambda v: f"{v:.4f}"))


def _cmd_train(args: argparse.Namespace) -> None:
    from .stages.learn import TRAIN_FILES, train_stage

    cfg = _load_yaml(args.config) if args.config else {}
    index = Path(args.index)
    out = Path(args.out)
    train_stage(
        method=args.method,
        index=str(index),
        stats=str(index.with_name("stats.json")),
        **{name: str(out / file) for name, file in TRAIN_FILES.items()},
        train_config=cfg,
        threads=args.threads,
    )


def _cmd_apply(args: argparse.Namespace) -> None:
    from .stages.apply import apply_stage

    out = Path(args.out)
    if not args.model and args.method != "dequant":
        raise KaguyaDemError("apply needs --model DIR (a trained model) or --method dequant")
    if not args.no_map:  # a label that cannot be mapped is refused before anything is written
        from .stages.maps import check_mappable

        check_mappable(args.tc1, args.projection, args.posting_m)
    info = apply_stage(
        tc1=args.tc1,
        tc2=args.tc2,
        method=args.method,
        model_dir=args.model,
        prior=args.prior,
        dequant_gain=args.weights,
        estimate_table=not args.no_estimate,
        disparity=str(out / "disparity_corrected.tif"),
        dem=str(out / "dem.tif"),
        hillshade=str(out / "hillshade.png"),
        hillshade_tif=str(out / "hillshade.tif"),
        info=str(out / "info.json"),
        force=args.force,
        stereo=_load_yaml(args.params) if args.params else None,
        table_file=args.table_file,
        chain=args.chain,
        calibration_dir=args.calibration_dir,
    )
    if not args.no_map:
        from .stages.maps import apply_map_stage

        ref = args.reference
        info["map"] = apply_map_stage(
            image_dem=str(out / "dem.tif"),
            tc1=args.tc1,
            dem=str(out / "dem_map.tif"),
            reference=ref,
            aligned=str(out / "aligned.tif") if ref else None,
            diff=str(out / "diff.tif") if ref else None,
            align=str(out / "align.json") if ref else None,
            projection=args.projection,
            posting_m=args.posting_m,
        )
    elif args.reference:
        raise KaguyaDemError("--reference aligns the map-projected DEM: drop --no-map")
    print(json.dumps(info, indent=2, default=str))


def _cmd_dequantize(args: argparse.Namespace) -> None:
    from .stages.apply import dequantize_stage

    out = Path(args.out)
    name = Path(args.tc1).name.split(".")[0]
    info = dequantize_stage(
        tc1=args.tc1,
        tc2=args.tc2,
        out_dir=str(out),
        info=str(out / f"{name}.dequantize.json"),
        prior=args.prior,
        float32=args.float32,
        stereo=_load_yaml(args.params) if args.params else None,
        table_file=args.table_file,
        estimate_table=not args.no_estimate,
        cross_view={} if args.cross_view else None,
        chain=args.chain or "onboard",
        calibration_dir=args.calibration_dir,
    )
    print(json.dumps(info, indent=2, default=str))


def _cmd_estimate_table(args: argparse.Namespace) -> None:
    from .compression import estimate as qe
    from .errors import LabelError
    from .io.atomic import write_text
    from .io.pds import read_image

    ests, ids, unresolved = [], [], False
    for path in args.products:
        dn, label = read_image(path)
        if not label.compressed and args.name is None:
            raise LabelError("not a compressed product (Q_TABLE_ID = N/A); give --name", path)
        if ids and label.q_table_id != ids[0] and args.name is None:
            raise LabelError(
                f"Q_TABLE_ID {label.q_table_id} differs from {ids[0]} of {args.products[0]}; "
                "combine only products of one table (or give --name)",
                path,
            )
        ids.append(label.q_table_id)
        cal = None
        if (args.chain or "onboard") == "onboard":
            from .dequant.counts import product_calibration

            cal, _ = product_calibration(dn, label, None, calibration_dir=args.calibration_dir)
        if cal is None:
            ests.append(qe.estimate_table(dn, max_dn=args.max_dn, source=str(path)))
        else:  # the coder saw the raw counts: the lattice is theirs (docs/onboard.md)
            ests.append(qe.estimate_table(cal.to_counts(dn), max_dn=1023.0, source=str(path)))
            unresolved = unresolved or not args.calibration_dir
    est = qe.combine_estimates(ests)
    if unresolved:  # counts recovered without the table: the top row cannot be trusted
        est = qe.cap_column_row(est)
    name = args.name or ids[0]
    text = qe.estimate_yaml(est, name)
    n_conf = est.identified()
    summary = (
        f"{name}: {int(n_conf.sum())}/64 entries with confidence >= {qe.CONFIDENT} "
        f"({int(n_conf.ravel()[qe.ZIGZAG[:15]].sum())}/15 of the first zig-zag), "
        f"{int(est.all_zero.sum())} all-zero frequencies, from {len(ests)} product(s)"
    )
    if args.out:
        write_text(args.out, text)
        print(summary)
        print(args.out)
    else:
        print(text, end="")
        print(summary, file=sys.stderr)


def _load_yaml(path: str) -> dict[str, Any]:
    import yaml

    try:
        with open(path) as fh:
            data = yaml.safe_load(fh) or {}
    except FileNotFoundError as exc:
        raise KaguyaDemError("file not found", path) from exc
    except yaml.YAMLError as exc:
        raise KaguyaDemError(f"not valid YAML ({str(exc).splitlines()[0]})", path) from exc
    if not isinstance(data, dict):
        raise KaguyaDemError("expected a mapping of parameters", path)
    return data


DESCRIPTION = (
    "Correct the onboard DCT-compression noise of Kaguya (SELENE) Terrain Camera stereo\n"
    "pairs: read, compress, match and correct TC products, and run the known-shift\n"
    "experiment."
)


def _epilog() -> str:
    """The examples of the module docstring, as plain text."""
    lines = __doc__.split("\n\n", 1)[1].rstrip().splitlines()
    return "examples:\n" + "\n".join(lines)


def _chain_arguments(p: argparse.ArgumentParser) -> None:
    """--chain and --calibration-dir (docs/onboard.md)."""
    p.add_argument(
        "--chain",
        default=None,
        choices=["onboard", "paper"],
        help="where the coder ran: onboard (default; dequantize in the raw counts recovered "
        "from each image) or paper (on the DN)",
    )
    p.add_argument(
        "--calibration-dir",
        default=None,
        help="onboard: a folder of the calibration files the labels name, instead of a "
        "calibration estimated from each image",
    )


def _add(sub: Any, name: str, help: str) -> argparse.ArgumentParser:
    """A subcommand whose ``--help`` starts with its one-line summary."""
    return sub.add_parser(name, help=help, description=help[0].upper() + help[1:] + ".")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``kaguyadem`` command."""
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="kaguyadem",
        description=DESCRIPTION,
        epilog=_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = _add(sub, "label", help="print a TC product's label fields as JSON")
    p.add_argument("path")
    p.set_defaults(func=_cmd_label)

    p = _add(sub, "synth", help="generate synthetic TC stereo pairs (PDS3 + truth)")
    p.add_argument("--out", required=True)
    p.add_argument("--pairs", type=int, default=4)
    p.add_argument("--size", type=int, nargs=2, default=(512, 512), metavar=("H", "W"))
    p.add_argument("--seed", type=int, default=2025)
    p.set_defaults(func=_cmd_synth)

    p = _add(sub, "compress", help="simulate onboard DCT compression of a product")
    p.add_argument("input")
    p.add_argument("--table", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--table-file", default=None)
    p.add_argument("--dn-per-count", type=float, default=None)
    p.set_defaults(func=_cmd_compress)

    p = _add(sub, "match", help="disparity of a TC1/TC2 pair")
    p.add_argument("tc1")
    p.add_argument("tc2")
    p.add_argument("--out", required=True)
    p.add_argument("--params", default=None, help="YAML file of stereo parameters")
    p.set_defaults(func=_cmd_match)

    p = _add(sub, "shift-test", help="the known-shift experiment (paper Table II)")
    p.add_argument("images", nargs="+")
    p.add_argument("--shift", type=float, default=97)
    p.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.75, 0.5, 0.25, 0.1, 0.05])
    p.add_argument("--table", default="SF008S_A", help="a table name or 'all'")
    p.add_argument("--fractional", action="store_true", help="Fourier (sub-pixel) shift")
    p.add_argument(
        "--dn-per-count",
        type=float,
        default=None,
        help="the coder ran on raw counts of this many DN (default: on DN, as compress)",
    )
    p.add_argument("--out", required=True)
    p.add_argument("--plot", action="store_true", help="also write OUT.png")
    p.add_argument("--table-file", default=None)
    p.set_defaults(func=_cmd_shift_test)

    p = _add(sub, "train", help="train a residual model on a tile index")
    p.add_argument("--method", required=True)
    p.add_argument("--index", required=True, help="index.csv (stats.json beside it)")
    p.add_argument("--out", required=True)
    p.add_argument("--config", default=None, help="YAML file of training options")
    p.add_argument("--threads", type=int, default=None)
    p.set_defaults(func=_cmd_train)

    p = _add(sub, "apply", help="correct a compressed TC pair (dequant, or a trained model)")
    p.add_argument("tc1")
    p.add_argument("tc2")
    p.add_argument("--model", default=None, help="a trained model folder (model.json)")
    p.add_argument(
        "--method",
        default=None,
        choices=["dequant"],
        help="dequant: the training-free correction (no model needed)",
    )
    p.add_argument("--prior", default=None, help="dequant: a fitted prior JSON of the table")
    p.add_argument(
        "--weights",
        default=None,
        help="dequant: a run's per-table weights (results/dequant/gains/<table>.json); they also "
        "name the dequant settings (posterior draws, noise model). Default: the conditional "
        "mean, gain 1",
    )
    p.add_argument(
        "--no-estimate",
        action="store_true",
        help="refuse a Q_TABLE_ID the registry lacks instead of estimating it from the images",
    )
    p.add_argument("--out", required=True)
    p.add_argument(
        "--params",
        default=None,
        help="YAML file of stereo parameters (default: the ones the model or the weights were "
        "fitted with; other ones are refused unless --force)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="accept a model trained for another table, or fitted with other stereo parameters",
    )
    p.add_argument("--table-file", default=None)
    _chain_arguments(p)
    p.add_argument(
        "--reference",
        default=None,
        help="a reference DEM GeoTIFF in any lunar CRS (SLDEM2015, a LOLA grid, a USGS TC DTM): "
        "the map-projected DEM is aligned to it (aligned.tif, diff.tif, align.json; "
        "docs/maps.md)",
    )
    p.add_argument(
        "--projection",
        default="auto",
        help="CRS of dem_map.tif: auto (polar stereographic poleward of 60 deg, else "
        "equirectangular) or a projected lunar CRS pyproj reads",
    )
    p.add_argument("--posting-m", type=float, default=10.0, help="posting of dem_map.tif (m)")
    p.add_argument("--no-map", action="store_true", help="write no map-projected DEM")
    p.set_defaults(func=_cmd_apply)

    p = _add(
        sub,
        "dequantize",
        help="write dequantized PDS3 products of a compressed product or pair (for ISIS, ASP)",
    )
    p.add_argument("tc1", help="a compressed TC product (label or image)")
    p.add_argument("tc2", nargs="?", default=None, help="its stereo partner: the cross view")
    p.add_argument("--out", required=True, help="folder for the products (same names)")
    p.add_argument(
        "--float",
        dest="float32",
        action="store_true",
        help="32-bit reals instead of 16-bit integers rounded",
    )
    p.add_argument("--prior", default=None, help="a fitted prior JSON of the table")
    p.add_argument(
        "--cross-view",
        action="store_true",
        help="a pair: dequantize each image against the other view instead of on its own",
    )
    p.add_argument("--params", default=None, help="YAML file of stereo parameters (a pair)")
    p.add_argument(
        "--no-estimate",
        action="store_true",
        help="refuse a Q_TABLE_ID the registry lacks instead of estimating it from the images",
    )
    p.add_argument("--table-file", default=None)
    _chain_arguments(p)
    p.set_defaults(func=_cmd_dequantize)

    p = _add(sub, "estimate-table", help="estimate a product's quantization table from its image"
    )
    p.add_argument("products", nargs="+", help="compressed products of one Q_TABLE_ID")
    p.add_argument("--out", default=None, help="registry YAML to write (default: stdout)")
    p.add_argument("--name", default=None, help="table name (default: the Q_TABLE_ID)")
    p.add_argument("--max-dn", type=float, default=None, help="decoder's upper clip")
    _chain_arguments(p)
    p.set_defaults(func=_cmd_estimate_table)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``kaguyadem`` console script."""
    from .runner import reuse_freed_memory, setup_logging

    args = build_parser().parse_args(argv)
    reuse_freed_memory()
    setup_logging()
    try:
        args.func(args)
    except KaguyaDemError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
